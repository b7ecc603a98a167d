"""Tests for oohmg_lite.classroom.viz: figure structure, projections, GIF frames, atomic files."""
import numpy as np
import pytest
import torch
from PIL import Image

from oohmg_lite.classroom import viz
from oohmg_lite.body import load_body
from oohmg_lite.errors import OohmgError
from oohmg_lite.skeleton import JOINT_INDEX, PELVIS_HEIGHT, forward_kinematics

HEAD, PELVIS = JOINT_INDEX["head"], JOINT_INDEX["pelvis"]


def _poses(n=4):
    p = torch.zeros(n, 24, 3)
    p[1:, JOINT_INDEX["left_shoulder"], 2] = -1.2           # left arm down
    p[2:, JOINT_INDEX["left_hip"], 0] = -1.0                # left leg forward
    p[3:, JOINT_INDEX["right_elbow"], 1] = 1.5
    return p


def _walk(T=12):
    t = torch.arange(T) / 10.0
    pose = torch.zeros(T, 24, 3)
    pose[:, JOINT_INDEX["left_hip"], 0] = 0.5 * torch.sin(2 * np.pi * t)
    pose[:, JOINT_INDEX["right_hip"], 0] = -0.5 * torch.sin(2 * np.pi * t)
    trans = torch.stack([0 * t, PELVIS_HEIGHT + 0 * t, 0.8 * t], 1)
    return pose, trans


def _display_rc(ax, fig, p3):
    """World point -> (row, col) in the rendered image (row 0 at the top)."""
    fig.canvas.draw()
    if ax.name == "3d":
        from mpl_toolkits.mplot3d import proj3d
        q = viz._to_plot3d(np.asarray(p3))
        x, y, _ = proj3d.proj_transform(q[0], q[1], q[2], ax.get_proj())
        px = ax.transData.transform((x, y))
    else:
        px = ax.transData.transform(viz.project(p3, ax._oohmg_view))
    h = fig.bbox.height
    return h - px[1], px[0]


@pytest.mark.parametrize("view", ["front", "side", "3d"])
def test_head_above_pelvis_in_image(view):
    fig = viz._new_figure(3, 3)
    ax = fig.add_subplot(1, 1, 1, projection="3d" if view == "3d" else None)
    ax._oohmg_view = view
    j = forward_kinematics(torch.zeros(24, 3)).numpy()
    viz.plot_skeleton(ax, j, view)
    viz._frame_limits(ax, j, view)
    r_head, _ = _display_rc(ax, fig, j[HEAD])
    r_pelvis, _ = _display_rc(ax, fig, j[PELVIS])
    assert r_head < r_pelvis - 40  # at least 40 px higher on a 300 px picture
    # upside down (root turned by pi about z): the head must then be below the pelvis
    flip = torch.zeros(24, 3)
    flip[0, 2] = np.pi
    jf = forward_kinematics(flip).numpy()
    fig2 = viz._new_figure(3, 3)
    ax2 = fig2.add_subplot(1, 1, 1, projection="3d" if view == "3d" else None)
    ax2._oohmg_view = view
    viz.plot_skeleton(ax2, jf, view)
    viz._frame_limits(ax2, jf, view)
    assert _display_rc(ax2, fig2, jf[HEAD])[0] > _display_rc(ax2, fig2, jf[PELVIS])[0] + 40


