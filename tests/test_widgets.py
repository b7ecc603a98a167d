"""Tests for oohmg_lite.classroom.widgets: in-place geometry updates, the motion player, the static fallback."""
import base64
import io

import numpy as np
import pytest
import torch
from PIL import Image

from oohmg_lite.classroom import viz, widgets
from oohmg_lite.body import load_body
from oohmg_lite.data import Clip
from oohmg_lite.errors import OohmgError
from oohmg_lite.skeleton import JOINT_INDEX, PELVIS_HEIGHT, forward_kinematics

LS = JOINT_INDEX["left_shoulder"]


@pytest.fixture(scope="module")
def body():
    return load_body()


def _arms_up():
    p = np.zeros((24, 3), np.float32)
    p[LS, 2] = 1.3                     # left arm from sideways (+x) up towards +y
    p[JOINT_INDEX["right_shoulder"], 2] = -1.3
    return p


def _clip(T=20):
    t = torch.arange(T) / 30.0
    pose = torch.zeros(T, 24, 3)
    pose[:, JOINT_INDEX["left_hip"], 0] = 0.6 * torch.sin(2 * np.pi * t)
    pose[:, LS, 2] = -1.2 + 2.0 * t
    trans = torch.stack([0.1 * t, PELVIS_HEIGHT + 0 * t, 1.2 * t], 1)
    return Clip(name="walk", fps=30, pose=pose, trans=trans)


def test_geometry_matches_body(body):
    v = widgets.PoseViewer(body=body)
    assert v.position_attribute.array.shape == (body.num_vertices, 3)
    assert v.normal_attribute.array.shape == (body.num_vertices, 3)
    assert v.geometry.attributes["position"] is v.position_attribute
    assert v.geometry.index.array.size == 3 * len(body.faces)
    # the rest pose stands on the floor: lowest vertex at y = 0, about 1.7-1.9 m tall
    y = v.position_attribute.array[:, 1]
    assert abs(y.min()) < 1e-6 and 1.6 < y.max() < 2.0
    n = np.linalg.norm(v.normal_attribute.array, axis=1)
    assert np.allclose(n, 1, atol=1e-4)
    assert v.renderer in v.children and v.renderer.scene is v.scene


def test_pose_updates_in_place(body):
    v = widgets.PoseViewer(body=body)
    ids = (v.renderer, v.scene, v.geometry, v.position_attribute, v.normal_attribute, v.mesh)
    model_ids = [w.model_id for w in ids]
    before = v.position_attribute.array.copy()
    v.pose = torch.from_numpy(_arms_up())
    after = v.position_attribute.array
    assert after[:, 1].max() > before[:, 1].max() + 0.2  # the hands rise above the head
    assert (v.renderer, v.scene, v.geometry, v.position_attribute, v.normal_attribute, v.mesh) == ids
    assert all(a is b for a, b in zip(ids, (v.renderer, v.scene, v.geometry, v.position_attribute,
                                             v.normal_attribute, v.mesh)))
    assert [w.model_id for w in ids] == model_ids
    assert v.geometry.attributes["position"] is v.position_attribute
    # the positions are the body's vertices (lifted onto the floor)
    ref = body.forward(torch.from_numpy(_arms_up())).vertices.numpy()
    lift = -ref[:, 1].min()
    assert np.allclose(after, ref + [0, lift, 0], atol=1e-5)
    # with a translation the body sits exactly there
    v.trans = [1.0, PELVIS_HEIGHT, -0.5]
    ref = body.forward(torch.from_numpy(_arms_up()), torch.tensor([1.0, PELVIS_HEIGHT, -0.5])).vertices.numpy()
    assert np.allclose(v.position_attribute.array, ref, atol=1e-5)
    assert np.allclose(v.joints[0], [1.0, PELVIS_HEIGHT, -0.5], atol=1e-6)


