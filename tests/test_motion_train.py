"""Training and evaluating the motion model (supplementary Sec. 1): data, the loss, held-out completion."""
import pytest
import torch

from oohmg_lite import data, motion
from oohmg_lite import motion_features as mf
from oohmg_lite import motion_train as mt
from oohmg_lite.errors import OohmgError


@pytest.fixture(scope="module")
def seqs():
    return mt.motion_sequences(motion.MotionConfig.lite())


def test_held_out_clips_are_whole_and_unseen(seqs):
    held = motion.MotionConfig.lite().val_clips
    assert len(held) == 3
    trained = {n.split("@")[0] for n in seqs["names"]}
    for c in held:  # neither the clip nor its mirror (the same motion) is trained on
        assert c not in trained and c + "_mirror" not in trained
        assert any(n.startswith(c + "[") for n in seqs["val_names"])
        assert any(n.startswith(c + "_mirror[") for n in seqs["val_names"])
    assert len(trained) == 2 * (len(data.list_clips()) - 3)
    assert all(len(s) <= 60 for s in seqs["val"]) and sum(len(s) >= 40 for s in seqs["val"]) >= 6
    with pytest.raises(OohmgError, match="val_clips"):
        mt.motion_sequences(motion.MotionConfig(val_clips=("moonwalk",)))


def test_quick_training_loss_falls(tmp_path, one_thread):
    m = mt.train_motion(quick=True, out=tmp_path / "m.pt", progress=False)
    h = m.history
    assert len(h["loss"]) >= 5
    first, last = sum(h["rec"][:2]) / 2, sum(h["rec"][-2:]) / 2
    assert last < 0.8 * first
    again = motion.load_motion_model(tmp_path / "m.pt")
    x = torch.randn(12, mf.NUM_FEATURES)
    fm = torch.zeros(12, dtype=torch.bool)
    fm[3] = True
    assert torch.allclose(again.complete(x, fm), m.complete(x, fm), atol=1e-5)
    from oohmg_lite.train import read_weights
    assert read_weights(tmp_path / "m.pt")["meta"]["train_s"] > 0      # the manifest records how long it took


def test_shipped_model_completes_held_out_clips(seqs):
    """Held-out whole clips (dance_b, getup_faceup, spinkick and mirrors, 26-60 frame windows), latent 0:
    the model against linear interpolation of the same keys as the keys thin out."""
    model = motion.load_motion_model()
    assert not any(p.requires_grad for p in model.parameters())
    val = mt.evaluate_completion(model, seqs["val"])
    assert val["sequences"] == 8
    assert val["key"] < VAL_KEY_MAX                  # metres per joint at the 3 key frames
    assert val["other"] < VAL_3KEYS_MAX              # between them (interpolation: 0.150)
    assert abs(model_meta()["held_out"]["val_3keys"]["key"] - val["key"]) < 1e-4  # shipped numbers are real
    for g, limit in GAP_MAX.items():
        ev = mt.evaluate_completion(model, seqs["val"], gap=g)
        assert ev["other"] < limit, (g, ev)
        assert ev["other"] < GAP_VS_INTERP[g] * ev["interp_other"], (g, ev)


# Measured with the shipped model (see the report); thresholds leave room for a retrain of equal quality.
VAL_KEY_MAX = 0.05                                          # measured 0.037
VAL_3KEYS_MAX = 0.20                                        # measured 0.174 (interpolation 0.150)
GAP_MAX = {5: 0.11, 10: 0.15, 20: 0.19, 30: 0.21}           # measured 0.089, 0.125, 0.167, 0.179
# Not yet better than interpolating on unseen clips (interpolation: 0.034, 0.066, 0.117, 0.151 m): the
# ratio is what a better model should bring down (measured 2.6, 1.9, 1.4, 1.2).
GAP_VS_INTERP = {5: 3.2, 10: 2.3, 20: 1.7, 30: 1.4}


def model_meta():
    from oohmg_lite.train import read_weights
    return read_weights(motion.MOTION_ASSET)["meta"]


def test_mean_acceleration():
    pose = torch.zeros(5, 24, 3)
    trans = torch.zeros(5, 3)
    trans[:, 1] = 0.5 * 9.81 * (torch.arange(5) / mf.FPS) ** 2    # free fall: 9.81 m/s^2 at every joint
    assert mt.mean_acceleration(pose, trans) == pytest.approx(9.81, rel=1e-3)
    with pytest.raises(OohmgError, match="3 frames"):
        mt.mean_acceleration(pose[:2], trans[:2])