def test_front_and_side_orientation_and_colours():
    j = forward_kinematics(torch.zeros(24, 3)).numpy()
    # front: the body's left hand on the picture's right; side: the toes point to the picture's right
    f = viz.project(j, "front")
    assert f[JOINT_INDEX["left_hand"], 0] > 0.5 > -0.5 > f[JOINT_INDEX["right_hand"], 0]
    s = viz.project(j, "side")
    assert s[JOINT_INDEX["left_foot"], 0] > s[JOINT_INDEX["left_ankle"], 0] + 0.05
    fig = viz._new_figure(3, 3)
    ax = fig.add_subplot(1, 1, 1)
    lines = viz.plot_skeleton(ax, j, "front", legend=True)
    labels = {t.get_text() for t in ax.get_legend().get_texts()}
    assert labels == {"left", "right"}
    assert lines["left"].get_color() == viz.LEFT_COLOUR and lines["right"].get_color() == viz.RIGHT_COLOUR
    # the left bones (from the pelvis / spine out) lie on the picture's right half in the rest pose
    xl, xr = lines["left"].get_xdata(), lines["right"].get_xdata()
    assert np.nanmin(xl) >= 0 and np.nanmax(xl) > 0.7 and np.nanmax(xr) <= 0 and np.nanmin(xr) < -0.7


@pytest.mark.parametrize("view", ["front", "side", "3d"])
def test_pose_grid_axes(view):
    j = forward_kinematics(_poses(5)).numpy()
    fig = viz.pose_grid(j, titles=list("abcde"), ncols=3, view=view)
    assert len(fig.axes) == 5
    assert [a.get_title() for a in fig.axes] == list("abcde")
    assert all((a.name == "3d") == (view == "3d") for a in fig.axes)
    # a list of (24, 3) works too, a single (24, 3) gives one panel
    assert len(viz.pose_grid(list(j[:2])).axes) == 2
    assert len(viz.pose_grid(j[0]).axes) == 1


def test_pose_grid_mesh_decimated():
    body = load_body()
    fig = viz.pose_grid(poses=_poses(2), view="front", mesh=True, max_faces=1500)
    assert len(fig.axes) == 2
    polys = [c for c in fig.axes[0].collections if hasattr(c, "get_paths")]
    n = max(len(c.get_paths()) for c in polys)
    assert 300 < n <= 1500 < len(body.faces)
    fig3 = viz.pose_grid(poses=_poses(2), view="3d", mesh=True, max_faces=1500)
    assert len(fig3.axes) == 2
    with pytest.raises(OohmgError, match="needs poses"):
        viz.pose_grid(forward_kinematics(_poses(2)).numpy(), mesh=True)


def test_decimation_keeps_the_shape():
    body = load_body()
    cluster, faces, colours = viz.decimate(body, 2000)
    assert len(faces) <= 2000 and faces.max() == cluster.max() and colours.shape == (cluster.max() + 1, 3)
    pose = _poses(4)[3]
    v = body.forward(pose).vertices.numpy()
    vc = viz.cluster_vertices(v, cluster)
    # every original vertex lies within a few cm of its cluster's mean, even in a bent pose
    assert np.linalg.norm(v - vc[cluster], axis=1).max() < 0.06
    # and the decimated body spans the same box
    assert np.abs(vc.max(0) - v.max(0)).max() < 0.03 and np.abs(vc.min(0) - v.min(0)).max() < 0.03


def test_view_strip():
    imgs = np.random.default_rng(0).integers(0, 255, (5, 32, 24, 3), dtype=np.uint8)
    fig = viz.view_strip(imgs)
    assert len(fig.axes) == 5
    assert [a.get_title() for a in fig.axes] == [f"azimuth {a}\N{DEGREE SIGN}" for a in (120, 150, 180, 210, 240)]
    fig2 = viz.view_strip(np.stack([imgs, imgs]), azimuths=[0, 1, 2, 3, 4], titles=["x", "y"])
    assert len(fig2.axes) == 10 and fig2.axes[1].get_title() == "azimuth 1\N{DEGREE SIGN}"
    with pytest.raises(OohmgError, match="3 azimuths for 5 views"):
        viz.view_strip(imgs, azimuths=[1, 2, 3])
    with pytest.raises(OohmgError, match="shape"):
        viz.view_strip(imgs[..., 0])


