"""Tests for oohmg_lite.data: the shipped DeepMimic clips (is the retarget right?), clip operations, AMASS."""
import math

import numpy as np
import pytest
import torch

from oohmg_lite import data, skeleton as sk
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_matrix, geodesic_angle

J = sk.JOINT_INDEX
EXPECTED = {"walk", "run", "jump", "kick", "punch", "dance_a", "dance_b", "backflip", "cartwheel", "crawl",
            "roll", "spin", "spinkick", "getup_facedown", "getup_faceup"}


@pytest.fixture(scope="module")
def clips():
    return {c.name: c for c in data.load_clips()}


def _pelvis_rot(clip):
    return axis_angle_to_matrix(clip.pose[:, 0])


def test_clip_list_and_shapes(clips):
    assert set(data.list_clips()) == EXPECTED and len(data.list_clips()) == 15
    for c in clips.values():
        T = len(c)
        assert T >= 20 and c.fps == 30.0
        assert c.pose.shape == (T, 24, 3) and c.pose.dtype == torch.float32
        assert c.trans.shape == (T, 3) and c.trans.dtype == torch.float32
        assert c.joints().shape == (T, 24, 3)
        # Joints DeepMimic lacks stay at identity; the mapped ones actually move.
        for n in ("left_collar", "right_collar", "head", "left_foot", "right_foot", "left_wrist",
                  "right_wrist", "left_hand", "right_hand"):
            assert c.pose[:, J[n]].abs().max() == 0, (c.name, n)
        for n in ("pelvis", "left_knee", "right_hip", "left_shoulder", "right_elbow"):
            assert c.pose[:, J[n]].norm(dim=-1).max() > 0.05, (c.name, n)
    for n in ("spine1", "spine2", "spine3", "neck"):  # still in some clips (run's neck), not in all
        assert max(float(c.pose[:, J[n]].norm(dim=-1).max()) for c in clips.values()) > 0.3, n
    assert abs(clips["walk"].duration - 38 / 30) < 1e-6


def test_unknown_clip_lists_known_names():
    with pytest.raises(OohmgError, match="unknown motion clip 'moonwalk'.*backflip.*walk"):
        data.load_clip("moonwalk")


def test_clip_validates_shapes():
    with pytest.raises(OohmgError, match=r"\(T, 24, 3\)"):
        data.Clip("x", 30, torch.zeros(5, 22, 3), torch.zeros(5, 3))
    with pytest.raises(OohmgError, match="trans"):
        data.Clip("x", 30, torch.zeros(5, 24, 3), torch.zeros(4, 3))
    with pytest.raises(OohmgError, match="fps"):
        data.Clip("x", 0, torch.zeros(5, 24, 3), torch.zeros(5, 3))