def test_mode_switch(body):
    v = widgets.PoseViewer(body=body, mode="skeleton")
    assert not v.mesh.visible and v.skeleton_lines.visible and v.joint_points.visible
    stale = v.position_attribute.array.copy()
    v.pose = _arms_up()   # in skeleton mode only the bones are sent...
    bones = v.skeleton_position_attribute.array
    assert bones.shape == (46, 3) and np.allclose(bones.reshape(23, 2, 3)[:, 1], v.joints[1:], atol=1e-6)
    assert np.array_equal(v.position_attribute.array, stale)
    v.mode = "mesh"       # ...and the mesh catches up when it is shown
    assert v.mesh.visible and not v.skeleton_lines.visible
    assert v.position_attribute.array[:, 1].max() > stale[:, 1].max() + 0.2
    v.mode = "both"
    assert v.mesh.visible and v.skeleton_lines.visible
    with pytest.raises(OohmgError, match="mode must be one of"):
        v.mode = "wireframe"


def test_set_joints(body):
    v = widgets.PoseViewer(body=body)
    j = forward_kinematics(torch.from_numpy(_arms_up()))  # pelvis at the origin: lifted onto the floor
    v.set_joints(j)
    assert v.mode == "skeleton" and not v.mesh.visible and v.pose is None
    shown = v.joint_position_attribute.array
    assert abs(shown[:, 1].min() - 0.02) < 1e-6
    assert np.allclose(shown - shown[0], (j - j[0]).numpy(), atol=1e-6)
    with pytest.raises(OohmgError, match="joints only"):
        v.mode = "mesh"
    v.pose = np.zeros((24, 3))  # a pose brings the mesh back
    v.mode = "mesh"
    assert v.mesh.visible


def _rig_vertices(mp):
    """World vertices of what the rig shows now: each group's rotation and position applied to its part."""
    from scipy.spatial.transform import Rotation
    out = []
    for g in mp.rig.groups:
        R, p = Rotation.from_quat(g.quaternion).as_matrix(), np.array(g.position)
        out += [c.geometry.attributes["position"].array @ R.T + p for c in g.children
                if isinstance(c, widgets.three.Mesh)]
    return np.concatenate(out)


def test_motion_player_sends_the_motion_once_as_a_clip(body):
    """The mannequin's motion goes to the browser as one three.js AnimationClip: 48 tracks (24 joint groups,
    position and rotation) with a keyframe every 1/fps s that reproduce every frame's mesh."""
    from scipy.spatial.transform import Rotation
    clip = _clip(20)
    mp = widgets.MotionPlayer(clip, body=body)
    assert mp.browser_playback and mp.fps == 30 and mp.slider.max == 19
    assert mp.play is mp.action and mp.action.clip is mp.clip and mp.action.loop == "LoopRepeat"
    tracks = {t.name: t for t in mp.clip.tracks}
    assert len(tracks) == 48 and abs(mp.clip.duration - 19 / 30) < 1e-6
    times = tracks["joint0.position"].times
    assert len(times) == 20 and np.allclose(np.diff(times), 1 / 30, atol=1e-6)
    # the tracks hold the frames: frame 13 rebuilt from them is the body's own mesh at frame 13
    ref = body.forward(clip.pose[13], clip.trans[13])
    for j in (0, 7, 16):
        pos = tracks[f"joint{j}.position"].values.reshape(20, 3)[13]
        q = tracks[f"joint{j}.quaternion"].values.reshape(20, 4)
        assert np.allclose(pos, ref.joints[j].numpy(), atol=1e-5)
        assert (np.sum(q[1:] * q[:-1], -1) > 0).all()           # no sign flips: slerp takes the short way
        R = Rotation.from_quat(q[13]).as_matrix()
        assert np.allclose(R, forward_kinematics(clip.pose[13], clip.trans[13], return_transforms=True)[1][j],
                           atol=1e-5)
    # the slider scrubs: the groups move to the frame, the action's time follows
    for t in (13, 4, 19):
        mp.slider.value = t
        assert np.allclose(_rig_vertices(mp), body.forward(clip.pose[t], clip.trans[t]).vertices.numpy(), atol=1e-5)
        assert abs(mp.action.time - t / 30) < 1e-9 and mp.label.value.startswith(f"{t} / 19")
    # the browser's time coming back (pause) moves the slider
    mp.action.time = 0.3
    assert mp.frame == 9
    mp.fps_control.value = 15
    assert mp.action.timeScale == 0.5
    mp.loop_control.value = False
    assert mp.action.loop == "LoopOnce" and mp.action.clampWhenFinished
    mp.mode = "skeleton"
    assert not any(m.visible for m in mp.rig.meshes) and all(line.visible for line in mp.rig.lines)
    assert mp.mode == "skeleton" and not mp.viewer.mesh.visible
    with pytest.raises(OohmgError, match="frame must be in"):
        mp.frame = 20
    # a motion 10x longer sends 10x the keyframes and not one widget more
    long = widgets.MotionPlayer(_clip(200), body=body)
    assert len(long.clip.tracks) == 48 and len(long.clip.tracks[0].times) == 200
    assert len(long.rig.groups) == len(mp.rig.groups) == 24


