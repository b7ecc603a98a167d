"""Retarget pybullet's 15 DeepMimic clips to the kit's SMPL-24 skeleton -> assets/motions/deepmimic_smpl.npz.

    python scripts/retarget_deepmimic.py            # writes the npz, registers it, saves retarget_check.png

Needs pybullet only for its data files (and, when importable, to check this file's forward kinematics
against pybullet's own). The kit itself reads the result through ``oohmg_lite.data``.

Source format (``pybullet_data/data/motions/humanoid3d_*.txt``, JSON ``"Frames"``; layout checked against
``pybullet_envs/deep_mimic/env/humanoid_pose_interpolator.py``): each row has 44 numbers,
``duration, root pos (3), root quat (4), chest (4), neck (4), r_hip (4), r_knee (1), r_ankle (4),
r_shoulder (4), r_elbow (1), l_hip (4), l_knee (1), l_ankle (4), l_shoulder (4), l_elbow (1)``,
quaternions ``w x y z``, knees and elbows one angle about their joint's z axis. The skeleton is
``pybullet_data/humanoid/humanoid.urdf`` loaded with ``globalScaling=0.25`` (as DeepMimic's pybullet env
does), which makes the data metres. DeepMimic's frame: y up, the body facing +x, its right side +z. At its
rest pose (all identity) the humanoid stands with legs straight and arms hanging down.

Retargeting, joint by joint (``M`` turns DeepMimic axes into the kit's: x_kit = -z, y_kit = y, z_kit = x):
  * every DeepMimic rotation is conjugated into the kit frame, ``R' = M R M^T``;
  * for the limbs (hips, knees, shoulders, elbows) the two rest poses point the bones differently (SMPL's
    T-pose arms along +-x, DeepMimic's down; SMPL's legs a little splayed), so each SMPL bone gets a fixed
    rest alignment ``A_j`` (the smallest rotation taking SMPL's rest bone direction to DeepMimic's), and its
    global rotation is ``G_smpl_j = G'_dm_j A_j``: the bone then points exactly where DeepMimic's does;
  * the chest rotation is split evenly over spine1/2/3 (each gets a third of its axis-angle, so their
    product is the chest rotation exactly): DeepMimic's chest joint sits 0.24 m above the hips, at
    SMPL's spine1 level, and SMPL's spine bends over three joints;
  * neck -> neck (head at identity); ankles -> ankles without alignment (both feet point forward and sit flat
    at rest); collars, feet, wrists and hands stay at identity;
  * pelvis: the root orientation conjugated; translation chosen so SMPL's hip centre follows DeepMimic's
    root (which is the hip centre), scaled by the leg-length ratio, with ankle-height-at-rest mapped to
    ankle-height-at-rest so the feet stand on y = 0 as ``skeleton.PELVIS_HEIGHT`` defines it.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from oohmg_lite import skeleton as sk  # noqa: E402
from oohmg_lite.assets import assets_dir, atomic_write, register_asset  # noqa: E402
from oohmg_lite.data import MOTIONS_ASSET, interpolate_frames  # noqa: E402
from oohmg_lite.rotations import (axis_angle_to_matrix, geodesic_angle, matrix_to_axis_angle,  # noqa: E402
                                  quaternion_to_matrix)

CLIPS = ["backflip", "cartwheel", "crawl", "dance_a", "dance_b", "getup_facedown", "getup_faceup", "jump",
         "kick", "punch", "roll", "run", "spin", "spinkick", "walk"]
URDF_SCALE = 0.25

# DeepMimic joints in this script's order, with their parent and their slice of a frame row.
DM_JOINTS = ["root", "chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder",
             "right_elbow", "right_wrist", "left_hip", "left_knee", "left_ankle", "left_shoulder",
             "left_elbow", "left_wrist", "head", "right_toe", "left_toe"]
# Points on fixed links, drawn in the figure only: the head sphere's centre, the front bottom edge of each
# foot box (unscaled URDF units, in the parent joint's frame).
DM_EXTRA = {"head": ("neck", (0.0, 0.7, 0.0)), "right_toe": ("right_ankle", (0.534, -0.2, 0.0)),
            "left_toe": ("left_ankle", (0.534, -0.2, 0.0))}
DM_PARENT = {"root": None, "chest": "root", "neck": "chest", "right_hip": "root", "right_knee": "right_hip",
             "right_ankle": "right_knee", "right_shoulder": "chest", "right_elbow": "right_shoulder",
             "right_wrist": "right_elbow", "left_hip": "root", "left_knee": "left_hip",
             "left_ankle": "left_knee", "left_shoulder": "chest", "left_elbow": "left_shoulder",
             "left_wrist": "left_elbow", **{n: par for n, (par, _) in DM_EXTRA.items()}}
# (start index in the 44-number row, kind): quaternion w x y z, or one angle about z.
DM_LAYOUT = {"root": (4, "quat"), "chest": (8, "quat"), "neck": (12, "quat"), "right_hip": (16, "quat"),
             "right_knee": (20, "angle"), "right_ankle": (21, "quat"), "right_shoulder": (25, "quat"),
             "right_elbow": (29, "angle"), "left_hip": (30, "quat"), "left_knee": (34, "angle"),
             "left_ankle": (35, "quat"), "left_shoulder": (39, "quat"), "left_elbow": (43, "angle")}
# DeepMimic axes -> kit axes: kit x (body's left) = -z_dm, kit y (up) = y_dm, kit z (forward) = x_dm.
M = torch.tensor([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], dtype=torch.float64)

# SMPL joint <- DeepMimic joint whose global rotation it takes (before the rest alignment).
SMPL_FROM_DM = {"pelvis": "root", "left_hip": "left_hip", "right_hip": "right_hip", "left_knee": "left_knee",
                "right_knee": "right_knee", "left_ankle": "left_ankle", "right_ankle": "right_ankle",
                "neck": "neck", "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder",
                "left_elbow": "left_elbow", "right_elbow": "right_elbow"}
# Limb joints aligned by bone direction: SMPL joint -> (its SMPL child, DeepMimic joint, its DM child).
ALIGN = {"left_hip": ("left_knee", "left_hip", "left_knee"), "right_hip": ("right_knee", "right_hip", "right_knee"),
         "left_knee": ("left_ankle", "left_knee", "left_ankle"),
         "right_knee": ("right_ankle", "right_knee", "right_ankle"),
         "left_shoulder": ("left_elbow", "left_shoulder", "left_elbow"),
         "right_shoulder": ("right_elbow", "right_shoulder", "right_elbow"),
         "left_elbow": ("left_wrist", "left_elbow", "left_wrist"),
         "right_elbow": ("right_wrist", "right_elbow", "right_wrist")}
# Joint pairs compared in the position check (SMPL name, DeepMimic name).
MATCH = [("left_hip", "left_hip"), ("right_hip", "right_hip"), ("left_knee", "left_knee"),
         ("right_knee", "right_knee"), ("left_ankle", "left_ankle"), ("right_ankle", "right_ankle"),
         ("neck", "neck"), ("left_shoulder", "left_shoulder"), ("right_shoulder", "right_shoulder"),
         ("left_elbow", "left_elbow"), ("right_elbow", "right_elbow"), ("left_wrist", "left_wrist"),
         ("right_wrist", "right_wrist")]
LIMB_BONES = [(a, b) for a, (b, _, _) in ALIGN.items()]


def data_dir() -> Path:
    try:
        import pybullet_data
    except ImportError:
        raise SystemExit("retarget_deepmimic.py needs pybullet for its data files: pip install pybullet") from None
    return Path(pybullet_data.getDataPath())


def read_urdf_offsets(urdf: Path) -> dict[str, torch.Tensor]:
    """Joint origins (offset from the parent joint, metres after the 0.25 scaling) from humanoid.urdf."""
    text = urdf.read_bytes().replace(b"\x00", b"").decode()
    off = {"root": torch.zeros(3, dtype=torch.float64)}
    for m in re.finditer(r'<joint name="(\w+)" type="(\w+)"\s*>(.*?)</joint>', text, re.S):
        name, _, body = m.groups()
        if name == "root":
            continue
        xyz = re.search(r'<origin[^>]*xyz\s*=\s*"([^"]+)"', body).group(1)
        off[name] = torch.tensor([float(v) for v in xyz.split()], dtype=torch.float64) * URDF_SCALE
        axis = re.search(r'<axis xyz\s*=\s*"([^"]+)"', body)
        if axis is not None:  # the knees and elbows: the data's single angle is about z
            assert [float(v) for v in axis.group(1).split()] == [0.0, 0.0, 1.0], name
    for name, (_, xyz) in DM_EXTRA.items():
        off[name] = torch.tensor(xyz, dtype=torch.float64) * URDF_SCALE
    missing = set(DM_JOINTS) - set(off)
    assert not missing, f"humanoid.urdf lacks joints {missing}"
    return off


def read_clip(path: Path) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """-> times (T,), root position (T, 3), local rotations (T, 15, 3, 3) in DM_JOINTS order (DM frame)."""
    frames = torch.tensor(json.loads(path.read_text())["Frames"], dtype=torch.float64)
    assert frames.shape[1] == 44, f"{path}: expected 44 numbers a frame, got {frames.shape[1]}"
    T = frames.shape[0]
    times = torch.cat([torch.zeros(1, dtype=torch.float64), frames[:-1, 0].cumsum(0)])
    R = torch.eye(3, dtype=torch.float64).repeat(T, len(DM_JOINTS), 1, 1)
    for j, name in enumerate(DM_JOINTS):
        if name not in DM_LAYOUT:
            continue  # the wrists and the extra points are fixed
        i, kind = DM_LAYOUT[name]
        if kind == "quat":
            R[:, j] = quaternion_to_matrix(frames[:, i:i + 4])
        else:
            R[:, j] = axis_angle_to_matrix(torch.stack([0 * frames[:, i], 0 * frames[:, i], frames[:, i]], -1))
    return times, frames[:, 1:4], R


def dm_fk(root_pos: torch.Tensor, R: torch.Tensor, off: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """DeepMimic forward kinematics -> joint positions (T, 15, 3), global rotations (T, 15, 3, 3), DM frame."""
    P, G = {}, {}
    for j, name in enumerate(DM_JOINTS):
        par = DM_PARENT[name]
        if par is None:
            P[name], G[name] = root_pos, R[:, j]
        else:
            P[name] = P[par] + (G[par] @ off[name][:, None])[..., 0]
            G[name] = G[par] @ R[:, j]
    return torch.stack([P[n] for n in DM_JOINTS], 1), torch.stack([G[n] for n in DM_JOINTS], 1)


def check_fk_with_pybullet(path: Path, off: dict, frames_to_check=(0, 10, 20)) -> float | None:
    """Max distance (m) between this file's DM forward kinematics and pybullet's, or None without pybullet."""
    try:
        import pybullet as p
    except ImportError:
        return None
    times, root, R = read_clip(path)
    pos, _ = dm_fk(root, R, off)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(data_dir() / "humanoid/humanoid.urdf"), globalScaling=URDF_SCALE,
                          useFixedBase=True, flags=p.URDF_MAINTAIN_LINK_ORDER, physicsClientId=cid)
        idx = {p.getJointInfo(body, k, physicsClientId=cid)[1].decode(): k
               for k in range(p.getNumJoints(body, physicsClientId=cid))}
        raw = json.loads(path.read_text())["Frames"]
        worst = 0.0
        for f in frames_to_check:
            row = raw[f]
            p.resetBasePositionAndOrientation(body, row[1:4], row[5:8] + [row[4]], physicsClientId=cid)
            for name, (i, kind) in DM_LAYOUT.items():
                if name == "root":
                    continue
                if kind == "quat":
                    p.resetJointStateMultiDof(body, idx[name], row[i + 1:i + 4] + [row[i]], physicsClientId=cid)
                else:
                    p.resetJointState(body, idx[name], row[i], physicsClientId=cid)
            for j, name in enumerate(DM_JOINTS):
                if name in DM_EXTRA:
                    continue
                if name == "root":
                    got = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
                else:
                    got = p.getLinkState(body, idx[name], computeForwardKinematics=True, physicsClientId=cid)[4]
                worst = max(worst, float((torch.tensor(got, dtype=torch.float64) - pos[f, j]).norm()))
        return worst
    finally:
        p.disconnect(cid)


def rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Smallest rotation taking unit direction a to unit direction b, (3,) x2 -> (3, 3)."""
    a, b = a / a.norm(), b / b.norm()
    axis = torch.linalg.cross(a, b)
    s, c = axis.norm(), (a * b).sum()
    if s < 1e-9:
        return torch.eye(3, dtype=a.dtype)
    return axis_angle_to_matrix(axis / s * torch.atan2(s, c))