# --------------------------------------------------------------------------- is the retarget right?
M = torch.tensor([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # DeepMimic axes -> kit axes
QUATS = {"chest": 8, "neck": 12, "right_hip": 16, "right_ankle": 21, "right_shoulder": 25, "left_hip": 30,
         "left_ankle": 35, "left_shoulder": 39}
ANGLES = {"right_knee": 20, "right_elbow": 29, "left_knee": 34, "left_elbow": 43}
BONES = [("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"),
         ("right_knee", "right_ankle"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist")]


def _deepmimic_joints(name, source_frames):
    """Joint positions of DeepMimic's humanoid posed by pybullet itself, in the kit's axes."""
    import json
    from pathlib import Path
    p = pytest.importorskip("pybullet")
    import pybullet_data
    root = Path(pybullet_data.getDataPath())
    rows = json.loads((root / f"data/motions/humanoid3d_{name}.txt").read_text())["Frames"]
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(root / "humanoid/humanoid.urdf"), globalScaling=0.25, useFixedBase=True,
                          flags=p.URDF_MAINTAIN_LINK_ORDER, physicsClientId=cid)
        idx = {p.getJointInfo(body, k, physicsClientId=cid)[1].decode(): k
               for k in range(p.getNumJoints(body, physicsClientId=cid))}
        out = []
        for f in source_frames:
            r = rows[f]
            p.resetBasePositionAndOrientation(body, r[1:4], r[5:8] + [r[4]], physicsClientId=cid)
            for n, i in QUATS.items():
                p.resetJointStateMultiDof(body, idx[n], r[i + 1:i + 4] + [r[i]], physicsClientId=cid)
            for n, i in ANGLES.items():
                p.resetJointState(body, idx[n], r[i], physicsClientId=cid)
            pos = {n: p.getLinkState(body, k, computeForwardKinematics=True, physicsClientId=cid)[4]
                   for n, k in idx.items()}
            pos["root"] = r[1:4]
            out.append({n: M @ torch.tensor(v, dtype=torch.float32) for n, v in pos.items()})
        return out
    finally:
        p.disconnect(cid)


@pytest.mark.parametrize("name,pairs", [
    ("walk", [(0, 0), (10, 10), (25, 25)]),          # 30 fps source: one to one
    ("crawl", [(20, 40), (60, 120)]),                # 60 fps source: every other frame
    ("backflip", [(15, 8), (30, 16), (45, 24)]),     # 16 fps source: frames whose times coincide
    ("cartwheel", [(40, 80)]),
])
def test_joint_positions_match_deepmimic(clips, name, pairs):
    dm = _deepmimic_joints(name, [s for _, s in pairs])
    S = clips[name].joints()
    leg_dm = float((dm[0]["left_knee"] - dm[0]["left_hip"]).norm() + (dm[0]["left_ankle"] - dm[0]["left_knee"]).norm())
    leg_kit = float(sk.REST_OFFSETS[J["left_knee"]].norm() + sk.REST_OFFSETS[J["left_ankle"]].norm())
    scale = leg_kit / leg_dm
    for (k, _), D in zip(pairs, dm):
        # Limb bones point exactly where DeepMimic's do (scale-free: directions).
        for a, b in BONES:
            u, v = S[k, J[b]] - S[k, J[a]], D[b] - D[a]
            assert torch.dot(u, v) / (u.norm() * v.norm()) > 0.9999, (name, k, a, b)
        # The hip centre follows DeepMimic's root, scaled by the leg ratio (horizontally; vertically offset
        # by the constant that puts the feet on the floor).
        hip = (S[k, J["left_hip"]] + S[k, J["right_hip"]]) / 2
        assert torch.allclose(hip[[0, 2]], scale * D["root"][[0, 2]], atol=2e-3), (name, k)
        # Torso axis (hip centre -> neck) within a few degrees: the chest is spread over three spine joints.
        u, v = S[k, J["neck"]] - hip, D["neck"] - D["root"]
        assert math.degrees(math.acos(float(torch.dot(u, v) / (u.norm() * v.norm())))) < 3.0
        # Whole-body positions agree up to the skeletons' different proportions (SMPL's torso is longer).
        err = torch.stack([(S[k, J[n]] - hip) - scale * (D[n] - D["root"]) for n in
                           ("left_knee", "right_knee", "left_ankle", "right_ankle")]).norm(dim=-1)
        assert err.max() < 0.06, (name, k, err)


def test_walk_feet_alternate(clips):
    c = clips["walk"]
    Jt = c.joints()
    fwd = _pelvis_rot(c)[:, :, 2]  # the pelvis's +z: where the body faces
    d = ((Jt[:, J["left_ankle"]] - Jt[:, J["right_ankle"]]) * fwd).sum(-1)
    changes = int(((d[1:] > 0) != (d[:-1] > 0)).sum())
    assert changes >= 2 and d.max() > 0.2 and d.min() < -0.2  # one clip = one gait cycle, 2 steps


def test_walk_travels_forward_on_the_floor(clips):
    c = clips["walk"]
    disp = c.trans[-1] - c.trans[0]
    assert disp[[0, 2]].norm() > 1.0 and abs(disp[1]) < 0.05
    fwd = _pelvis_rot(c)[:, :, 2].mean(0)
    assert torch.dot(fwd, disp) / (fwd.norm() * disp.norm()) > 0.95  # walks the way it faces
    up = _pelvis_rot(c)[:, 1, 1]
    assert up.min() > 0.9
    Jt = c.joints()
    feet = Jt[:, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]], 1]
    assert -0.05 <= float(feet.min()) <= 0.1
    # Each foot is planted at some frame: its ankle reaches the rest pose's ankle height.
    rest_ankle = sk.PELVIS_HEIGHT + float(sk.rest_joints()[J["left_ankle"], 1])
    for n in ("left_ankle", "right_ankle"):
        assert abs(float(Jt[:, J[n], 1].min()) - rest_ankle) < 0.03
    # Standing height: the pelvis at about the skeleton's standing height (knees a little bent).
    assert sk.PELVIS_HEIGHT - 0.08 < float(c.trans[:, 1].mean()) < sk.PELVIS_HEIGHT + 0.02


def test_backflip_turns_over(clips):
    c = clips["backflip"]
    up = _pelvis_rot(c)[:, :, 1]  # pelvis up-vector in the world
    Jt = c.joints()
    assert float(up[:, 1].min()) < -0.5            # below horizontal: upside down
    assert float((Jt[:, J["head"], 1] - Jt[:, J["pelvis"], 1]).min()) < -0.3
    assert float(up[0, 1]) > 0.9 and float(up[-1, 1]) > 0.9  # starts and lands upright
    # Backwards, not forwards: when the body passes horizontal its front faces the sky.
    i = int((up[:, 1] < 0).nonzero()[0])
    assert float(_pelvis_rot(c)[i, 1, 2]) > 0.5
    # And it is a jump: the hips rise well above their standing height.
    hip_y = (Jt[:, J["left_hip"], 1] + Jt[:, J["right_hip"], 1]) / 2
    assert float(hip_y.max()) > float(hip_y[0]) + 0.2


def test_no_joint_flips_between_frames(clips):
    for c in clips.values():
        R = axis_angle_to_matrix(c.pose)
        step = torch.rad2deg(geodesic_angle(R[1:], R[:-1]))
        assert float(step.max()) < 60.0, (c.name, float(step.max()))


def test_feet_never_deep_in_the_floor(clips):
    for c in clips.values():
        feet = c.joints()[:, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]], 1]
        assert float(feet.min()) > -0.12, c.name


