"""Rotation representations: axis-angle, rotation matrices and the continuous 6D representation.

The paper feeds every network "the 6D-rotation representation of the pose" (supplementary, Sec. 1),
after Zhou et al. (CVPR 2019): a rotation matrix with its last row (or column) dropped. Two conventions
exist in the code the paper builds on:

* ``"rows"``   - the first two *rows* of the matrix, flattened. PyTorch3D's ``matrix_to_rotation_6d``,
  used by AvatarCLIP and by the authors' fragment.
* ``"columns"`` - the first two *columns*, as VPoser's decoder builds matrices.

**The kit uses ``"rows"`` everywhere** (``DEFAULT_6D``), because the TPA pose encoder and the
original pipeline come from the AvatarCLIP side. Every 6D function takes ``convention=`` so the other
one is one argument away. All functions are batched over leading dimensions and differentiable.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

DEFAULT_6D = "rows"
_CONVENTIONS = ("rows", "columns")


def _check_last(x: torch.Tensor, shape: tuple, what: str) -> None:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{what} must be a torch.Tensor, got {type(x).__name__}")
    if tuple(x.shape[-len(shape):]) != shape:
        raise ValueError(f"{what} must have shape (..., {', '.join(map(str, shape))}), got {tuple(x.shape)}")


def _check_convention(convention: str) -> None:
    if convention not in _CONVENTIONS:
        raise ValueError(f"unknown 6D convention {convention!r}; choose one of {_CONVENTIONS}")


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula. ``(..., 3)`` axis-angle (radians) -> ``(..., 3, 3)``.

    Uses the Taylor series of sin(t)/t and (1-cos t)/t^2 near zero, so the gradient at the identity is
    finite (a plain ``aa / |aa|`` would divide by zero there).
    """
    _check_last(aa, (3,), "axis-angle")
    theta2 = (aa * aa).sum(-1, keepdim=True)
    small = theta2 < 1e-8
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    theta = safe2.sqrt()
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)          # sin t / t
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / safe2)  # (1 - cos t) / t^2
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(aa.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(K)
    return eye + a[..., None] * K + b[..., None] * (K @ K)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """``(..., 3, 3)`` -> ``(..., 3)`` axis-angle with angle in [0, pi].

    Goes through a unit quaternion, which is stable at 0 and at a half turn.
    """
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """``(..., 3, 3)`` -> ``(..., 4)`` unit quaternion ``(w, x, y, z)`` with ``w >= 0``."""
    _check_last(R, (3, 3), "rotation matrix")
    m = R
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate solutions; pick the best-conditioned one per element (Shepperd's method).
    q_abs = torch.sqrt(torch.clamp(torch.stack([
        1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1), min=1e-12))
    cands = torch.stack([
        torch.stack([q_abs[..., 0] ** 2, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        torch.stack([m[..., 2, 1] - m[..., 1, 2], q_abs[..., 1] ** 2, m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1),
        torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1], q_abs[..., 2] ** 2, m[..., 2, 1] + m[..., 1, 2]], -1),
        torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 2, 0] + m[..., 0, 2], m[..., 2, 1] + m[..., 1, 2], q_abs[..., 3] ** 2], -1),
    ], -2) / (2 * q_abs[..., None].clamp(min=0.1))
    best = q_abs.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = F.normalize(q, dim=-1)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """``(..., 4)`` quaternion ``(w, x, y, z)`` -> ``(..., 3)`` axis-angle."""
    _check_last(q, (4,), "quaternion")
    q = F.normalize(q, dim=-1)
    q = torch.where(q[..., :1] < 0, -q, q)
    xyz = q[..., 1:]
    s2 = (xyz * xyz).sum(-1, keepdim=True)
    small = s2 < 1e-12
    s = torch.where(small, torch.ones_like(s2), s2).sqrt()
    half = torch.atan2(s, q[..., :1])
    # 2 * half / sin(half), with its series near zero: 2 + half^2/3 ~= 2 + s^2/3.
    scale = torch.where(small, 2 + s2 / 3, 2 * half / s)
    return xyz * scale


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """``(..., 4)`` quaternion ``(w, x, y, z)`` -> ``(..., 3, 3)``."""
    _check_last(q, (4,), "quaternion")
    w, x, y, z = F.normalize(q, dim=-1).unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_rotation_6d(R: torch.Tensor, convention: str = DEFAULT_6D) -> torch.Tensor:
    """``(..., 3, 3)`` -> ``(..., 6)``: the first two rows (``"rows"``) or columns (``"columns"``)."""
    _check_last(R, (3, 3), "rotation matrix")
    _check_convention(convention)
    if convention == "columns":
        R = R.transpose(-1, -2)
    return R[..., :2, :].reshape(R.shape[:-2] + (6,))


def rotation_6d_to_matrix(d6: torch.Tensor, convention: str = DEFAULT_6D) -> torch.Tensor:
    """``(..., 6)`` -> ``(..., 3, 3)`` by Gram-Schmidt (Zhou et al. 2019, Sec. 4.2).

    Any 6 numbers map to a valid rotation, so networks may output 6D freely.
    """
    _check_last(d6, (6,), "6D rotation")
    _check_convention(convention)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    R = torch.stack([b1, b2, b3], -2)
    return R.transpose(-1, -2) if convention == "columns" else R


def axis_angle_to_rotation_6d(aa: torch.Tensor, convention: str = DEFAULT_6D) -> torch.Tensor:
    """``(..., 3)`` -> ``(..., 6)``."""
    return matrix_to_rotation_6d(axis_angle_to_matrix(aa), convention)


def rotation_6d_to_axis_angle(d6: torch.Tensor, convention: str = DEFAULT_6D) -> torch.Tensor:
    """``(..., 6)`` -> ``(..., 3)``."""
    return matrix_to_axis_angle(rotation_6d_to_matrix(d6, convention))


def geodesic_angle(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """Angle in radians of ``R1^T R2``, ``(..., 3, 3)`` x2 -> ``(...)``."""
    tr = (R1.transpose(-1, -2) @ R2).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.acos(torch.clamp((tr - 1) / 2, -1 + 1e-7, 1 - 1e-7))


def slerp_matrix(R0: torch.Tensor, R1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation between rotations, ``t`` broadcast over leading dims, in [0, 1]."""
    q0, q1 = matrix_to_quaternion(R0), matrix_to_quaternion(R1)
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1 - 1e-7)
    omega = torch.acos(dot)
    t = torch.as_tensor(t, dtype=q0.dtype)[..., None] if not torch.is_tensor(t) or t.dim() < q0.dim() else t
    so = torch.sin(omega)
    w0 = torch.where(so < 1e-6, 1 - t, torch.sin((1 - t) * omega) / so.clamp(min=1e-6))
    w1 = torch.where(so < 1e-6, t, torch.sin(t * omega) / so.clamp(min=1e-6))
    return quaternion_to_matrix(w0 * q0 + w1 * q1)
