"""The original pipeline's 5-camera rig: shapes, framing, the azimuth convention, determinism."""
import numpy as np
import pytest
import torch

from oohmg_lite import render, skeleton
from oohmg_lite.errors import OohmgError
from oohmg_lite.render import AZIMUTHS, Renderer, contact_sheet, render_views

J = skeleton.JOINT_INDEX
S = 64
BG = np.array(render.BACKGROUND, np.uint8)


def _pose(**rot):
    p = torch.zeros(24, 3)
    for name, aa in rot.items():
        p[J[name]] = torch.tensor(aa, dtype=torch.float32)
    return p


REST = _pose()
LEFT_ARM_UP = _pose(left_shoulder=(0.0, 0.0, 1.3), right_shoulder=(0.0, 0.0, 1.3))  # right arm down
# Lying on the side along x with both arms stretched overhead: about 2.3 m long.
LYING = _pose(pelvis=(0.0, 0.0, 1.5708), left_shoulder=(0.0, 0.0, 1.5), right_shoulder=(0.0, 0.0, -1.5))


@pytest.fixture(scope="module")
def r():
    return Renderer(image_size=S)


def _mask(img):
    return (img != BG).any(-1)


def test_camera_convention():
    assert AZIMUTHS == (120.0, 150.0, 180.0, 210.0, 240.0)
    assert np.allclose(render.camera_direction(180, 0), [0, 0, 1])      # in front of the body
    assert np.allclose(render.camera_direction(90, 0), [-1, 0, 0])      # on the body's right
    assert np.allclose(render.camera_direction(180, 90), [0, 1, 0], atol=1e-12)
    R = render.look_at_rotation(render.camera_direction(120, render.ELEVATION_DEG))
    assert np.allclose(R.T @ R, np.eye(3))
    assert np.allclose(R[:, 2], render.camera_direction(120, render.ELEVATION_DEG))


def test_shapes_background_and_framing(r):
    imgs = r.render(torch.stack([REST, LYING]))
    assert imgs.shape == (2, 5, S, S, 3) and imgs.dtype == np.uint8
    one = r.render(REST.numpy())
    assert one.shape == (5, S, S, 3)
    assert np.array_equal(one, imgs[0])
    for img in imgs.reshape(-1, S, S, 3):
        m = _mask(img)
        # Corners and the whole border are background: nothing leaves the frame, even lying down.
        assert (img[[0, 0, -1, -1], [0, -1, 0, -1]] == BG).all()
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
        assert m.mean() > 0.03
        ys, xs = np.nonzero(m)
        assert abs((ys.min() + ys.max()) / 2 - S / 2) < 0.15 * S
        assert abs((xs.min() + xs.max()) / 2 - S / 2) < 0.15 * S
    # Size is meaningful: a standing 1.78 m body spans ~1.78 / 2.3 of the frame height from the front.
    ys = np.nonzero(_mask(imgs[0, 2]))[0]
    assert 0.65 < (ys.max() - ys.min() + 1) / S < 0.88


def test_views_differ_and_mirror(r):
    v = r.render(REST).astype(np.float32)
    def diff(a, b):
        return np.abs(a - b).mean()
    assert diff(v[0], v[2]) > 3 and diff(v[1], v[3]) > 3  # 120 vs 180, 150 vs 210
    # A symmetric pose seen from 120 and 240 degrees: mirror images of each other.
    plain, flipped = diff(v[0], v[4]), diff(v[0], v[4][:, ::-1])
    assert flipped < 0.2 * plain and flipped < 1.5
    assert diff(v[1], v[3][:, ::-1]) < 0.2 * diff(v[1], v[3])
    assert diff(v[2], v[2][:, ::-1]) < 1.5  # the front view of a symmetric pose is symmetric