# --------------------------------------------------------------------------------- clip operations
def test_mirror_twice_is_identity(clips):
    c = clips["kick"]
    m = data.mirror_clip(c)
    mm = data.mirror_clip(m)
    assert m.name == "kick_mirror" and len(m) == len(c)
    assert torch.allclose(mm.pose, c.pose) and torch.allclose(mm.trans, c.trans)
    assert not torch.allclose(m.pose, c.pose)


def test_mirror_swaps_left_and_right(clips):
    c = clips["kick"]
    Jo, Jm = c.joints(), data.mirror_clip(c).joints()
    expect = Jo[:, sk.MIRROR].clone()
    expect[..., 0] = -expect[..., 0]
    assert torch.allclose(Jm, expect, atol=1e-5)
    # The kick is one-legged: the kicking foot's height moves to the other side.
    hi = lambda J_, n: float(J_[:, J[n], 1].max())  # noqa: E731
    assert abs(hi(Jm, "left_ankle") - hi(Jo, "right_ankle")) < 1e-5
    assert abs(hi(Jo, "left_ankle") - hi(Jo, "right_ankle")) > 0.2


def test_resample_changes_length_and_keeps_endpoints(clips):
    c = clips["walk"]
    up = data.resample(c, 60)
    assert len(up) == (len(c) - 1) * 2 + 1 and up.fps == 60
    assert torch.equal(up.pose[0], c.pose[0]) and torch.equal(up.pose[-1], c.pose[-1])
    assert torch.equal(up.trans[-1], c.trans[-1])
    # Old frames land on even new frames; the new frames in between lie between their neighbours.
    assert torch.allclose(up.joints()[::2], c.joints(), atol=1e-4)
    mid = up.trans[1::2]
    assert torch.allclose(mid, (c.trans[1:] + c.trans[:-1]) / 2, atol=1e-5)
    down = data.resample(c, 15)
    assert len(down) == 20 and torch.allclose(down.joints()[1:-1], c.joints()[2:-2:2], atol=1e-4)
    with pytest.raises(OohmgError, match="fps"):
        data.resample(c, 0)


def test_windows(clips):
    c = clips["walk"]  # 39 frames
    P, T = data.windows(c, 16, 8)
    assert P.shape == (3, 16, 24, 3) and T.shape == (3, 16, 3)
    assert torch.equal(P[1], c.pose[8:24]) and torch.equal(T[2], c.trans[16:32])
    assert data.windows(c, 39, 1)[0].shape == (1, 39, 24, 3)
    with pytest.raises(OohmgError, match="fewer than the window length"):
        data.windows(c, 40, 1)
    with pytest.raises(OohmgError, match=">= 1"):
        data.windows(c, 10, 0)