def test_motion_filmstrip():
    pose, trans = _walk(30)
    j = forward_kinematics(pose, trans).numpy()
    fig = viz.motion_filmstrip(j, n=6, fps=10)
    assert len(fig.axes) == 7  # 6 frames + the top-view path
    assert fig.axes[-1].get_title() == "path (top)"
    assert fig.axes[0].get_title() == "t=0.00s" and fig.axes[5].get_title() == "t=2.90s"
    # the ground line sits under the feet in every panel
    g = fig.axes[2].lines[-1].get_ydata()[0]
    assert abs(g - (j[..., 1].min() - 0.02)) < 1e-9
    assert len(viz.motion_filmstrip(j, n=4, trajectory=False).axes) == 4
    assert len(viz.motion_filmstrip(j[:3], n=8).axes) == 4  # no more panels than frames


def test_heatmap():
    m = np.arange(12.0).reshape(3, 4)
    fig = viz.heatmap(m, ["a", "b", "c"], ["w", "x", "y", "z"], title="t")
    assert len(fig.axes) == 2  # the matrix + its colour bar
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert len(texts) == 12 and "11.00" in texts
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["a", "b", "c"]
    with pytest.raises(OohmgError, match="2 row labels for 3 rows"):
        viz.heatmap(m, ["a", "b"])
    with pytest.raises(OohmgError, match="2D"):
        viz.heatmap(np.zeros(3))


def test_animate_gif_frames(tmp_path):
    pose, trans = _walk(12)
    j = forward_kinematics(pose, trans)
    p = viz.animate_gif(j, tmp_path / "walk.gif", fps=20)
    im = Image.open(p)
    assert im.format == "GIF" and im.n_frames == 12 and im.info["duration"] == 50 and im.info["loop"] == 0
    # a motion that does not move still keeps all its frames (the time stamp differs)
    still = viz.animate_gif(j[:1].repeat(5, 1, 1), tmp_path / "still.gif", view="front")
    assert Image.open(still).n_frames == 5
    # pose + trans with the mesh, every 3rd frame, in 3D: 4 frames at 3 x 50 ms
    q = viz.animate_gif(path=tmp_path / "mesh.gif", pose=pose, trans=trans, fps=20, mesh=True, view="3d",
                        stride=3)
    im = Image.open(q)
    assert im.n_frames == 4 and im.info["duration"] == 150
    assert sorted(x.name for x in tmp_path.iterdir()) == ["mesh.gif", "still.gif", "walk.gif"]


def test_animate_gif_is_atomic(tmp_path, monkeypatch):
    j = forward_kinematics(*_walk(4))
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OohmgError, match="cannot write"):
        viz.animate_gif(j, blocker / "x.gif")
    bad = j.clone()
    bad[2, 5, 1] = float("nan")
    with pytest.raises(OohmgError, match="NaN"):
        viz.animate_gif(bad, tmp_path / "nan.gif")
    # a failure half-way through writing leaves neither the file nor a temporary
    real_save = Image.Image.save

    def broken_save(self, fp, *a, **k):
        with open(fp, "wb") as f:
            f.write(b"GIF89a partial")
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(Image.Image, "save", broken_save)
    with pytest.raises(OohmgError, match="No space left"):
        viz.animate_gif(j, tmp_path / "half.gif")
    monkeypatch.setattr(Image.Image, "save", real_save)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["file"]