def test_left_is_image_right_from_the_front(r):
    """Azimuth 180 looks at the body's front, so the body's left (+x) is on the image's right."""
    front = _mask(r.render(LEFT_ARM_UP)[2])
    top = front[: S // 3]
    assert top[:, S // 2 + 4:].sum() > 3 * top[:, : S // 2 - 4].sum()


def test_depth_and_determinism(r):
    poses = torch.stack([LEFT_ARM_UP, REST])
    a, d = r.render(poses, depth=True)
    assert d.shape == (2, 5, S, S) and d.dtype == np.float32
    m = _mask(a)
    # Depth covers the body; the colour mask only adds the anti-aliased fringe around it.
    assert not (d > 0)[~m].any()
    assert (m & (d == 0)).sum() < 0.25 * m.sum()
    # The camera is 3 m from the body's centre; from the front, the T-posed body is ~0.3 m deep.
    front = d[1, 2][d[1, 2] > 0]
    assert 2.7 < front.min() < 2.95 and 3.05 < front.max() < 3.3
    side = d[1, 0][d[1, 0] > 0]  # from 120 degrees the right arm points at the camera
    assert side.min() < front.min() - 0.4
    b = r.render(poses)
    assert np.array_equal(a, b)


def test_center_false_shows_translation():
    rr = Renderer(image_size=S, center=False)
    base = _mask(rr.render(REST)[2])
    moved = _mask(rr.render(REST, trans=torch.tensor([0.4, 0.0, 0.0]))[2])  # to the body's left
    assert np.nonzero(moved)[1].mean() > np.nonzero(base)[1].mean() + 0.1 * S
    rr.close()


def test_bad_input(r):
    with pytest.raises(OohmgError, match="NaN"):
        r.render(torch.full((24, 3), float("nan")))
    with pytest.raises(OohmgError, match="full_pose"):
        r.render(torch.zeros(3, 21, 3))
    with pytest.raises(OohmgError, match="shape"):
        r.render(np.zeros((2, 24, 4)))
    with pytest.raises(OohmgError):
        r.render("standing")
    with pytest.raises(OohmgError, match="trans"):
        r.render(torch.zeros(2, 24, 3), trans=torch.zeros(3, 3))
    with pytest.raises(OohmgError, match="image_size"):
        Renderer(image_size=0)
    with pytest.raises(OohmgError, match="contact_sheet"):
        contact_sheet(np.zeros((64, 64, 3)))


def test_contact_sheet_render_views_and_backend(r):
    imgs = render_views(REST, image_size=S)
    assert np.array_equal(imgs, r.render(REST))  # a second renderer shares the GL context correctly
    sheet = contact_sheet(imgs)
    assert sheet.shape == (S, 5 * S, 3)
    assert np.array_equal(sheet[:, 2 * S:3 * S], imgs[2])
    assert render.opengl_backend() in ("egl", "osmesa", "pyglet")
    assert render.opengl_backend() in render.check_opengl()
    # Renderers of other sizes interleave with this one without breaking it.
    big = Renderer(image_size=96).render(REST)
    assert big.shape == (5, 96, 96, 3)
    assert np.array_equal(r.render(REST), imgs)


def test_progress_bar(r, capsys):
    r.render(torch.stack([REST, REST]), progress=True)
    assert "rendering 5 views" in capsys.readouterr().err
    r.render(torch.stack([REST, REST]))  # N <= 64: no bar by default
    assert "rendering" not in capsys.readouterr().err


def test_backend_cannot_switch_after_opengl_import():
    """PyOpenGL fixes its platform when first imported: a GLX import first must be explained, not crash."""
    import os
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k not in ("PYOPENGL_PLATFORM", "DISPLAY")}
    code = ("import OpenGL.GL\nfrom oohmg_lite import render\nfrom oohmg_lite.errors import OohmgError\n"
            "try:\n    render.opengl_backend()\nexcept OohmgError as e:\n    print('ERR', e)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert "ERR OpenGL was already imported" in out.stdout and "PYOPENGL_PLATFORM=egl" in out.stdout