def test_pose_bank(clips):
    total = sum(len(c) for c in clips.values())
    bank = data.mocap_poses()
    assert bank.shape == (2 * total, 24, 3)
    assert bank[:, 0].abs().max() == 0
    assert torch.equal(bank[1:len(clips["backflip"]), 1:], clips["backflip"].pose[1:, 1:])  # first clip
    half = data.mocap_poses([clips["walk"]], mirror=False, fps=15)
    assert half.shape == (20, 24, 3)
    with pytest.raises(OohmgError):
        data.mocap_poses([])


# ------------------------------------------------------------------------------------------- AMASS
def _write_amass(path, T=4, root=(math.pi / 2, 0.0, 0.0), **over):
    poses = np.zeros((T, 156), np.float32)
    poses[:, :3] = root
    poses[:, 3 * 4] = 1.0            # left knee bent 1 rad about x
    poses[:, 66:] = 0.3              # finger joints of SMPL+H: must not leak into SMPL's hands
    trans = np.tile(np.array([1.0, 2.0, 0.9], np.float32), (T, 1))
    arrays = {"poses": poses, "trans": trans, "mocap_framerate": np.array(120.0), "gender": np.array("neutral")}
    arrays.update(over)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)
    return path


def test_load_amass_turns_z_up_into_y_up(tmp_path):
    c = data.load_amass(_write_amass(tmp_path / "stand.npz"))
    assert c.name == "stand" and c.fps == 120 and c.pose.shape == (4, 24, 3)
    R = axis_angle_to_matrix(c.pose[0, 0])
    assert torch.allclose(R, torch.eye(3), atol=1e-5)  # AMASS's standing root comes out upright, facing +z
    assert torch.allclose(c.pose[:, 4], torch.tensor([1.0, 0, 0]).expand(4, 3))
    assert c.pose[:, 22:].abs().max() == 0
    Jt = c.joints()
    assert float(Jt[0, J["head"], 1] - Jt[0, J["pelvis"], 1]) > 0.5  # head above pelvis: upright
    # Pelvis = R (trans + J0): AMASS height z = 0.9 becomes y, AMASS y = 2 becomes -z.
    x0, y0, z0 = data.SMPL_NEUTRAL_PELVIS
    assert torch.allclose(c.trans[0], torch.tensor([1.0 + x0, 0.9 + z0, -(2.0 + y0)]), atol=1e-5)


def test_load_amass_other_layouts(tmp_path):
    p = tmp_path / "smpl.npz"
    poses = np.zeros((3, 72), np.float32)
    poses[:, 69] = 0.5  # SMPL's right hand (joint 23) is kept for a 72-number pose
    np.savez(p, poses=poses, trans=np.zeros((3, 3)), mocap_framerate=60)
    c = data.load_amass(p)
    assert c.fps == 60 and abs(float(c.pose[0, 23, 0]) - 0.5) < 1e-6
    # Root (0,0,0) in AMASS means lying along the floor: the kit sees the body's up-axis pointing -z.
    up = axis_angle_to_matrix(c.pose[0, 0])[:, 1]
    assert torch.allclose(up, torch.tensor([0.0, 0.0, -1.0]), atol=1e-5)


@pytest.mark.parametrize("kind,match", [
    ("missing", "does not exist"), ("text", "not a readable .npz"), ("no_poses", "no 'poses'"),
    ("no_fps", "mocap_framerate"), ("bad_shape", r"\(T, 156\)"), ("bad_trans", "'trans' must be"),
    ("nan", "NaN"),
])
def test_load_amass_bad_files(tmp_path, kind, match):
    p = tmp_path / "bad.npz"
    if kind == "text":
        p.write_text("not a zip file")
    elif kind == "no_poses":
        _write_amass(p, poses=None)
    elif kind == "no_fps":
        _write_amass(p, mocap_framerate=None)
    elif kind == "bad_shape":
        _write_amass(p, poses=np.zeros((4, 10), np.float32))
    elif kind == "bad_trans":
        _write_amass(p, trans=np.zeros((5, 3), np.float32))
    elif kind == "nan":
        _write_amass(p, trans=np.full((4, 3), np.nan, np.float32))
    with pytest.raises(OohmgError, match=match):
        data.load_amass(p)
