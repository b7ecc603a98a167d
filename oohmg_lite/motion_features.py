"""The motion representation: what a frame of motion is to the motion model (supplementary Sec. 1).

**Motion representation** (``to_features`` / ``from_features``), ``F = 136`` numbers per frame:

    [0:126]   21 body joints, 6D ("rows"), relative to their parents
    [126:132] root orientation with its heading (yaw) removed, 6D: the tilt of the pelvis
    [132]     root height y, metres (so a jump leaves the ground)
    [133:135] root horizontal velocity (x, z) in the heading frame of the frame, metres / second
    [135]     heading (yaw) velocity, radians / second

The paper only says "6D-rotation representations"; a motion also moves through the world, so the kit
adds the root channels that the character-animation literature uses. Heading and horizontal position are
given as velocities in the body's own heading frame: the features do not change when a motion is turned
about y or moved over the floor, so a walk learnt facing one way works facing any way (the random yaw
augmentation this makes unnecessary), and ``from_features`` integrates them back into a path that travels.
Heading is the yaw of the pelvis's forward axis (+z); where that axis points straight up or down (lying
face down) it is ill-defined, but the round trip stays exact because the heading-free root orientation
absorbs whatever heading was chosen.

**Frame rate.** Velocities are per second, so features are read and integrated at a frame rate: the
model's, ``FPS = 20``. The shipped DeepMimic clips (30 fps) are resampled to it (``data.resample``).

**Keys.** A key pose gives its frame's body (and, when asked, its root orientation): ``keys_to_features``
turns key poses into the motion model's input (known features and their mask), ``interpolate_known`` fills
the frames between keys (the generator's starting guess) and ``lerp_feature_keys`` is the Interpolation
baseline on these features (``baselines.interpolate_keys`` slerps poses instead).
"""
from __future__ import annotations

import math

import torch

from .errors import OohmgError
from .rotations import (axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rotation_6d,
                        rotation_6d_to_matrix)
from .skeleton import BODY_SLICE, NUM_BODY_JOINTS, NUM_JOINTS, PELVIS_HEIGHT, forward_kinematics, rest_joints

# The motion model's frame rate; the DeepMimic clips (30 fps) are resampled to it. The supplementary gives
# none; 20 fps is that of HumanML3D, on which the paper evaluates its motions.
FPS = 20.0

BODY = slice(0, 126)
ROOT = slice(126, 132)
HEIGHT = 132
VEL = slice(133, 135)
YAW_VEL = 135
NUM_FEATURES = 136
# Pelvis height of a pose standing on y = 0 is SOLE - (lowest joint's y, pelvis at the origin).
SOLE = PELVIS_HEIGHT + float(rest_joints()[:, 1].min() - rest_joints()[0, 1])

# ------------------------------------------------------------------------------------------ representation
def _yaw_matrix(psi: torch.Tensor) -> torch.Tensor:
    """``(...)`` angles -> ``(..., 3, 3)`` rotations about +y (maps +z to ``(sin psi, 0, cos psi)``)."""
    c, s = torch.cos(psi), torch.sin(psi)
    o, z = torch.ones_like(psi), torch.zeros_like(psi)
    return torch.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(psi.shape + (3, 3))


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def to_features(pose: torch.Tensor, trans: torch.Tensor, fps: float = FPS) -> torch.Tensor:
    """``pose (..., T, 24, 3)`` axis-angle, ``trans (..., T, 3)`` -> ``(..., T, 136)`` features.

    Velocities are forward differences times ``fps``; the last frame repeats the one before it.
    """
    if not isinstance(pose, torch.Tensor) or pose.dim() < 3 or pose.shape[-2:] != (NUM_JOINTS, 3):
        raise OohmgError(f"pose must have shape (T, 24, 3), got {tuple(getattr(pose, 'shape', ()))}")
    if not isinstance(trans, torch.Tensor) or trans.shape != pose.shape[:-2] + (3,):
        raise OohmgError(f"trans must have shape {tuple(pose.shape[:-2]) + (3,)}, got "
                         f"{tuple(getattr(trans, 'shape', ()))}")
    if not (torch.isfinite(pose).all() and torch.isfinite(trans).all()):
        raise OohmgError("pose or trans contains NaN or infinite values")
    R = axis_angle_to_matrix(pose)
    Rroot = R[..., 0, :, :]
    fwd = Rroot[..., :, 2]
    psi = torch.atan2(fwd[..., 0], fwd[..., 2])                                     # (..., T)
    Ryaw = _yaw_matrix(psi)
    root_local = Ryaw.transpose(-1, -2) @ Rroot
    T = pose.shape[-3]
    if T > 1:
        d = trans[..., 1:, :] - trans[..., :-1, :]
        d = (Ryaw[..., :-1, :, :].transpose(-1, -2) @ d[..., None])[..., 0]
        vel = torch.cat([d, d[..., -1:, :]], -2)[..., [0, 2]] * fps
        dpsi = _wrap(psi[..., 1:] - psi[..., :-1])
        yaw_vel = torch.cat([dpsi, dpsi[..., -1:]], -1) * fps
    else:
        vel = trans.new_zeros(trans.shape[:-1] + (2,))
        yaw_vel = psi.new_zeros(psi.shape)
    body = matrix_to_rotation_6d(R[..., BODY_SLICE, :, :]).flatten(-2)
    return torch.cat([body, matrix_to_rotation_6d(root_local), trans[..., 1:2], vel, yaw_vel[..., None]], -1)


