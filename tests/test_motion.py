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




@pytest.fixture(scope="module")
def seqs():
    return motion.motion_sequences(motion.MotionConfig.lite())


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
        motion.motion_sequences(motion.MotionConfig(val_clips=("moonwalk",)))


def test_interpolate_known():
    x = torch.arange(2 * 6 * 3, dtype=torch.float32).reshape(2, 6, 3) ** 1.5
    known = torch.zeros(2, 6, 3, dtype=torch.bool)
    known[0, [1, 4], 0] = True          # feature 0 of sample 0: keys at frames 1 and 4
    known[1, 2, 1] = True               # feature 1 of sample 1: one key
    out, defined = motion.interpolate_known(x, known)
    a, b = x[0, 1, 0], x[0, 4, 0]
    assert torch.allclose(out[0, :, 0], torch.stack([a, a, a + (b - a) / 3, a + 2 * (b - a) / 3, b, b]))
    assert torch.allclose(out[1, :, 1], x[1, 2, 1].expand(6))     # held before and after a single key
    assert defined[0, :, 0].all() and defined[1, :, 1].all()
    assert not defined[0, :, 1:].any() and not defined[1, :, [0, 2]].any()
    assert (out[~defined] == 0).all()


def test_cubic_interpolation_through_the_keys():
    """Catmull-Rom passes through the keys, is exact for a quadratic between interior keys (its central
    tangents are the quadratic's slopes), and has no velocity kink at a key where linear has one."""
    T = 21
    t = torch.arange(T, dtype=torch.float32)
    x = (0.01 * t ** 2)[None, :, None]
    known = torch.zeros(1, T, 1, dtype=torch.bool)
    known[0, ::5] = True
    cub, defined = motion.interpolate_known(x, known, cubic=True)
    lin, _ = motion.interpolate_known(x, known)
    assert defined.all() and torch.allclose(cub[known], x[known])
    assert torch.allclose(cub[0, 5:16, 0], x[0, 5:16, 0], atol=1e-5)     # interior segments
    assert float((lin - x).abs().max()) > 0.05                          # linear is not
    kink = lambda y: float((y[0, 11, 0] - y[0, 10, 0]) - (y[0, 10, 0] - y[0, 9, 0]))  # noqa: E731
    assert abs(kink(cub) - 0.02) < 1e-4 and abs(kink(lin) - 0.02) > 0.05  # the quadratic's own 2nd difference


def test_key_bump_and_the_gated_residual():
    """The gate is 0 at every key, 1 halfway between keys, smooth; with ``residual_gate`` the generator's
    body output at the keys is the key itself, whatever its (here untrained) weights."""
    fm = torch.zeros(1, 30, dtype=torch.bool)
    fm[0, [3, 13, 29]] = True
    g = motion.key_bump(fm)[0]
    assert (g[fm[0]] == 0).all() and float(g[8]) == 1.0 and ((g >= 0) & (g <= 1)).all()
    assert abs(float(g[4]) - 0.104) < 1e-3 and float(g[0]) > 0.0   # smoothstep(1/5): flat at the key (linear: 0.2)
    assert (motion.key_bump(torch.zeros(1, 5, dtype=torch.bool)) == 1).all()
    torch.manual_seed(0)
    clip = data.load_clip("walk")
    f = motion.to_features(clip.pose, clip.trans, clip.fps)[:30]
    for gate in (True, False):
        m = motion.MaskedMotionModel(motion.replace(motion.MotionConfig.quick(), residual_gate=gate))
        m.set_normalisation(f)
        out = m.complete(f, fm[0])
        err = float((out[fm[0]][:, motion.BODY] - f[fm[0]][:, motion.BODY]).abs().max())
        assert (err < 1e-5) == gate, (gate, err)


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


def test_shipped_model_completes_held_out_clips(seqs):
    """Held-out whole clips (dance_b, getup_faceup, spinkick and mirrors, 26-60 frame windows), latent 0:
    the model against linear interpolation of the same keys as the keys thin out."""
    model = motion.load_motion_model()
    assert not any(p.requires_grad for p in model.parameters())
    val = motion.evaluate_completion(model, seqs["val"])
    assert val["sequences"] == 8
    assert val["key"] < VAL_KEY_MAX                  # metres per joint at the 3 key frames
    assert val["other"] < VAL_3KEYS_MAX              # between them (interpolation: 0.150)
    assert abs(model_meta()["held_out"]["val_3keys"]["key"] - val["key"]) < 1e-4  # shipped numbers are real
    for g, limit in GAP_MAX.items():
        ev = motion.evaluate_completion(model, seqs["val"], gap=g)
        assert ev["other"] < limit, (g, ev)
        assert ev["other"] < GAP_VS_INTERP[g] * ev["interp_other"], (g, ev)