def test_save_png(tmp_path):
    fig = viz.pose_grid(forward_kinematics(_poses(2)).numpy())
    p = viz.save_png(fig, tmp_path / "sub" / "g.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Image.open(p).size == (2 * 192, 240)  # 2 panels of 1.92 x 2.4 inches at 100 dpi
    assert viz.figure_png(fig)[:4] == b"\x89PNG"


def test_bad_input():
    with pytest.raises(OohmgError, match=r"shape \(24, 3\) or \(N, 24, 3\)"):
        viz.pose_grid(np.zeros((3, 23, 3)))
    with pytest.raises(OohmgError, match="NaN"):
        viz.pose_grid(np.full((24, 3), np.nan))
    with pytest.raises(OohmgError, match="view must be one of"):
        viz.pose_grid(np.zeros((24, 3)), view="back")
    with pytest.raises(OohmgError, match="titles"):
        viz.pose_grid(np.zeros((2, 24, 3)), titles=["one"])
    with pytest.raises(OohmgError, match="exactly one"):
        viz.pose_grid()
    with pytest.raises(OohmgError, match="trans"):
        viz.pose_grid(poses=torch.zeros(2, 24, 3), trans=torch.zeros(3, 3))
    fig = viz._new_figure(2, 2)
    with pytest.raises(OohmgError, match="needs a 3D axis"):
        viz.plot_skeleton(fig.add_subplot(1, 1, 1), np.zeros((24, 3)), "3d")


def test_figures_show_themselves_in_a_notebook():
    # built without pyplot, so the figure must carry its own PNG for IPython
    from IPython.core.formatters import DisplayFormatter
    fig = viz.heatmap(np.eye(3))
    data, _ = DisplayFormatter().format(fig)
    assert base64_png(data["image/png"])[:8] == b"\x89PNG\r\n\x1a\n"


def base64_png(value):
    import base64
    return base64.b64decode(value) if isinstance(value, str) else value


def test_left_tint_colours_the_left_limbs_only():
    from oohmg_lite.body import load_body
    body = load_body()
    cluster, faces, colours = viz.decimate(body, 2000)
    tinted = viz.tint_left(body, cluster, colours)
    part = np.zeros(int(cluster.max()) + 1, dtype=np.int64)
    part[cluster] = body.vertex_joint                      # clusters never mix parts (decimate keys on the part)
    side = np.array(viz.SIDE)[part]
    blue = np.array([int(viz.LEFT_COLOUR[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    moved = np.abs(tinted - colours).sum(1) > 1e-9
    assert moved[side == "left"].all() and not moved[side != "left"].any()
    # the left parts are half-way to the legend's blue: bluer than the right parts by a clear margin
    assert np.abs(tinted[side == "left"] - blue).sum(1).max() < np.abs(colours[side == "left"] - blue).sum(1).min()
    assert tinted[side == "left", 2].mean() > tinted[side == "right", 2].mean() + 0.1
    fig = viz.pose_grid(poses=torch.zeros(1, 24, 3), mesh=True, left_tint=True)
    assert len(fig.axes) == 1


def _squat_and_kick():
    """A squat with the arms forward and a front kick: poses whose shape is mostly in depth (z)."""
    p = torch.zeros(2, 24, 3)
    for hip, knee in (("left_hip", "left_knee"), ("right_hip", "right_knee")):
        p[0, JOINT_INDEX[hip], 0], p[0, JOINT_INDEX[knee], 0] = -1.6, 2.0
    p[0, JOINT_INDEX["left_shoulder"], 1], p[0, JOINT_INDEX["right_shoulder"], 1] = -1.57, 1.57  # arms straight ahead
    p[1, JOINT_INDEX["right_hip"], 0] = -1.5                                   # right leg kicked forward
    p[1, JOINT_INDEX["left_shoulder"], 2], p[1, JOINT_INDEX["right_shoulder"], 2] = -1.3, 1.3
    return p


def _x_extent(ax):
    """Horizontal extent (m) of everything a panel's bones span (NaN breaks ignored)."""
    xs = np.concatenate([ln.get_xdata() for ln in ax.lines if len(ln.get_xdata()) > 2])
    return float(np.nanmax(xs) - np.nanmin(xs))


def test_pose_grid_views_front_and_side():
    p = torch.cat([torch.zeros(1, 24, 3), _squat_and_kick()])                   # rest, squat, kick
    j = forward_kinematics(p).numpy()
    fig = viz.pose_grid(j, titles=["rest", "squat", "kick"], views=("front", "side"), ncols=3,
                        title="front and side")
    axes = fig.axes
    assert len(axes) == 6                                                        # 3 poses x 2 views
    assert [a.get_title() for a in axes] == ["rest", "", "squat", "", "kick", ""]
    assert [a.texts[0].get_text() for a in axes] == ["front", "side"] * 3
    assert fig._suptitle.get_text() == "front and side"
    # the legend once, for the figure, not in a panel
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["left", "right"]
    assert all(a.get_legend() is None for a in axes)
    # one scale: every panel spans the same width and height in metres
    spans = {(round(np.ptp(a.get_xlim()), 9), round(np.ptp(a.get_ylim()), 9)) for a in axes}
    assert len(spans) == 1
    front, side = axes[0::2], axes[1::2]
    # the T-pose is wide from the front (arm span ~1.6 m) and thin from the side (< 0.4 m) ...
    assert _x_extent(front[0]) > 1.4 and _x_extent(side[0]) < 0.4
    # ... and the squat (knees and arms forward) and the kick (leg forward) are the other way round
    for f, s in zip(front[1:], side[1:]):
        assert _x_extent(s) > _x_extent(f) + 0.1  # measured: squat 0.61 vs 0.48 m, kick 0.93 vs 0.68 m
    # side view: the kicked right foot is towards the picture's right (the body faces right), ahead of the pelvis
    kick_side = viz.project(j[2], "side")
    assert kick_side[JOINT_INDEX["right_ankle"], 0] > kick_side[JOINT_INDEX["pelvis"], 0] + 0.6
    # and each limb stays inside its panel (framed on the middle of the pose, not its mean)
    for a, pose in zip(side, j):
        q = viz.project(pose, "side")
        assert a.get_xlim()[0] < q[:, 0].min() and q[:, 0].max() < a.get_xlim()[1]


def test_pose_grid_views_mesh_tint_and_layout():
    p = _squat_and_kick()
    fig = viz.pose_grid(poses=p, mesh=True, left_tint=True, views=("front", "side", "3d"), ncols=1,
                        max_faces=800)
    assert len(fig.axes) == 6 and [a.name == "3d" for a in fig.axes] == [False, False, True] * 2
    assert all(a.get_title() == "" for a in fig.axes)                           # no titles given
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["body's left (tinted)"]
    assert np.allclose(fig.legends[0].legend_handles[0].get_facecolor()[:3], viz.tint_colour())
    # rows in order: pose 0 front, side, 3d, then pose 1 (one column)
    tops = [a.get_position().y1 for a in fig.axes]
    assert tops == sorted(tops, reverse=True)
    # without views, the figure is the one-view grid it always was (one panel per pose, legend in panel 0)
    one = viz.pose_grid(forward_kinematics(p).numpy(), titles=["a", "b"])
    assert len(one.axes) == 2 and one.axes[0].get_legend() is not None and not one.legends
    with pytest.raises(OohmgError, match="view must be one of"):
        viz.pose_grid(forward_kinematics(p).numpy(), views=("front", "back"))
    with pytest.raises(OohmgError, match="at least one view"):
        viz.pose_grid(forward_kinematics(p).numpy(), views=())
    with pytest.raises(OohmgError, match="2 poses"):
        viz.pose_grid(forward_kinematics(p).numpy(), views=("front",), titles=["x"])


def test_titles_and_axis_labels():
    j = forward_kinematics(_walk(10)[0], _walk(10)[1]).numpy()
    fig = viz.motion_filmstrip(j, n=4, fps=10, title="a walk")
    assert fig._suptitle.get_text() == "a walk"
    # the panels keep their own titles below the strip's title
    assert fig.axes[0].get_position().y1 < fig._suptitle.get_position()[1]
    imgs = np.zeros((5, 8, 8, 3), np.uint8)
    assert viz.view_strip(imgs, title="five views")._suptitle.get_text() == "five views"
    assert viz.view_strip(imgs)._suptitle is None
    h = viz.heatmap(np.eye(2), xlabel="poses", ylabel="texts")
    assert (h.axes[0].get_xlabel(), h.axes[0].get_ylabel()) == ("poses", "texts")
    g = viz.pose_grid(j[:2], title="two frames")
    assert g._suptitle.get_text() == "two frames" and g.get_figheight() == pytest.approx(2.4 + 0.3)