def from_features(feats: torch.Tensor, fps: float = FPS, heading0: float | torch.Tensor = 0.0,
                  origin: tuple[float, float] | torch.Tensor = (0.0, 0.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """``(..., T, 136)`` -> ``pose (..., T, 24, 3)`` (hands at rest), ``trans (..., T, 3)``.

    Integrates the heading from ``heading0`` (radians) and the horizontal path from ``origin`` (x, z);
    ``to_features`` followed by this with the first frame's heading and position gives back the motion.
    """
    if not isinstance(feats, torch.Tensor) or feats.dim() < 2 or feats.shape[-1] != NUM_FEATURES:
        raise OohmgError(f"motion features must have shape (T, {NUM_FEATURES}), got "
                         f"{tuple(getattr(feats, 'shape', ()))}")
    heading0 = torch.as_tensor(heading0, dtype=feats.dtype)
    origin = torch.as_tensor(origin, dtype=feats.dtype)
    steps = feats[..., :-1, YAW_VEL] / fps
    psi = torch.cat([torch.zeros_like(feats[..., :1, YAW_VEL]), torch.cumsum(steps, -1)], -1)
    psi = psi + heading0[..., None]
    Ryaw = _yaw_matrix(psi)
    v = feats[..., VEL]
    v3 = torch.stack([v[..., 0], torch.zeros_like(v[..., 0]), v[..., 1]], -1)
    d = (Ryaw @ v3[..., None])[..., 0] / fps                                          # world steps
    xz = torch.cat([torch.zeros_like(d[..., :1, :]), torch.cumsum(d[..., :-1, :], -2)], -2)[..., [0, 2]]
    xz = xz + origin[..., None, :]
    trans = torch.stack([xz[..., 0], feats[..., HEIGHT], xz[..., 1]], -1)
    body = rotation_6d_to_matrix(feats[..., BODY].unflatten(-1, (NUM_BODY_JOINTS, 6)))
    root = Ryaw @ rotation_6d_to_matrix(feats[..., ROOT])
    eye = torch.eye(3, dtype=feats.dtype).expand(feats.shape[:-1] + (2, 3, 3))
    R = torch.cat([root[..., None, :, :], body, eye], -3)
    return matrix_to_axis_angle(R), trans


def feature_joints(feats: torch.Tensor, fps: float = FPS, trajectory: bool = True) -> torch.Tensor:
    """``(..., T, 136)`` -> ``(..., T, 24, 3)`` joint positions. ``trajectory=False``: the pelvis stays above
    the origin at its height and the heading stays 0, so errors of the integrated path do not count."""
    if trajectory:
        pose, trans = from_features(feats, fps)
        return forward_kinematics(pose, trans)
    f = feats.clone()
    f[..., VEL] = 0
    f[..., YAW_VEL] = 0
    pose, trans = from_features(f, fps)
    return forward_kinematics(pose, trans)


def body_joints(f: torch.Tensor) -> torch.Tensor:
    """``(..., 136)`` features -> ``(..., 24, 3)`` joint positions of the body alone: the root at identity and
    the origin, the hands at rest (what ``body_error`` compares)."""
    body = rotation_6d_to_matrix(f[..., BODY].unflatten(-1, (NUM_BODY_JOINTS, 6)))
    eye = torch.eye(3, dtype=f.dtype).expand(f.shape[:-1] + (1, 3, 3))
    return forward_kinematics(torch.cat([eye, body, eye, eye], -3))


def body_error(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-frame mean per-joint position error (metres) of the body alone (root at identity and the origin):
    ``(..., T, 136)`` x2 -> ``(..., T)``. What interpolating body poses can be compared on."""
    return (body_joints(a) - body_joints(b)).norm(dim=-1).mean(-1)


def standing_height(feats: torch.Tensor, root_known: torch.Tensor | None = None) -> torch.Tensor:
    """``(..., 136)`` features -> ``(...)`` the pelvis height (metres) at which the pose's lowest joint
    touches the floor, with the root's tilt where ``root_known (...)`` bool says it is known and upright
    elsewhere: what the legs say about the height, the generator's starting guess for it."""
    body = rotation_6d_to_matrix(feats[..., BODY].unflatten(-1, (NUM_BODY_JOINTS, 6)))
    eye = torch.eye(3, dtype=feats.dtype, device=feats.device).expand(feats.shape[:-1] + (3, 3))
    root = rotation_6d_to_matrix(feats[..., ROOT])
    if root_known is not None:
        root = torch.where(root_known[..., None, None], root, eye)
    else:
        root = eye
    R = torch.cat([root[..., None, :, :], body, eye[..., None, :, :].expand(feats.shape[:-1] + (2, 3, 3))], -3)
    return SOLE - forward_kinematics(R)[..., 1].min(-1).values


# ------------------------------------------------------------------------------------------------ keys
def keys_to_features(frames: dict, T: int, with_root: bool | dict = True,
                     fps: float = FPS) -> tuple[torch.Tensor, torch.Tensor]:
    """Key poses -> the motion model's input: ``{frame index: (24, 3) or (21, 3) axis-angle}`` ->
    ``known (T, 136)`` features and ``mask (T, 136)`` bool.

    At a key frame the 21 body joints are known. A ``(24, 3)`` pose also gives the root orientation (its
    heading dropped: the representation has none) where ``with_root`` says so -- one bool for every key,
    or ``{frame: bool}`` (``prompts.Key.use_root``); a ``(21, 3)`` pose gives the body only. Root height
    and velocities are never known: a pose has none. Used by ``MaskedMotionModel.complete_poses`` and
    ``text2motion.prompt_features``, which check that there is a key at all.
    """
    known = torch.zeros(T, NUM_FEATURES)
    mask = torch.zeros(T, NUM_FEATURES, dtype=torch.bool)
    for t, p in frames.items():
        if not isinstance(t, int) or not 0 <= t < T:
            raise OohmgError(f"key frame index {t!r} is outside 0..{T - 1}")
        p = torch.as_tensor(p, dtype=torch.float32)
        if p.shape == (NUM_BODY_JOINTS, 3):
            p, root = torch.cat([p.new_zeros(1, 3), p, p.new_zeros(2, 3)]), False
        elif p.shape == (NUM_JOINTS, 3):
            root = with_root[t] if isinstance(with_root, dict) else with_root
        else:
            raise OohmgError(f"key pose at frame {t} must have shape (24, 3) or (21, 3), got {tuple(p.shape)}")
        known[t] = to_features(p[None], torch.zeros(1, 3), fps)[0]
        mask[t, BODY] = True
        mask[t, ROOT] = root
    return known, mask



def frame_mask_to_features(frame_mask: torch.Tensor, root: bool = True) -> torch.Tensor:
    """``(..., T)`` bool known frames -> ``(..., T, 136)`` bool: body (and root orientation) entries known."""
    m = torch.zeros(frame_mask.shape + (NUM_FEATURES,), dtype=torch.bool, device=frame_mask.device)
    m[..., BODY] = frame_mask[..., None]
    if root:
        m[..., ROOT] = frame_mask[..., None]
    return m



def _key_neighbours(known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``known (N, T, F)`` bool -> the last key at or before each frame (-1: none) and the first at or
    after it (T: none), ``(N, T, F)`` long each."""
    N, T, F = known.shape
    t = torch.arange(T, device=known.device)[None, :, None].expand(N, T, F)
    prev = torch.where(known, t, torch.full_like(t, -1)).cummax(1).values
    nxt = torch.where(known, t, torch.full_like(t, T)).flip(1).cummin(1).values.flip(1)
    return prev, nxt



def interpolate_known(x: torch.Tensor, known: torch.Tensor, cubic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Each feature interpolated in time between the frames where it is known, held before the first and
    after the last: ``x (N, T, F)``, ``known (N, T, F)`` bool -> ``(interp (N, T, F), defined (N, T, F)
    bool)``; ``defined`` is False (and ``interp`` 0) for a feature known at no frame of a sample.

    Linear by default; ``cubic``: a Catmull-Rom spline (cubic Hermite, each key's tangent the slope between
    its two neighbouring keys, one-sided at the ends), which passes through the same keys with a velocity
    continuous at them -- linear interpolation's kinks are acceleration spikes at every key.

    What the generator starts from (see ``MaskedMotionModel.generate``). Interpolated 6D rotations are
    rotations after ``rotation_6d_to_matrix``'s Gram-Schmidt, close to slerp for the gaps of a prompt; the
    interpolation is linear in the values, so it commutes with the normalisation."""
    N, T, F = x.shape
    t = torch.arange(T, device=x.device)[None, :, None].expand(N, T, F)
    prev, nxt = _key_neighbours(known)
    defined = (prev >= 0) | (nxt < T)
    a = torch.where(prev >= 0, prev, nxt).clamp(0, T - 1)
    b = torch.where(nxt < T, nxt, prev).clamp(0, T - 1)
    xa, xb = x.gather(1, a), x.gather(1, b)
    w = ((t - a) / (b - a).clamp(min=1)).clamp(0, 1).to(x.dtype)
    if not cubic:
        interp = xa + w * (xb - xa)
    else:
        # the keys before a and after b (a itself / b itself where there is none)
        before = torch.cat([torch.full_like(prev[:, :1], -1), prev[:, :-1]], 1)
        after = torch.cat([nxt[:, 1:], torch.full_like(nxt[:, :1], T)], 1)
        a0 = torch.where(before.gather(1, a) >= 0, before.gather(1, a), a).clamp(0, T - 1)
        b1 = torch.where(after.gather(1, b) < T, after.gather(1, b), b).clamp(0, T - 1)
        h = (b - a).to(x.dtype)
        slope = lambda i, j: (x.gather(1, j) - x.gather(1, i)) / (j - i).clamp(min=1).to(x.dtype)  # noqa: E731
        ma = torch.where(a0 < a, slope(a0, b), slope(a, b)) * h      # tangents, per unit of w
        mb = torch.where(b1 > b, slope(a, b1), slope(a, b)) * h
        w2, w3 = w * w, w * w * w
        interp = (2 * w3 - 3 * w2 + 1) * xa + (w3 - 2 * w2 + w) * ma + (3 * w2 - 2 * w3) * xb + (w3 - w2) * mb
    return torch.where(defined, interp, torch.zeros_like(x)), defined



def lerp_feature_keys(target: torch.Tensor, keys: list[int]) -> torch.Tensor:
    """Every feature interpolated linearly between the ``keys`` frames of ``target`` (held before the first
    and after the last): the Interpolation baseline of completion, ``(T, 136)`` -> ``(T, 136)``. Linear on
    the features, 6D rotations included; ``baselines.interpolate_keys`` is another: ``{frame: (24, 3)}``
    poses, every joint slerped."""
    T = len(target)
    out = target.clone()
    ks = sorted(keys)
    for t in range(T):
        if t <= ks[0]:
            out[t] = target[ks[0]]
        elif t >= ks[-1]:
            out[t] = target[ks[-1]]
        else:
            j = max(i for i in range(len(ks)) if ks[i] <= t)
            a, b = ks[j], ks[j + 1]
            w = (t - a) / (b - a)
            out[t] = (1 - w) * target[a] + w * target[b]
    return out



def smoothstep(s: torch.Tensor) -> torch.Tensor:
    """``3 s^2 - 2 s^3`` of ``s`` clamped to [0, 1]: 0 to 1 with zero slope at both ends (the kit's fades:
    ``key_bump``, ``complete_long``'s cross-fade, ``feet``'s pins)."""
    s = s.clamp(0, 1)
    return s * s * (3 - 2 * s)


def key_bump(frames: torch.Tensor, ramp: int = 10) -> torch.Tensor:
    """``(N, T)`` bool key frames -> ``(N, T)`` weights in [0, 1]: 0 at a key, rising (smoothstep, so with
    zero slope at the key) to 1 halfway to the next key, or ``ramp`` frames past the first / last one.
    The generator's residual is multiplied by it (``MotionConfig.residual_gate``): the keys stay exact and
    the motion leaves them smoothly; the model can only add between them. All ones where no frame is a key."""
    prev, nxt = _key_neighbours(frames[..., None])
    prev, nxt = prev[..., 0], nxt[..., 0]
    T = frames.shape[-1]
    t = torch.arange(T, device=frames.device).expand_as(prev)
    inner = (prev >= 0) & (nxt < T)
    d = torch.minimum(torch.where(prev >= 0, t - prev, T), torch.where(nxt < T, nxt - t, T)).to(torch.float32)
    half = torch.where(inner, (nxt - prev).to(torch.float32) / 2, torch.full_like(d, float(ramp)))
    s = smoothstep(d / half.clamp(min=1))
    return torch.where(frames.any(-1, keepdim=True), s, torch.ones_like(s))
