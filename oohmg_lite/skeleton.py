"""The SMPL 24-joint kinematic tree and forward kinematics.

Frame (SMPL's canonical one, used everywhere in the kit): metres, **y up, the body facing +z, +x the
body's left**. A pose is ``(..., 24, 3)`` axis-angle, each joint's rotation relative to its parent, the
root's relative to the world. "Body pose" is the paper's 21 joints without the root and the two hands
(``BODY_JOINTS``, indices 1..21), i.e. 21 x 6 = 126 numbers in 6D.
"""
from __future__ import annotations

import torch

from .errors import OohmgError
from .rotations import axis_angle_to_matrix

JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
]
NUM_JOINTS = 24
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
BODY_JOINTS = list(range(1, 22))
NUM_BODY_JOINTS = 21
BODY_SLICE = slice(1, 1 + NUM_BODY_JOINTS)  # pose[..., BODY_SLICE, :]: the body joints
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}
FEET = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])  # the balls of the feet: what touches the floor

# Left <-> right partner of each joint (itself for the spine), for mirroring.
MIRROR = [JOINT_INDEX[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")]
          for n in JOINT_NAMES]

# Rest offsets of each joint from its parent, metres, for a neutral adult about 1.7 m tall. Rounded and
# made left/right symmetric from the joint locations of SMPL's neutral template (T-pose: arms along +x/-x).
_HALF = {  # offsets given for the left side / the centre line; the right side mirrors x
    "left_hip": (0.060, -0.085, -0.015), "spine1": (0.0, 0.115, -0.020),
    "left_knee": (0.040, -0.385, 0.005), "spine2": (0.0, 0.135, 0.025),
    "left_ankle": (-0.015, -0.425, -0.035), "spine3": (0.0, 0.055, 0.003),
    "left_foot": (0.035, -0.060, 0.125), "neck": (0.0, 0.215, -0.030),
    "left_collar": (0.075, 0.115, -0.020), "head": (0.0, 0.090, 0.050),
    "left_shoulder": (0.120, 0.045, -0.015), "left_elbow": (0.255, -0.015, -0.025),
    "left_wrist": (0.265, 0.008, -0.007), "left_hand": (0.088, -0.010, -0.013),
}


def _rest_offsets() -> torch.Tensor:
    off = torch.zeros(NUM_JOINTS, 3)
    for name, xyz in _HALF.items():
        off[JOINT_INDEX[name]] = torch.tensor(xyz)
        if name.startswith("left_"):
            off[JOINT_INDEX["right_" + name[5:]]] = torch.tensor((-xyz[0], xyz[1], xyz[2]))
    return off


REST_OFFSETS = _rest_offsets()
# Height of the pelvis above the soles in the rest pose: the root translation that stands the body on y=0.
# SMPL's ankle joint sits about 8.5 cm above the sole (the mannequin's soles are 0.981 m below the pelvis).
PELVIS_HEIGHT = float(-(REST_OFFSETS[[1, 4, 7]].sum(0)[1]) + 0.085)


def rest_joints(offsets: torch.Tensor | None = None) -> torch.Tensor:
    """``(24, 3)`` joint positions of the rest pose, pelvis at the origin."""
    off = REST_OFFSETS if offsets is None else offsets
    out = [off[0]]
    for j in range(1, NUM_JOINTS):
        out.append(out[PARENTS[j]] + off[j])
    return torch.stack(out)


def forward_kinematics(pose: torch.Tensor, trans: torch.Tensor | None = None,
                       offsets: torch.Tensor | None = None, return_transforms: bool = False):
    """Joint positions from local rotations.

    pose: ``(..., 24, 3)`` axis-angle or ``(..., 24, 3, 3)`` matrices; trans: ``(..., 3)`` root position
    (default 0: pelvis at the origin); offsets: ``(24, 3)`` rest offsets (default ``REST_OFFSETS``).
    Returns ``(..., 24, 3)`` joints, and with ``return_transforms`` also the ``(..., 24, 3, 3)`` global
    rotations.
    """
    if not isinstance(pose, torch.Tensor):
        raise TypeError(f"pose must be a torch.Tensor, got {type(pose).__name__}")
    if pose.shape[-2:] == (NUM_JOINTS, 3):
        R = axis_angle_to_matrix(pose)
    elif pose.shape[-3:] == (NUM_JOINTS, 3, 3):
        R = pose
    else:
        raise ValueError(f"pose must have shape (..., 24, 3) or (..., 24, 3, 3), got {tuple(pose.shape)}")
    if not torch.isfinite(R).all():
        raise ValueError("pose contains NaN or infinite values")
    off = (REST_OFFSETS if offsets is None else offsets).to(R)
    batch = R.shape[:-3]
    G = [R[..., 0, :, :]]
    P = [off[0].expand(batch + (3,))]
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        P.append(P[p] + (G[p] @ off[j][:, None])[..., 0])
        G.append(G[p] @ R[..., j, :, :])
    joints = torch.stack(P, -2)
    if trans is not None:
        if trans.shape[-1] != 3:
            raise ValueError(f"trans must have shape (..., 3), got {tuple(trans.shape)}")
        joints = joints + trans[..., None, :].to(joints)
    if return_transforms:
        return joints, torch.stack(G, -3)
    return joints


def body_pose(pose: torch.Tensor) -> torch.Tensor:
    """``(..., 24, k)`` -> ``(..., 21, k)``: the paper's body joints (no root, no hands)."""
    return pose[..., BODY_SLICE, :]


def full_pose(body: torch.Tensor, root: torch.Tensor | None = None) -> torch.Tensor:
    """``(..., 21, 3)`` body axis-angle (+ optional ``(..., 3)`` root) -> ``(..., 24, 3)``; hands at rest."""
    if body.shape[-2:] != (NUM_BODY_JOINTS, 3):
        raise ValueError(f"body pose must have shape (..., 21, 3), got {tuple(body.shape)}")
    zeros = body.new_zeros(body.shape[:-2] + (1, 3))
    r = zeros if root is None else root[..., None, :].to(body)
    return torch.cat([r, body, zeros, zeros], -2)


def mirror_pose(pose: torch.Tensor) -> torch.Tensor:
    """Left/right mirror of ``(..., 24, 3)`` axis-angle: swap partners and reflect x (negate y, z)."""
    m = pose[..., MIRROR, :].clone()
    m[..., 1:] = -m[..., 1:]
    return m


def root_relative_joints(poses: torch.Tensor) -> torch.Tensor:
    """``(..., 24, 3)`` axis-angle -> ``(..., 24, 3)`` joints (metres) of the body alone: root rotation at
    identity and pelvis at the origin, so where a body stands and which way it faces do not count."""
    body = poses.clone()
    body[..., 0, :] = 0
    return forward_kinematics(body)


def check_poses(poses, name: str = "poses", lead: str = "N") -> torch.Tensor:
    """The kit's one check of axis-angle poses from a caller: a tensor, array or nested list -> a floating
    tensor of shape ``(lead, 24, 3)`` (same device, gradients kept), or an ``OohmgError`` that names the
    problem. ``lead``: a letter such as ``"N"`` or ``"T"`` (one leading axis, at least 1 long), the letter and
    ``"?"`` (``(N, 24, 3)`` or one ``(24, 3)`` pose), ``""`` (one pose), ``"..."`` (any leading axes). An array
    keeps its floating dtype (float64 stays float64); integers and lists become float32."""
    optional = lead.endswith("?")
    want = ("(24, 3)" if lead == "" else "(..., 24, 3)" if lead == "..." else
            f"({lead[:-1]}, 24, 3) or (24, 3)" if optional else f"({lead}, 24, 3)")
    if not isinstance(poses, torch.Tensor):
        try:
            poses = torch.as_tensor(poses)
        except (TypeError, ValueError, RuntimeError):
            raise OohmgError(f"{name} must be a numeric {want} axis-angle tensor, got {type(poses).__name__}") from None
    dims = (2,) if lead == "" else None if lead == "..." else (2, 3) if optional else (3,)
    batch_of_none = dims is not None and 3 in dims and poses.dim() == 3 and poses.shape[0] == 0
    if poses.shape[-2:] != (NUM_JOINTS, 3) or (dims is not None and poses.dim() not in dims) or batch_of_none:
        hint = " (21 body joints? use skeleton.full_pose)" if poses.shape[-2:] == (NUM_BODY_JOINTS, 3) else ""
        raise OohmgError(f"{name} must have shape {want} axis-angle, got {tuple(poses.shape)}{hint}")
    if not poses.dtype.is_floating_point:
        poses = poses.float()
    if not torch.isfinite(poses).all():
        raise OohmgError(f"{name} contain NaN or infinite values")
    return poses