def test_motion_player_other_inputs(body):
    clip = _clip(6)
    mp = widgets.MotionPlayer(clip.pose, trans=clip.trans, fps=12, body=body, loop=False)
    assert mp.fps == 12 and mp.action.loop == "LoopOnce" and not mp.loop_control.value
    assert np.allclose(np.diff(mp.clip.tracks[0].times), 1 / 12, atol=1e-6)
    mp2 = widgets.MotionPlayer((clip.pose, clip.trans), body=body)
    assert mp2.fps == 30 and np.allclose(mp2.frames_vertices, mp.frames_vertices)
    # without trans the whole motion is lifted once so that its lowest vertex touches the floor
    mp3 = widgets.MotionPlayer(clip.pose, body=body)
    assert abs(mp3.frames_vertices[..., 1].min()) < 1e-6
    mp3.frame = 2
    assert np.allclose(_rig_vertices(mp3), mp3.frames_vertices[2], atol=1e-5)
    # joints only: no rotations to animate, so Python poses each frame (an ipywidgets Play clock)
    j = clip.joints()
    mj = widgets.MotionPlayer(joints=j, body=body, fps=10)
    assert not mj.browser_playback and mj.mode == "skeleton" and mj.slider.max == 5
    assert mj.play.interval == 100 and mj._link.source[0] is mj.play
    mj.slider.value = 3
    assert np.allclose(mj.viewer.joint_position_attribute.array, j[3].numpy(), atol=1e-6)
    mj.fps_control.value = 20
    assert mj.play.interval == 50
    with pytest.raises(OohmgError, match="joints only"):
        mj.mode = "mesh"


def _png(bundle):
    raw = base64.b64decode(bundle["image/png"])
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    return Image.open(io.BytesIO(raw))


def test_mimebundle(body):
    v = widgets.PoseViewer(pose=_arms_up(), body=body)
    b = v._repr_mimebundle_()
    assert b["text/plain"] == f"PoseViewer(mode='mesh', {len(body.faces)} faces)"
    assert b["application/vnd.jupyter.widget-view+json"]["model_id"] == v.model_id
    im = _png(b)
    assert im.format == "PNG" and im.size == (240, 240)
    arr = np.asarray(im.convert("RGB")).astype(int)
    mannequin = np.array(viz.SKIN_RGB)
    assert (np.abs(arr - mannequin).sum(-1) < 90).sum() > 300  # mannequin-coloured pixels are drawn
    v.mode = "skeleton"
    arr = np.asarray(_png(v._repr_mimebundle_()).convert("RGB")).astype(int)
    blue = np.array([int(viz.LEFT_COLOUR[i:i + 2], 16) for i in (1, 3, 5)])
    assert (np.abs(arr - blue).sum(-1) < 60).sum() > 30
    assert set(v._repr_mimebundle_(include=["text/plain"])) == {"text/plain"}
    # through IPython's display machinery, as a notebook would call it
    from IPython.core.formatters import DisplayFormatter
    data, _ = DisplayFormatter().format(v)
    assert {"text/plain", "image/png", "application/vnd.jupyter.widget-view+json"} <= set(data)
    mp = widgets.MotionPlayer(_clip(10), body=body)
    b = mp._repr_mimebundle_()
    assert b["text/plain"] == f"MotionPlayer(10 frames at 30 fps, mode='mesh', {len(body.faces)} faces)"
    im = _png(b)
    assert im.size[0] > 3 * im.size[1]  # a filmstrip: a wide picture
    assert b["application/vnd.jupyter.widget-view+json"]["model_id"] == mp.model_id


