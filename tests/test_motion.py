"""The motion representation, the masked motion model and the motion VAE (supplementary Sec. 1, 2.6)."""
import math

import pytest
import torch

from oohmg_lite import data, motion
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from oohmg_lite.skeleton import forward_kinematics


def _heading(pose0):
    f = axis_angle_to_matrix(pose0[0])[:, 2]
    return math.atan2(float(f[0]), float(f[2]))


@pytest.fixture
def one_thread():
    """Training steps are tiny: a second intra-op thread only adds contention on a shared machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def seqs():
    return motion.motion_sequences(motion.MotionConfig.lite())


@pytest.mark.parametrize("name", ["walk", "cartwheel", "getup_facedown"])
def test_feature_round_trip(name):
    c = data.load_clip(name)
    f = motion.to_features(c.pose, c.trans, c.fps)
    assert f.shape == (len(c), motion.NUM_FEATURES)
    pose, trans = motion.from_features(f, c.fps, heading0=_heading(c.pose[0]),
                                       origin=(float(c.trans[0, 0]), float(c.trans[0, 2])))
    hands_free = c.pose.clone()
    hands_free[:, 22:] = 0  # the representation has no hands
    err = (forward_kinematics(pose, trans) - forward_kinematics(hands_free, c.trans)).norm(dim=-1)
    assert float(err.max()) < 1e-4


def test_features_ignore_heading_and_place_and_keep_travel():
    c = data.load_clip("walk")
    yaw = torch.tensor([0.0, 1.1, 0.0])
    Ry = axis_angle_to_matrix(yaw)
    turned = c.pose.clone()
    turned[:, 0] = matrix_to_axis_angle(Ry @ axis_angle_to_matrix(c.pose[:, 0]))
    moved = c.trans @ Ry.T + torch.tensor([3.0, 0.0, -2.0])
    f0 = motion.to_features(c.pose, c.trans, c.fps)
    f1 = motion.to_features(turned, moved, c.fps)
    assert (f0 - f1).abs().max() < 1e-4
    _, trans = motion.from_features(f0, c.fps)
    assert float((trans[-1, [0, 2]] - trans[0, [0, 2]]).norm()) > 1.0   # the walk travels ~1.2 m
    jump = data.load_clip("jump")
    fj = motion.to_features(jump.pose, jump.trans, jump.fps)
    assert float(fj[:, motion.HEIGHT].max() - fj[:, motion.HEIGHT].min()) > 0.3  # and a jump leaves the ground


def test_model_shapes_and_deterministic_latent_zero():
    torch.manual_seed(0)
    cfg = motion.MotionConfig.quick()
    m = motion.MaskedMotionModel(cfg)
    x = torch.randn(3, 20, motion.NUM_FEATURES)
    known = motion.frame_mask_to_features(torch.rand(3, 20) < 0.2)
    out = m(x, known)
    assert out["pred"].shape == (3, 20, motion.NUM_FEATURES) and out["mu"].shape == (3, cfg.latent_dim)
    m.train()  # complete() must switch dropout off by itself
    mask = torch.zeros(20, dtype=torch.bool)
    mask[[0, 10]] = True
    a, b = m.complete(x[0], mask), m.complete(x[0], mask)
    assert a.shape == (20, motion.NUM_FEATURES) and torch.equal(a, b)
    assert m.training
    assert m.complete(x, mask[None].expand(3, -1)).shape == (3, 20, motion.NUM_FEATURES)
    pasted = m.complete(x[0], mask, paste_known=True)
    assert torch.equal(pasted[0, motion.BODY], x[0, 0, motion.BODY])
    vae = motion.MotionVAE(motion.MotionConfig.quick(vae=True))
    assert vae.reconstruction_error(x).shape == (3,)


def test_bad_input_raises():
    m = motion.MaskedMotionModel(motion.MotionConfig.quick())
    with pytest.raises(OohmgError, match="frames"):
        m.complete(torch.zeros(m.config.window + 1, motion.NUM_FEATURES),
                   torch.zeros(m.config.window + 1, dtype=torch.bool))
    with pytest.raises(OohmgError, match="outside"):
        m.complete_poses({40: torch.zeros(24, 3)}, T=30)
    with pytest.raises(OohmgError, match="shape"):
        m.complete_poses({0: torch.zeros(23, 3)}, T=30)
    with pytest.raises(OohmgError, match="136"):
        motion.from_features(torch.zeros(5, 100))
    with pytest.raises(OohmgError, match="trans"):
        motion.to_features(torch.zeros(5, 24, 3), torch.zeros(4, 3))


def test_quick_training_loss_falls(tmp_path, one_thread):
    m = motion.train_motion(quick=True, out=tmp_path / "m.pt", progress=False)
    h = m.history
    assert len(h["loss"]) >= 5
    first, last = sum(h["rec"][:2]) / 2, sum(h["rec"][-2:]) / 2
    assert last < 0.8 * first
    again = motion.load_motion_model(tmp_path / "m.pt")
    x = torch.randn(12, motion.NUM_FEATURES)
    fm = torch.zeros(12, dtype=torch.bool)
    fm[3] = True
    assert torch.allclose(again.complete(x, fm), m.complete(x, fm), atol=1e-5)


def test_shipped_model_completes_held_out_windows_from_three_keys(seqs):
    """Held-out frames (the last quarter of every clip), three evenly spaced keys, latent 0."""
    model = motion.load_motion_model()
    assert not any(p.requires_grad for p in model.parameters())
    val = motion.evaluate_completion(model, seqs["val"])
    assert val["sequences"] > 40
    assert val["key"] < 0.07    # metres per joint at the key frames; measured 0.048
    assert val["other"] < 0.18  # between and around them; measured 0.133
    assert abs(model_meta()["held_out"]["val_3keys"]["key"] - val["key"]) < 1e-4  # shipped numbers are real
    # On training windows (up to 60 frames) the model beats linear interpolation of the keys (measured
    # 0.092 vs 0.122 m). On the short held-out segments (7-30 frames) it does not (0.133 vs 0.031 m): 15
    # clips are too few to generalise, and keys a few frames apart make interpolation nearly exact.
    tr = motion.evaluate_completion(model, seqs["train"])
    assert tr["key"] < val["key"] and tr["other"] < tr["interp_other"]


def model_meta():
    from oohmg_lite.train import read_weights
    return read_weights(motion.MOTION_ASSET)["meta"]


def test_complete_poses_keeps_the_key_poses(seqs):
    model = motion.load_motion_model()
    c = data.load_clip("kick")
    keys = {0: c.pose[0], 15: c.pose[20], 29: c.pose[40]}
    pose, trans = model.complete_poses(keys, T=30)
    assert pose.shape == (30, 24, 3) and trans.shape == (30, 3)
    for t, p in keys.items():
        # the body alone (root at identity): the heading of a key is dropped by the representation
        got_b = forward_kinematics(torch.cat([torch.zeros(1, 3), pose[t, 1:]]))
        want_b = forward_kinematics(torch.cat([torch.zeros(1, 3), p[1:22], torch.zeros(2, 3)]))
        assert float((got_b - want_b).norm(dim=-1).mean()) < 0.08
    assert float(trans[:, 1].min()) > 0.5  # a standing kick keeps the pelvis up


def test_shipped_vae_in_distrib_metric(seqs):
    """Held-out real motions reconstruct better than the same motions with noisy body poses."""
    vae = motion.load_motion_vae()
    assert not any(p.requires_grad for p in vae.parameters())
    real = [s for s in seqs["val"] if len(s) >= 16]
    g = torch.Generator().manual_seed(0)
    e_real = sum(float(vae.reconstruction_error(s)) for s in real) / len(real)
    noisy = []
    for s in real:
        n = s.clone()
        n[:, motion.BODY] += 0.8 * torch.randn(n[:, motion.BODY].shape, generator=g)
        noisy.append(n)
    e_noise = sum(float(vae.reconstruction_error(s)) for s in noisy) / len(noisy)
    assert e_real < 0.3              # metres; measured 0.23 held out (0.12 on training frames)
    assert e_noise > 1.6 * e_real     # measured 0.49
    train_real = [s[:60] for s in seqs["train"] if len(s) >= 16]
    e_train = sum(float(vae.reconstruction_error(s)) for s in train_real) / len(train_real)
    assert e_train < e_real           # the small data set is overfitted: train 0.12 vs held out 0.23