def test_no_pelvis_dip_on_standing_prompts():
    """The initial pose at frame 0 and standing poses later (no height is ever given): the pelvis stays
    near standing height between the keys. The first model let it sink to ~0.26 m (of ~0.97 m)."""
    from oohmg_lite.captions import example_pose
    from oohmg_lite.prior import load_prior
    model = motion.load_motion_model()
    init = load_prior().initial_pose()
    prompts = [{0: init, 30: example_pose(c)} for c in ("arms up", "left punch", "right front kick", "star")]
    prompts.append({0: init, 20: example_pose("hands on hips"), 40: example_pose("arms out")})
    prompts.append({0: init, 15: example_pose("arms crossed"), 30: example_pose("arms up"),
                    45: example_pose("left arm up")})
    for d in prompts:
        pose, trans = model.complete_poses({t: p[1:22] for t, p in d.items()}, 60)
        h = trans[:, 1]
        assert float(h.min()) > MIN_PELVIS_M, (sorted(d), h.min())
        assert float(h.max() - h.min()) < MAX_PELVIS_RANGE_M, (sorted(d), h)
        # and no jitter: real mocap moves its joints at 11-14 m/s^2 mean acceleration (20 fps)
        assert motion.mean_acceleration(pose, trans) < MAX_ACCEL


def test_squat_prompt_lowers_the_pelvis():
    """... but the keys can still say otherwise: a squat in the middle brings the pelvis down there."""
    from oohmg_lite.captions import example_pose
    from oohmg_lite.prior import load_prior
    model = motion.load_motion_model()
    pose, trans = model.complete_poses({0: load_prior().initial_pose()[1:22],
                                        30: example_pose("squat")[1:22]}, 60)
    assert float(trans[30, 1]) < float(trans[0, 1]) - SQUAT_DROP_M


def test_standing_height_reads_the_legs():
    """The generator's first guess of the pelvis height: exact for the rest pose, close on real motions
    (standing, on the floor and in between) when the root tilt is known, upright when it is not."""
    rest = torch.zeros(1, motion.NUM_FEATURES)
    rest[0] = motion.to_features(torch.zeros(1, 24, 3), torch.zeros(1, 3))[0]
    from oohmg_lite.skeleton import PELVIS_HEIGHT
    assert float(motion.standing_height(rest)[0]) == pytest.approx(PELVIS_HEIGHT, abs=1e-5)
    for name, tol in (("walk", 0.05), ("getup_faceup", 0.08), ("roll", 0.11)):
        c = data.resample(data.load_clip(name), 20)
        f = motion.to_features(c.pose, c.trans)
        h = motion.standing_height(f, torch.ones(len(f), dtype=torch.bool))
        assert float((h - f[:, motion.HEIGHT]).abs().mean()) < tol, name
    lying = motion.to_features(data.load_clip("getup_faceup").pose[:1], torch.zeros(1, 3))
    assert float(motion.standing_height(lying, torch.tensor([True]))) < 0.3
    assert float(motion.standing_height(lying)) > 0.6   # root unknown: read as upright


def test_mean_acceleration():
    pose = torch.zeros(5, 24, 3)
    trans = torch.zeros(5, 3)
    trans[:, 1] = 0.5 * 9.81 * (torch.arange(5) / 20.0) ** 2    # free fall: 9.81 m/s^2 at every joint
    assert motion.mean_acceleration(pose, trans) == pytest.approx(9.81, rel=1e-3)
    with pytest.raises(OohmgError, match="3 frames"):
        motion.mean_acceleration(pose[:2], trans[:2])


# Measured with the shipped model (see the report); thresholds leave room for a retrain of equal quality.
VAL_KEY_MAX = 0.05                                          # measured 0.037
VAL_3KEYS_MAX = 0.20                                        # measured 0.174 (interpolation 0.150)
GAP_MAX = {5: 0.11, 10: 0.15, 20: 0.19, 30: 0.21}           # measured 0.089, 0.125, 0.167, 0.179
# Not yet better than interpolating on unseen clips (interpolation: 0.034, 0.066, 0.117, 0.151 m): the
# ratio is what a better model should bring down (measured 2.6, 1.9, 1.4, 1.2).
GAP_VS_INTERP = {5: 3.2, 10: 2.3, 20: 1.7, 30: 1.4}
MIN_PELVIS_M = 0.6                                          # standing height ~0.97 m
MAX_PELVIS_RANGE_M = 0.25
MAX_ACCEL = 12.0                                            # measured ~7.5 (first model: 48)
SQUAT_DROP_M = 0.15                                         # measured 0.30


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


def test_shipped_vae_in_distrib_metric():
    """Held-out real motions reconstruct better than the same motions with noisy body poses."""
    vae = motion.load_motion_vae()
    seqs = motion.motion_sequences(vae.config)  # the VAE's own split: the last quarter of every clip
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


def test_window_starts_and_complete_long_of_one_window():
    assert motion.window_starts(60, 60, 30) == [0]
    assert motion.window_starts(61, 60, 30) == [0, 1]
    s = motion.window_starts(601, 60, 30)
    assert s[0] == 0 and s[-1] == 541 and all(0 < b - a <= 30 for a, b in zip(s, s[1:]))
    m = motion.load_motion_model()
    x = torch.randn(2, 40, motion.NUM_FEATURES) * 0.1 + m.feat_mean
    known = motion.frame_mask_to_features(torch.zeros(2, 40, dtype=torch.bool).index_fill_(1, torch.tensor([0, 20, 39]), True))
    assert torch.allclose(motion.complete_long(m, x, known), m.complete(x, known), atol=1e-6)
    with pytest.raises(OohmgError, match="overlap"):
        motion.complete_long(m, x, known, overlap=60)