def test_bad_input(body):
    with pytest.raises(OohmgError, match=r"shape \(24, 3\)"):
        widgets.PoseViewer(pose=np.zeros((23, 3)), body=body)
    v = widgets.PoseViewer(body=body)
    before = v.position_attribute.array.copy()
    bad = _arms_up()
    bad[3, 1] = np.nan
    with pytest.raises(OohmgError, match="NaN"):
        v.pose = bad
    assert np.array_equal(v.position_attribute.array, before)  # a refused pose changes nothing
    with pytest.raises(OohmgError, match=r"trans must have shape \(3\)"):
        v.trans = [0, 1]
    with pytest.raises(OohmgError, match="mode must be one of"):
        widgets.PoseViewer(body=body, mode="wire")
    with pytest.raises(OohmgError, match=r"shape \(24, 3\)"):
        v.set_joints(np.zeros((24, 2)))
    with pytest.raises(OohmgError, match=r"pose must have shape \(T, 24, 3\)"):
        widgets.MotionPlayer(np.zeros((5, 22, 3)), body=body)
    with pytest.raises(OohmgError, match=r"trans must have shape \(5, 3\)"):
        widgets.MotionPlayer(np.zeros((5, 24, 3)), trans=np.zeros((4, 3)), body=body)
    with pytest.raises(OohmgError, match="fps must be positive"):
        widgets.MotionPlayer(np.zeros((5, 24, 3)), fps=0, body=body)
    with pytest.raises(OohmgError, match="NaN"):
        widgets.MotionPlayer(joints=np.full((5, 24, 3), np.inf), body=body)
    with pytest.raises(OohmgError, match="needs a clip"):
        widgets.MotionPlayer(body=body)


def test_3d_views_tint_the_left_limbs_like_the_figures():
    """Issue 11: left limbs tinted in every 3D view, so the left/right confusion can be seen."""
    from oohmg_lite.body import load_body
    from oohmg_lite.classroom.widgets import MotionPlayer, PoseViewer
    from oohmg_lite.skeleton import JOINT_INDEX
    body = load_body()
    vj = np.asarray(body.vertex_joint)
    colours = np.asarray(PoseViewer(body=body).geometry.attributes["color"].array)
    left, right = (colours[vj == JOINT_INDEX[f"{s}_elbow"]].mean(0) for s in ("left", "right"))
    assert left[2] - left[0] > 0.1 and right[0] - right[2] > 0.1     # left bluish, right the mannequin's warm tone
    torso = colours[vj == JOINT_INDEX["spine2"]].mean(0)
    assert np.allclose(torso, right, atol=0.05)                       # only the left side changes
    player = MotionPlayer(torch.zeros(3, 24, 3), fps=20, body=body)
    parts = [np.asarray(m.geometry.attributes["color"].array).mean(0) for m in player.rig.meshes]
    bluish = sum(c[2] - c[0] > 0.1 for c in parts)
    assert 0 < bluish < len(parts) / 2 + 1                            # the left parts, not the torso or the right
