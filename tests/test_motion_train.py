"""Training and evaluating the motion model (supplementary Sec. 1): data, the loss, held-out completion."""
import math

import numpy as np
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


def write_amass(path, T=241, fps=60.0):
    """A synthetic AMASS file (SMPL+H, z up, as ``tests/test_data.py``'s ``_write_amass``) of ``T`` frames:
    a body standing upright walking forward at 1 m/s, hips and knees swinging once a second, while both
    arms rise and the spine bends over the whole clip (so that it is no cycle that ``_looped`` repeats)."""
    t = np.arange(T) / fps
    ramp = t / t[-1]
    poses = np.zeros((T, 156), np.float32)
    poses[:, :3] = (math.pi / 2, 0.0, 0.0)               # AMASS's standing root
    swing = 0.4 * np.sin(2 * math.pi * t)
    poses[:, 3 * 1], poses[:, 3 * 2] = swing, -swing     # hips about x, in opposition
    poses[:, 3 * 4], poses[:, 3 * 5] = 0.3 + swing.clip(0), 0.3 + (-swing).clip(0)   # knees bend on the swing
    poses[:, 3 * 16 + 2], poses[:, 3 * 17 + 2] = -1.2 * ramp, 1.2 * ramp            # shoulders raise the arms
    poses[:, 3 * 3] = 0.5 * ramp                         # spine1 bends forward
    trans = np.stack([np.zeros(T), -t, np.full(T, 0.9)], 1).astype(np.float32)    # -y in AMASS: the kit's +z
    np.savez(path, poses=poses, trans=trans, mocap_framerate=np.array(fps), betas=np.zeros(16, np.float32))
    return path


def test_reverse_adds_every_clip_played_backwards(seqs):
    """``reverse`` (notebook 04's row R): each trained clip and mirror also backwards, at every speed, after
    the forward ones; the held-out windows unchanged."""
    import dataclasses
    cfg = dataclasses.replace(motion.MotionConfig.lite(), reverse=True)
    rev = mt.motion_sequences(cfg)
    assert len(rev["train"]) == 2 * len(seqs["train"]) and rev["val_names"] == seqs["val_names"]
    assert all(torch.equal(a, b) for a, b in zip(rev["val"], seqs["val"]))
    k = len(cfg.speeds)
    assert rev["names"][:k] == seqs["names"][:k] and rev["names"][k] == f"{seqs['names'][0].split('@')[0]}_reversed@{cfg.speeds[0]}"
    back = data.resample(data.reverse_clip(data.load_clips()[0]), cfg.fps / cfg.speeds[0])
    assert torch.equal(rev["train"][k], mt._looped(mf.to_features(back.pose, back.trans, cfg.fps), cfg.loop_frames))
    c = data.load_clips()[0]
    twice = data.reverse_clip(data.reverse_clip(c))
    assert torch.equal(twice.pose, c.pose) and torch.equal(data.reverse_clip(c).trans[0], c.trans[-1])


def test_amass_clips_train_besides_the_shipped_ones(tmp_path, seqs):
    """``amass_clips``: files found recursively in sorted order, named ``amass:<relative stem>``, each at
    its own rate until ``motion_sequences`` resamples it to the model's 20 fps; every clip adds itself and
    its mirror at each speed, and the held-out clips stay held out."""
    d = tmp_path / "amass"
    (d / "sub").mkdir(parents=True)
    write_amass(d / "sub" / "walk_poses.npz", T=241, fps=60)    # 4 s
    write_amass(d / "jog.npz", T=121, fps=120)                  # 1 s
    write_amass(d / "blip.npz", T=10, fps=60)                   # 0.15 s: 4 frames at 20 fps, under min_len 8
    for shape in ("shape.npz", "neutral_stagei.npz"):             # AMASS's per-subject shapes: no motion
        np.savez(d / "sub" / shape, betas=np.zeros(16))
    cfg = motion.MotionConfig.lite()
    extra, meta = mt.amass_clips([d], cfg)
    assert [c.name for c in extra] == ["amass:jog", "amass:sub/walk_poses"] and [c.fps for c in extra] == [120, 60]
    assert meta == {"paths": [str(d)], "clips": 2, "frames": 21 + 81, "seconds": 5.1, "fps": 20.0,
                    "skipped": ["amass:blip"]}
    more = mt.motion_sequences(cfg, data.load_clips() + extra)
    assert len(more["train"]) == len(seqs["train"]) + 2 * 2 * len(cfg.speeds)      # clip and mirror per speed
    assert more["val_names"] == seqs["val_names"]                                   # the same held-out windows
    assert all(torch.equal(a, b) for a, b in zip(more["val"], seqs["val"]))
    held = {n.split("@")[0] for n in more["names"]} & {c + m for c in cfg.val_clips for m in ("", "_mirror")}
    assert held == set()
    lengths = dict(zip(more["names"], map(len, more["train"])))
    assert lengths["amass:sub/walk_poses@1.0"] == lengths["amass:sub/walk_poses_mirror@1.0"] == 81  # 241 * 20 / 60
    assert lengths["amass:jog@1.0"] == 21 and lengths["amass:sub/walk_poses@1.4"] == 58              # 4 s / 1.4
    walk = data.resample(extra[1], cfg.fps)
    assert torch.allclose(more["train"][more["names"].index("amass:sub/walk_poses@1.0")],
                          mf.to_features(walk.pose, walk.trans, cfg.fps))
    with pytest.raises(OohmgError, match="no AMASS clip .* lasts 8 frames"):
        mt.amass_clips([d / "blip.npz"], cfg)
    with pytest.raises(OohmgError, match="would both be clip 'amass:jog'"):
        mt.amass_clips([d, d / "jog.npz"], cfg)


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
VAL_KEY_MAX = 0.05                                          # measured 0.000 (the gated residual keeps keys)
VAL_3KEYS_MAX = 0.16                                        # measured 0.131 (interpolation 0.150)
GAP_MAX = {5: 0.045, 10: 0.10, 20: 0.14, 30: 0.16}          # measured 0.032, 0.078, 0.119, 0.135
# On these 60-frame windows of unseen clips the model is level with interpolating (interpolation: 0.034,
# 0.066, 0.117, 0.151 m): measured 0.95, 1.18, 1.02, 0.90 of it. A better model brings the ratios down;
# the earlier weights (no position loss, no part mixing) measured 1.51, 1.21, 1.04, 0.97.
GAP_VS_INTERP = {5: 1.15, 10: 1.35, 20: 1.15, 30: 1.05}


