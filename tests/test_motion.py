"""The masked motion model and the motion VAE (supplementary Sec. 1, 2.6): shapes, the shipped models."""
from dataclasses import replace

import pytest
import torch

from oohmg_lite import data, motion
from oohmg_lite import motion_features as mf
from oohmg_lite.errors import OohmgError
from oohmg_lite.motion_train import mean_acceleration, motion_sequences
from oohmg_lite.skeleton import forward_kinematics


def test_model_shapes_and_deterministic_latent_zero():
    torch.manual_seed(0)
    cfg = motion.MotionConfig.quick()
    m = motion.MaskedMotionModel(cfg)
    x = torch.randn(3, 20, mf.NUM_FEATURES)
    known = mf.frame_mask_to_features(torch.rand(3, 20) < 0.2)
    out = m(x, known)
    assert out["pred"].shape == (3, 20, mf.NUM_FEATURES) and out["mu"].shape == (3, cfg.latent_dim)
    m.train()  # complete() must switch dropout off by itself
    mask = torch.zeros(20, dtype=torch.bool)
    mask[[0, 10]] = True
    a, b = m.complete(x[0], mask), m.complete(x[0], mask)
    assert a.shape == (20, mf.NUM_FEATURES) and torch.equal(a, b)
    assert m.training
    assert m.complete(x, mask[None].expand(3, -1)).shape == (3, 20, mf.NUM_FEATURES)
    pasted = m.complete(x[0], mask, paste_known=True)
    assert torch.equal(pasted[0, mf.BODY], x[0, 0, mf.BODY])
    vae = motion.MotionVAE(motion.MotionConfig.quick(vae=True))
    assert vae.reconstruction_error(x).shape == (3,)


def test_bad_input_raises():
    m = motion.MaskedMotionModel(motion.MotionConfig.quick())
    with pytest.raises(OohmgError, match="frames"):
        m.complete(torch.zeros(m.config.window + 1, mf.NUM_FEATURES),
                   torch.zeros(m.config.window + 1, dtype=torch.bool))
    with pytest.raises(OohmgError, match="non-empty"):
        m.complete_poses({}, T=30)
    with pytest.raises(OohmgError, match="outside"):
        m.complete_poses({40: torch.zeros(24, 3)}, T=30)
    with pytest.raises(OohmgError, match="shape"):
        m.complete_poses({0: torch.zeros(23, 3)}, T=30)


def test_the_gated_residual_keeps_the_keys():
    """With ``residual_gate`` (the residual times ``key_bump``) the generator's body output at the keys is
    the key itself, whatever its (here untrained) weights."""
    fm = torch.zeros(1, 30, dtype=torch.bool)
    fm[0, [3, 13, 29]] = True
    torch.manual_seed(0)
    clip = data.load_clip("walk")
    f = mf.to_features(clip.pose, clip.trans, clip.fps)[:30]
    for gate in (True, False):
        m = motion.MaskedMotionModel(replace(motion.MotionConfig.quick(), residual_gate=gate))
        m.set_normalisation(f)
        out = m.complete(f, fm[0])
        err = float((out[fm[0]][:, mf.BODY] - f[fm[0]][:, mf.BODY]).abs().max())
        assert (err < 1e-5) == gate, (gate, err)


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
        assert mean_acceleration(pose, trans) < MAX_ACCEL


def test_squat_prompt_lowers_the_pelvis():
    """... but the keys can still say otherwise: a squat in the middle brings the pelvis down there."""
    from oohmg_lite.captions import example_pose
    from oohmg_lite.prior import load_prior
    model = motion.load_motion_model()
    pose, trans = model.complete_poses({0: load_prior().initial_pose()[1:22],
                                        30: example_pose("squat")[1:22]}, 60)
    assert float(trans[30, 1]) < float(trans[0, 1]) - SQUAT_DROP_M


# Measured with the shipped model; thresholds leave room for a retrain of equal quality.
MIN_PELVIS_M = 0.6                                          # standing height ~0.97 m
MAX_PELVIS_RANGE_M = 0.25
MAX_ACCEL = 12.0                                            # measured ~7.5 (first model: 48)
SQUAT_DROP_M = 0.15                                         # measured 0.30


def test_complete_poses_keeps_the_key_poses():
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
    seqs = motion_sequences(vae.config)  # the VAE's own split: the last quarter of every clip
    assert not any(p.requires_grad for p in vae.parameters())
    real = [s for s in seqs["val"] if len(s) >= 16]
    g = torch.Generator().manual_seed(0)
    e_real = sum(float(vae.reconstruction_error(s)) for s in real) / len(real)
    noisy = []
    for s in real:
        n = s.clone()
        n[:, mf.BODY] += 0.8 * torch.randn(n[:, mf.BODY].shape, generator=g)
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
    x = torch.randn(2, 40, mf.NUM_FEATURES) * 0.1 + m.feat_mean
    known = mf.frame_mask_to_features(torch.zeros(2, 40, dtype=torch.bool).index_fill_(1, torch.tensor([0, 20, 39]), True))
    assert torch.allclose(motion.complete_long(m, x, known), m.complete(x, known), atol=1e-6)
    with pytest.raises(OohmgError, match="overlap"):
        motion.complete_long(m, x, known, overlap=60)


def test_names_stay_importable_from_motion():
    """The representation moved to ``motion_features`` and training to ``motion_train``; the names the
    notebooks and users call as ``motion.X`` are the same objects there."""
    from oohmg_lite import motion_train
    for name in ("BODY", "ROOT", "HEIGHT", "VEL", "YAW_VEL", "NUM_FEATURES", "SOLE", "FPS", "to_features",
                 "from_features", "feature_joints", "body_error", "standing_height", "interpolate_known",
                 "key_bump", "frame_mask_to_features", "keys_to_features", "lerp_feature_keys"):
        assert getattr(motion, name) is getattr(mf, name), name
    for name in motion.TRAINING:
        assert getattr(motion, name) is getattr(motion_train, name), name
    assert set(motion.TRAINING) <= set(dir(motion))
    from oohmg_lite.motion import make_batch_fn, train_motion  # noqa: F401 (the notebooks' import)
    with pytest.raises(AttributeError):
        motion.no_such_name