class Retargeter:
    """DeepMimic local rotations + root -> SMPL-24 axis-angle + trans (see the module docstring)."""

    def __init__(self, off: dict):
        self.off = off
        smpl_off = sk.REST_OFFSETS.double()
        J = sk.JOINT_INDEX
        self.A = {n: torch.eye(3, dtype=torch.float64) for n in sk.JOINT_NAMES}
        for s_name, (s_child, d_name, d_child) in ALIGN.items():
            self.A[s_name] = rotation_between(smpl_off[J[s_child]], M @ off[d_child])
        # Leg length ratio (hip to ankle) scales the root path; DeepMimic's leg is 0.83 m, the kit's 0.81 m.
        dm_leg = off["left_knee"].norm() + off["left_ankle"].norm()
        smpl_leg = smpl_off[J["left_knee"]].norm() + smpl_off[J["left_ankle"]].norm()
        self.scale = float(smpl_leg / dm_leg)
        # Ankle height above the sole at rest. DeepMimic's foot is a box 0.22 high (unscaled) whose centre is
        # 0.09 below the ankle: sole 0.2 * 0.25 = 0.05 m below it. The kit's comes from PELVIS_HEIGHT.
        self.dm_ankle_height = (0.09 + 0.22 / 2) * URDF_SCALE
        rest = sk.rest_joints().double()
        self.smpl_ankle_height = float(sk.PELVIS_HEIGHT + rest[J["left_ankle"], 1])
        self.smpl_hip_centre = (rest[J["left_hip"]] + rest[J["right_hip"]]) / 2  # from the pelvis, rest

    def __call__(self, root_pos: torch.Tensor, R_dm: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """root_pos (T, 3), R_dm (T, 15, 3, 3) DM locals -> pose (T, 24, 3) axis-angle, trans (T, 3), float64."""
        T = R_dm.shape[0]
        _, G_dm = dm_fk(root_pos, R_dm, self.off)
        G_dm = M @ G_dm @ M.T  # conjugated into the kit frame
        Jd = {n: i for i, n in enumerate(DM_JOINTS)}
        # The chest's local rotation, a third of its angle (same axis) on each spine joint.
        third = axis_angle_to_matrix(matrix_to_axis_angle(M @ R_dm[:, Jd["chest"]] @ M.T) / 3)
        G = {}  # SMPL global rotations, parents before children
        for n in sk.JOINT_NAMES:
            parent = sk.JOINT_NAMES[sk.PARENTS[sk.JOINT_INDEX[n]]] if n != "pelvis" else None
            if n in SMPL_FROM_DM:
                G[n] = G_dm[:, Jd[SMPL_FROM_DM[n]]] @ self.A[n]
            elif n in ("spine1", "spine2", "spine3"):
                G[n] = G[parent] @ third
            else:  # collars, head, feet, wrists, hands: identity relative to the parent
                G[n] = G[parent]
        local = torch.empty(T, sk.NUM_JOINTS, 3, 3, dtype=torch.float64)
        for j, n in enumerate(sk.JOINT_NAMES):
            par = sk.PARENTS[j]
            local[:, j] = G[n] if par < 0 else G[sk.JOINT_NAMES[par]].transpose(-1, -2) @ G[n]
        pose = matrix_to_axis_angle(local)

        # Root: SMPL's hip centre follows DeepMimic's root (its hip centre), scaled, feet on y = 0.
        target = (M @ root_pos[..., None])[..., 0] * self.scale
        target[:, 1] = (M @ root_pos[..., None])[:, 1, 0] - self.dm_ankle_height
        target[:, 1] = target[:, 1] * self.scale + self.smpl_ankle_height
        trans = target - (G["pelvis"] @ self.smpl_hip_centre[:, None])[..., 0]
        return pose, trans


def dm_joints_kit_frame(root_pos, R_dm, off) -> torch.Tensor:
    """DeepMimic joint positions in the kit frame, (T, 15, 3) (unscaled)."""
    pos, _ = dm_fk(root_pos, R_dm, off)
    return (M @ pos[..., None])[..., 0]


def position_report(pose, trans, root_pos, R_dm, off, scale) -> dict:
    """Numbers that say whether the retarget is right: limb bone-direction error (degrees), torso-axis
    error, and joint-position error after scaling DeepMimic by the leg ratio (metres)."""
    J = sk.forward_kinematics(pose, trans)
    D = dm_joints_kit_frame(root_pos, R_dm, off) * scale
    Jd = {n: i for i, n in enumerate(DM_JOINTS)}
    S = sk.JOINT_INDEX
    # Align the two hip centres before comparing positions: the skeletons differ in proportion, not place.
    hs = (J[:, S["left_hip"]] + J[:, S["right_hip"]]) / 2
    hd = D[:, Jd["root"]]
    limb = []
    for a, b in LIMB_BONES:
        u = J[:, S[b]] - J[:, S[a]]
        v = D[:, Jd[ALIGN[a][2]]] - D[:, Jd[ALIGN[a][1]]]
        cos = (u * v).sum(-1) / (u.norm(dim=-1) * v.norm(dim=-1))
        limb.append(torch.rad2deg(torch.acos(cos.clamp(-1, 1))).max())
    up_s, up_d = J[:, S["neck"]] - hs, D[:, Jd["neck"]] - hd
    torso = torch.rad2deg(torch.acos(((up_s * up_d).sum(-1) / (up_s.norm(dim=-1) * up_d.norm(dim=-1))).clamp(-1, 1)))
    err = torch.stack([((J[:, S[s]] - hs) - (D[:, Jd[d]] - hd)).norm(dim=-1) for s, d in MATCH], -1)
    return {"limb_dir_err_deg_max": float(torch.stack(limb).max()), "torso_dir_err_deg_max": float(torso.max()),
            "joint_err_m_mean": float(err.mean()), "joint_err_m_max": float(err.max()),
            "hip_centre_err_m_max": float((hs - hd).norm(dim=-1).max())}


# ------------------------------------------------------------------------------------------------- figure
SMPL_SIDE = {i: n.split("_")[0] for i, n in enumerate(sk.JOINT_NAMES)}
DM_SIDE = {i: n.split("_")[0] for i, n in enumerate(DM_JOINTS)}
COLOURS = {"left": "tab:blue", "right": "tab:red"}


def _draw(ax, P, parents, side, h, v, dx):
    """Bones of one skeleton on a 2D view (columns h, v of P), shifted by dx along the horizontal."""
    for j, par in enumerate(parents):
        if par is None or par < 0:
            continue
        ax.plot([P[par, h] + dx, P[j, h] + dx], [P[par, v], P[j, v]], color=COLOURS.get(side[j], "k"), lw=2)
    ax.scatter(P[:, h] + dx, P[:, v], s=6, c="k", zorder=3)


def save_figure(path: Path, shows: list[tuple[str, int, torch.Tensor, torch.Tensor]]) -> None:
    """One row per (clip, frame): front (x-y) and side (z-y) views, DeepMimic left of SMPL in each.
    Blue = body's left, red = body's right."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    dm_par = [None if DM_PARENT[n] is None else DM_JOINTS.index(DM_PARENT[n]) for n in DM_JOINTS]
    fig, axes = plt.subplots(len(shows), 2, figsize=(8, 3.1 * len(shows)))
    for r, (title, f, S, D) in enumerate(shows):
        c = S[f, 0].clone()
        c[1] = 0
        for k, (h, v) in enumerate([(0, 1), (2, 1)]):
            ax = axes[r, k]
            Sc, Dc = S[f] - c, D[f] - c
            _draw(ax, Dc.numpy(), dm_par, DM_SIDE, h, v, -0.6)
            _draw(ax, Sc.numpy(), sk.PARENTS, SMPL_SIDE, h, v, 0.6)
            ax.axhline(0, color="0.6", lw=0.8)
            ax.set_aspect("equal")
            ax.set_xlim(-1.6, 1.6)
            ax.set_ylim(-0.2, 2.0)
            ax.set_title(f"{title}, source frame {f}: {'front (x-y)' if k == 0 else 'side (z-y)'}", fontsize=9)
            ax.text(-0.6, 1.85, "DeepMimic", ha="center", fontsize=8)
            ax.text(0.6, 1.85, "SMPL-24", ha="center", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("x (m)" if k == 0 else "z (m, forward)", fontsize=7)
    fig.suptitle("DeepMimic -> SMPL-24 retarget (blue = left, red = right; ground y = 0)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.985))
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=30.0,
                    help="frame rate of the stored clips (the sources have 16 to 60 fps)")
    ap.add_argument("--no-register", action="store_true", help="write the files but leave the manifest alone")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    root = data_dir()
    off = read_urdf_offsets(root / "humanoid/humanoid.urdf")
    rt = Retargeter(off)
    fk_err = check_fk_with_pybullet(root / "data/motions/humanoid3d_walk.txt", off)
    print(f"DeepMimic FK vs pybullet: max error {fk_err if fk_err is None else f'{fk_err:.2e} m'}")
    print(f"leg-length scale {rt.scale:.4f}; ankle height at rest: DeepMimic {rt.dm_ankle_height:.3f} m, "
          f"kit {rt.smpl_ankle_height:.3f} m")

    out, shows, report = {}, [], {}
    for name in CLIPS:
        times, root_pos, R_dm = read_clip(root / f"data/motions/humanoid3d_{name}.txt")
        pose, trans = rt(root_pos, R_dm)
        rep = position_report(pose, trans, root_pos, R_dm, off, rt.scale)
        D = dm_joints_kit_frame(root_pos, R_dm, off) * rt.scale
        D[..., 1] += rt.smpl_ankle_height - rt.dm_ankle_height * rt.scale
        S = sk.forward_kinematics(pose, trans)
        # One frame rate for every clip, so that a window of N frames is the same duration everywhere. Source
        # key frames whose time falls on the new grid are kept exactly (60 -> 30 fps takes every other
        # one); the rest are slerped. Roll has one uneven step, which the time-based resampling absorbs.
        src_fps = float(round(1.0 / float(torch.diff(times).median())))
        if (torch.diff(times) - 1 / src_fps).abs().max() < 1e-3:
            times = torch.arange(len(times), dtype=torch.float64) / src_fps  # the files round 1/30 to 0.033332
        fps = args.fps
        n = int(np.floor(float(times[-1]) * fps + 1e-3)) + 1
        pose, trans = interpolate_frames(pose, trans, times, torch.arange(n, dtype=torch.float64) / fps)
        Rl = axis_angle_to_matrix(pose)
        jump = float(torch.rad2deg(geodesic_angle(Rl[1:], Rl[:-1])).max())
        rep.update(frames=len(pose), fps=fps, source_fps=src_fps, source_frames=len(times), max_step_deg=jump,
                   min_foot_y=float(S[:, [7, 8, 10, 11], 1].min()))
        report[name] = rep
        print(f"{name:15s} T={len(pose):3d} (source {len(times):3d} at {src_fps:2.0f} fps) limb-dir err {rep['limb_dir_err_deg_max']:.3f} deg, "
              f"torso {rep['torso_dir_err_deg_max']:5.2f} deg, joints mean {100 * rep['joint_err_m_mean']:.1f} cm "
              f"max {100 * rep['joint_err_m_max']:.1f} cm, max step {jump:5.1f} deg, min foot y {rep['min_foot_y']:+.3f}")
        out[f"{name}/pose"] = pose.float().numpy()
        out[f"{name}/trans"] = trans.float().numpy()
        out[f"{name}/fps"] = np.array(fps, dtype=np.float32)
        J = sk.JOINT_INDEX
        picks = {"walk": 8, "cartwheel": 60, "crawl": 40, "kick": 25,  # backflip: its most upside-down frame
                 "backflip": int((S[:, J["head"], 1] - S[:, J["pelvis"], 1]).argmin())}
        if name in picks:
            shows.append((name, picks[name], S, D))
    out["names"] = np.array(CLIPS)
    # The standing height the feet were put on the floor with; oohmg_lite.data adjusts trans if the
    # skeleton's PELVIS_HEIGHT changes later.
    out["pelvis_height"] = np.array(sk.PELVIS_HEIGHT, dtype=np.float32)

    dest = assets_dir() / MOTIONS_ASSET
    atomic_write(dest, lambda tmp: np.savez_compressed(open(tmp, "wb"), **out))
    print(f"wrote {dest} ({dest.stat().st_size / 1e6:.2f} MB)")
    save_figure(dest.parent / "retarget_check.png", shows)
    print(f"wrote {dest.parent / 'retarget_check.png'}")
    if not args.no_register:
        register_asset(MOTIONS_ASSET, made_by="python scripts/retarget_deepmimic.py",
                       licence="zlib (pybullet); mocap from CMU and SFU via DeepMimic",
                       source="pybullet_data/data/motions/humanoid3d_*.txt (DeepMimic, Peng et al. 2018)",
                       clips={n: {k: report[n][k] for k in ("frames", "fps", "source_frames", "source_fps")}
                              for n in CLIPS},
                       retarget_check={n: {k: round(v, 4) for k, v in report[n].items()
                                           if k in ("limb_dir_err_deg_max", "joint_err_m_mean")} for n in CLIPS})


if __name__ == "__main__":
    main()