def model_meta():
    from oohmg_lite.train import read_weights
    return read_weights(motion.MOTION_ASSET)["meta"]


def test_mixed_parts_come_from_other_crops():
    """``p_mix``: each arm and the torso of a crop are, with that probability, another crop's; the legs and
    the root channels (what the legs move) stay the crop's own."""
    a, b = torch.zeros(20, mf.NUM_FEATURES), torch.ones(30, mf.NUM_FEATURES)
    x = a.clone()
    mt._mix_parts(x, [b], torch.ones(1), 20, 1.0, torch.Generator().manual_seed(0))
    swapped = torch.zeros(mf.NUM_FEATURES, dtype=torch.bool)
    for cols in mt.PARTS.values():
        swapped[cols] = True
    assert int(swapped.sum()) == 6 * 13                       # 4 + 4 arm joints and 5 of the spine and head
    assert bool((x[:, swapped] == 1).all()) and bool((x[:, ~swapped] == 0).all())
    assert not swapped[mf.ROOT].any() and not swapped[mf.HEIGHT] and not swapped[mf.VEL].any()
    legs = torch.cat([torch.arange(6 * (j - 1), 6 * j) for j in (1, 2, 4, 5, 7, 8, 10, 11)])
    assert not swapped[legs].any()
    y = a.clone()
    mt._mix_parts(y, [b], torch.ones(1), 20, 0.0, torch.Generator().manual_seed(0))
    assert bool((y == 0).all())                               # p = 0: nothing moves
    z = a.clone()
    mt._mix_parts(z, [b[:10]], torch.ones(1), 20, 1.0, torch.Generator().manual_seed(0))
    assert bool((z == 0).all())                               # a sequence shorter than the crop gives nothing


def test_position_loss_is_the_body_error_of_real_frames(seqs):
    """``lambda_pos``: the loss adds the body's mean joint position error in metres (what completion is
    judged on), over the real frames only: zero-padded frames hold no rotation and must not make NaNs."""
    torch.manual_seed(0)
    cfg = motion.MotionConfig.quick()
    model = motion.MaskedMotionModel(cfg)
    model.set_normalisation(torch.cat(seqs["train"]))
    batch = mt.make_batch_fn(seqs["train"], cfg)(0, 8, torch.Generator().manual_seed(0))
    assert bool(batch["pad"].any())                           # some crops are padded
    batch["zero_latent"][:] = True                            # z = 0: the same prediction on every call
    model.eval()
    loss0, logs0 = mt.motion_loss(model, batch, 0.0)
    loss, logs = mt.motion_loss(model, batch, 0.0, lambda_pos=5.0)
    assert "pos" not in logs0 and torch.isfinite(loss)
    assert float((loss - loss0).detach()) == pytest.approx(5.0 * float(logs["pos"]), rel=1e-4)
    with torch.no_grad():
        out = model(model.normalise(batch["x"]), batch["known"], batch["pad"], batch["zero_latent"])
    keep = ~batch["pad"]
    want = mf.body_error(model.denormalise(out["pred"])[keep], batch["x"][keep]).mean()
    assert float(logs["pos"]) == pytest.approx(float(want), rel=1e-4) and 0.01 < float(want) < 1.0
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_mean_acceleration():
    pose = torch.zeros(5, 24, 3)
    trans = torch.zeros(5, 3)
    trans[:, 1] = 0.5 * 9.81 * (torch.arange(5) / mf.FPS) ** 2    # free fall: 9.81 m/s^2 at every joint
    assert mt.mean_acceleration(pose, trans) == pytest.approx(9.81, rel=1e-3)
    with pytest.raises(OohmgError, match="3 frames"):
        mt.mean_acceleration(pose[:2], trans[:2])
