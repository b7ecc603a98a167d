"""The motion representation (supplementary Sec. 1): features of a frame, key poses, interpolation."""
import math

import pytest
import torch

from oohmg_lite import data
from oohmg_lite import motion_features as mf
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rotation_6d
from oohmg_lite.skeleton import forward_kinematics


def _heading(pose0):
    f = axis_angle_to_matrix(pose0[0])[:, 2]
    return math.atan2(float(f[0]), float(f[2]))


@pytest.mark.parametrize("name", ["walk", "cartwheel", "getup_facedown"])
def test_feature_round_trip(name):
    c = data.load_clip(name)
    f = mf.to_features(c.pose, c.trans, c.fps)
    assert f.shape == (len(c), mf.NUM_FEATURES)
    pose, trans = mf.from_features(f, c.fps, heading0=_heading(c.pose[0]),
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
    f0 = mf.to_features(c.pose, c.trans, c.fps)
    f1 = mf.to_features(turned, moved, c.fps)
    assert (f0 - f1).abs().max() < 1e-4
    _, trans = mf.from_features(f0, c.fps)
    assert float((trans[-1, [0, 2]] - trans[0, [0, 2]]).norm()) > 1.0   # the walk travels ~1.2 m
    jump = data.load_clip("jump")
    fj = mf.to_features(jump.pose, jump.trans, jump.fps)
    assert float(fj[:, mf.HEIGHT].max() - fj[:, mf.HEIGHT].min()) > 0.3  # and a jump leaves the ground


def test_bad_features_raise():
    with pytest.raises(OohmgError, match="136"):
        mf.from_features(torch.zeros(5, 100))
    with pytest.raises(OohmgError, match="trans"):
        mf.to_features(torch.zeros(5, 24, 3), torch.zeros(4, 3))



def test_interpolate_known():
    x = torch.arange(2 * 6 * 3, dtype=torch.float32).reshape(2, 6, 3) ** 1.5
    known = torch.zeros(2, 6, 3, dtype=torch.bool)
    known[0, [1, 4], 0] = True          # feature 0 of sample 0: keys at frames 1 and 4
    known[1, 2, 1] = True               # feature 1 of sample 1: one key
    out, defined = mf.interpolate_known(x, known)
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
    cub, defined = mf.interpolate_known(x, known, cubic=True)
    lin, _ = mf.interpolate_known(x, known)
    assert defined.all() and torch.allclose(cub[known], x[known])
    assert torch.allclose(cub[0, 5:16, 0], x[0, 5:16, 0], atol=1e-5)     # interior segments
    assert float((lin - x).abs().max()) > 0.05                          # linear is not
    kink = lambda y: float((y[0, 11, 0] - y[0, 10, 0]) - (y[0, 10, 0] - y[0, 9, 0]))  # noqa: E731
    assert abs(kink(cub) - 0.02) < 1e-4 and abs(kink(lin) - 0.02) > 0.05  # the quadratic's own 2nd difference


def test_key_bump():
    """The gate of the generator's residual is 0 at every key, 1 halfway between keys, smooth."""
    fm = torch.zeros(1, 30, dtype=torch.bool)
    fm[0, [3, 13, 29]] = True
    g = mf.key_bump(fm)[0]
    assert (g[fm[0]] == 0).all() and float(g[8]) == 1.0 and ((g >= 0) & (g <= 1)).all()
    assert abs(float(g[4]) - 0.104) < 1e-3 and float(g[0]) > 0.0   # smoothstep(1/5): flat at the key (linear: 0.2)
    assert (mf.key_bump(torch.zeros(1, 5, dtype=torch.bool)) == 1).all()


def test_standing_height_reads_the_legs():
    """The generator's first guess of the pelvis height: exact for the rest pose, close on real motions
    (standing, on the floor and in between) when the root tilt is known, upright when it is not."""
    rest = torch.zeros(1, mf.NUM_FEATURES)
    rest[0] = mf.to_features(torch.zeros(1, 24, 3), torch.zeros(1, 3))[0]
    from oohmg_lite.skeleton import PELVIS_HEIGHT
    assert float(mf.standing_height(rest)[0]) == pytest.approx(PELVIS_HEIGHT, abs=1e-5)
    for name, tol in (("walk", 0.05), ("getup_faceup", 0.08), ("roll", 0.11)):
        c = data.resample(data.load_clip(name), 20)
        f = mf.to_features(c.pose, c.trans)
        h = mf.standing_height(f, torch.ones(len(f), dtype=torch.bool))
        assert float((h - f[:, mf.HEIGHT]).abs().mean()) < tol, name
    lying = mf.to_features(data.load_clip("getup_faceup").pose[:1], torch.zeros(1, 3))
    assert float(mf.standing_height(lying, torch.tensor([True]))) < 0.3
    assert float(mf.standing_height(lying)) > 0.6   # root unknown: read as upright


def test_keys_to_features_by_hand():
    """Key poses -> known features and mask, against a case built by hand: the body is known at every key,
    the root tilt only where a (24, 3) key gives it (its heading dropped), height and velocities never."""
    g = torch.Generator().manual_seed(0)
    body = 0.3 * torch.randn(3, 21, 3, generator=g)
    turned = torch.cat([torch.tensor([[0.0, 1.2, 0.0]]), body[0], torch.zeros(2, 3)])  # a heading, no tilt
    tilted = torch.cat([torch.tensor([[0.5, 0.0, 0.0]]), body[2], torch.zeros(2, 3)])
    known, mask = mf.keys_to_features({1: turned, 4: body[1], 6: tilted}, 8, with_root={1: True, 6: False})
    assert known.shape == mask.shape == (8, mf.NUM_FEATURES) and mask.dtype == torch.bool
    for t, b in ((1, body[0]), (4, body[1]), (6, body[2])):
        assert torch.allclose(known[t, mf.BODY], matrix_to_rotation_6d(axis_angle_to_matrix(b)).flatten(), atol=1e-6)
    assert torch.allclose(known[1, mf.ROOT], matrix_to_rotation_6d(torch.eye(3)), atol=1e-6)  # heading dropped
    want = torch.zeros(8, mf.NUM_FEATURES, dtype=torch.bool)
    want[[1, 4, 6], mf.BODY] = True
    want[1, mf.ROOT] = True          # (24, 3) with its root; frame 4 is (21, 3), frame 6 told not to
    assert torch.equal(mask, want)
    assert torch.equal(known[[0, 2, 3, 5, 7]], torch.zeros(5, mf.NUM_FEATURES))
    _, every = mf.keys_to_features({1: turned, 6: tilted}, 8)       # one bool for all: default True
    assert every[[1, 6], mf.ROOT].all()
    with pytest.raises(OohmgError, match="outside"):
        mf.keys_to_features({8: turned}, 8)
    with pytest.raises(OohmgError, match="shape"):
        mf.keys_to_features({0: torch.zeros(23, 3)}, 8)


def test_frame_mask_to_features():
    fm = torch.tensor([[True, False, True]])
    m = mf.frame_mask_to_features(fm)
    assert m.shape == (1, 3, mf.NUM_FEATURES)
    assert torch.equal(m[..., mf.BODY].all(-1), fm) and torch.equal(m[..., mf.ROOT].all(-1), fm)
    assert not m[..., mf.HEIGHT:].any()
    assert not mf.frame_mask_to_features(fm, root=False)[..., mf.ROOT].any()


def test_lerp_feature_keys():
    """The Interpolation baseline of completion: every feature linear between the keys, held outside."""
    x = torch.arange(10, dtype=torch.float32)[:, None] ** 2 * torch.ones(10, mf.NUM_FEATURES)
    out = mf.lerp_feature_keys(x, [6, 2])      # keys in any order
    assert torch.equal(out[:3], x[2].expand(3, -1)) and torch.equal(out[6:], x[6].expand(4, -1))
    assert torch.allclose(out[4], (x[2] + x[6]) / 2) and torch.allclose(out[3], 0.75 * x[2] + 0.25 * x[6])
    assert torch.equal(out[[2, 6]], x[[2, 6]])
