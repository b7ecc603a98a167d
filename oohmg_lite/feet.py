"""Feet on the floor: two clean-ups of a generated motion's feet (an addition of the kit; the paper has none).

A motion from the masked motion model has the pelvis height it predicts, and legs that it generates
between key poses. Two things can then go wrong that a viewer sees at once (issue 10, measured on the
held-out motion texts, 15 s each):

- **the body sinks.** The height is never given to the model (a pose has none). The kit's earlier lite
  weights predicted one too low for text-made keys: the lowest joint sat 5 to 15 cm *below* the floor
  (median over frames: -0.05 m for "a person walking forward", -0.16 m for "someone running fast"; the
  mocap's: +0.02 to +0.04 m). The shipped weights, trained with a loss on joint positions
  (``MotionConfig.lambda_pos``), stand +0.5 to +3 cm above it. :func:`ground` lifts every frame whose
  lowest joint is below ``SOLE`` (where the rest pose's soles are) by just that much; a frame above the
  floor (a jump) is left alone.
- **the feet slide.** With the root path's pelvis carried by the foot that moves backwards
  (``text2motion.plant_feet``), that foot is still; but the model may put the front foot down a few frames
  before it starts moving back, so a foot on the floor skims forward (the earlier weights' walks: 0.6-0.9
  m/s of foot skating after grounding; the shipped weights' raw walks 0.2-0.6; the mocap's worst clip
  0.73). :func:`lock_feet` keeps a foot that is on the
  floor where it stands: for each stretch of frames in which a foot is below ``CONTACT_HEIGHT_M``, the
  foot is pinned to where it is slowest in that stretch (or, where the stretch holds key frames of the
  prompt, to where it is at each key, so that a key's legs stay as asked), and the leg reaches it by
  two-bone inverse kinematics (hip and knee turn, the foot keeps its orientation in the world), faded in and out over
  ``blend`` frames so that nothing jumps. The animation industry's foot-skate clean-up (Kovar et al.,
  "Footskate cleanup for motion capture editing", 2002) in its simplest form.

``clean_feet`` does both; ``text2motion`` applies it to the motions of prompts with a root path (the
default), so ``root_path=False`` still gives the model's raw output, the paper's way.
"""
from __future__ import annotations

import torch

from .errors import OohmgError
from .motion_features import SOLE, smoothstep
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle
from .skeleton import JOINT_INDEX, PARENTS, check_poses, forward_kinematics

CONTACT_HEIGHT_M = 0.05  # a foot is on the floor below this height (the mocap's feet rest at 0.00-0.03 m)
LEGS = tuple(tuple(JOINT_INDEX[f"{side}_{j}"] for j in ("hip", "knee", "ankle", "foot"))
             for side in ("left", "right"))


def _check(pose: torch.Tensor, trans: torch.Tensor) -> None:
    check_poses(pose, "pose", lead="T")
    if not (isinstance(trans, torch.Tensor) and trans.shape == (pose.shape[0], 3)):
        raise OohmgError(f"trans must have shape ({pose.shape[0]}, 3), got {tuple(getattr(trans, 'shape', ()))}")
    if not torch.isfinite(trans).all():
        raise OohmgError("trans contains NaN or infinite values")


def ground(pose: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
    """``pose (T, 24, 3)``, ``trans (T, 3)`` -> ``trans`` with each frame lifted so that its lowest joint
    is not below ``SOLE`` (the rest pose's sole height; nothing changes where it is already above)."""
    _check(pose, trans)
    low = forward_kinematics(pose, trans)[..., 1].amin(-1)
    out = trans.clone()
    out[:, 1] += (SOLE - low).clamp_min(0)
    return out


def _runs(on: torch.Tensor) -> list[tuple[int, int]]:
    """``(T,)`` bool -> ``[(first, last)]`` of its runs of True (inclusive)."""
    out, start = [], None
    for t, v in enumerate(on.tolist() + [False]):
        if v and start is None:
            start = t
        elif not v and start is not None:
            out.append((start, t - 1))
            start = None
    return out


def _pins(foot: torch.Tensor, contact: float, blend: int, keys=()) -> tuple[torch.Tensor, torch.Tensor]:
    """One foot's world positions ``(T, 3)`` -> ``(weight (T,), pin (T, 2))``: for every stretch on the
    floor (at least two frames below ``contact``), the floor position where the foot is slowest, with
    weight 1 on the stretch and a smoothstep fade over ``blend`` frames either side.

    ``keys``: frames whose pose the prompt gives. A stretch that holds keys is pinned where the foot is at
    its key instead, so that the key's legs stay as asked; one that holds several is cut halfway between
    each two, each part pinned at its own key, and the weight dips to 0 at each cut over ``blend`` frames,
    so that the foot moves from one key's place to the next's there instead of jumping. A key off the
    stretch but within its fade gets a dip to 0 too."""
    T = len(foot)
    weight, pin = torch.zeros(T, dtype=foot.dtype), foot[:, [0, 2]].clone()
    speed = torch.cat([foot[1:, [0, 2]] - foot[:-1, [0, 2]], foot.new_zeros(1, 2)]).norm(dim=-1)
    t = torch.arange(T, dtype=foot.dtype)
    dip = max(blend, 1)
    for a, b in _runs(foot[:, 1] < contact):
        if b == a:
            continue
        w = smoothstep(1 - torch.clamp(torch.maximum(a - t, t - b), min=0) / (blend + 1))
        inside = [k for k in keys if a <= k <= b]
        # the last frame's speed is to the next frame: not in the run
        anchors = inside or [a + int(speed[a:b].argmin())]
        cuts = [(k0 + k1 + 1) // 2 for k0, k1 in zip(anchors, anchors[1:])]   # part i starts at cuts[i - 1]
        part = torch.bucketize(t, torch.tensor(cuts, dtype=t.dtype), right=True)   # all 0 without cuts
        for c in cuts:   # frames c - 1 and c keep the foot where the model put it; ``blend`` frames to full weight
            w = w * smoothstep((torch.abs(t - (c - 0.5)) - 0.5) / dip)
        for k in keys:   # a key just off the stretch, within its fade, keeps its leg too
            if not a <= k <= b:
                w = w * smoothstep(torch.abs(t - k) / dip)
        take = w > weight
        weight = torch.where(take, w, weight)
        pin[take] = foot[torch.tensor(anchors)[part[take]]][:, [0, 2]]
    return weight, pin


def _two_bone(H, K, A, target, knee_axis):
    """Two-bone IK, batched ``(M, 3)``: the hip ``H`` stays, the knee bends and the hip turns so that the
    ankle moves from ``A`` to ``target`` (as near as the leg's length allows). Returns the rotations
    ``(M, 3, 3)`` about the knee and about the hip to apply to the shin and to the whole leg."""
    l1, l2 = (K - H).norm(dim=-1), (A - K).norm(dim=-1)
    D0 = (A - H).norm(dim=-1)
    D = (target - H).norm(dim=-1).clamp(min=(l1 - l2).abs() + 1e-3, max=l1 + l2 - 1e-4)

    def interior(dist):
        return torch.acos(((l1 ** 2 + l2 ** 2 - dist ** 2) / (2 * l1 * l2)).clamp(-1 + 1e-7, 1 - 1e-7))

    n = torch.cross(H - K, A - K, dim=-1)
    straight = n.norm(dim=-1, keepdim=True) < 1e-6
    # a straight leg has no bending plane: bend about the knee's own axis (flexion is +x, so -x opens it)
    n = torch.where(straight, -knee_axis, n)
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    bend = axis_angle_to_matrix(n * (interior(D) - interior(D0))[:, None])
    A1 = K + (bend @ (A - K)[..., None])[..., 0]
    u1, u2 = A1 - H, target - H
    u1, u2 = u1 / u1.norm(dim=-1, keepdim=True), u2 / u2.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    c = torch.cross(u1, u2, dim=-1)
    angle = torch.atan2(c.norm(dim=-1), (u1 * u2).sum(-1))
    turn = axis_angle_to_matrix(c * (angle / c.norm(dim=-1).clamp_min(1e-12))[:, None])
    return bend, turn


def lock_feet(pose: torch.Tensor, trans: torch.Tensor, contact: float = CONTACT_HEIGHT_M,
              blend: int = 3, keys=()) -> torch.Tensor:
    """``pose (T, 24, 3)``, ``trans (T, 3)`` -> ``pose`` whose feet stay put while on the floor (below
    ``contact`` for two frames or more), by two-bone IK of each leg; see the module's note. The pelvis
    and everything above it are unchanged; a foot off the floor (or whose fade weight is 0) too.
    ``keys``: the prompt's key frames, whose legs stay as they are (``_pins``)."""
    _check(pose, trans)
    R = axis_angle_to_matrix(pose)
    J, G = forward_kinematics(R, trans, return_transforms=True)
    R = R.clone()
    for hip, knee, ankle, foot in LEGS:
        w, pin = _pins(J[:, foot], contact, blend, keys)
        m = w > 0
        if not bool(m.any()):
            continue
        F = J[m, foot]
        want = F.clone()
        want[:, [0, 2]] = F[:, [0, 2]] + w[m, None] * (pin[m] - F[:, [0, 2]])
        A = J[m, ankle]
        bend, turn = _two_bone(J[m, hip], J[m, knee], A, want - (F - A), G[m, knee][..., 0])
        g_hip = turn @ G[m, hip]
        g_knee = turn @ bend @ G[m, knee]
        R[m, hip] = G[m, PARENTS[hip]].transpose(-1, -2) @ g_hip
        R[m, knee] = g_hip.transpose(-1, -2) @ g_knee
        R[m, ankle] = g_knee.transpose(-1, -2) @ G[m, ankle]   # the foot keeps its orientation in the world
    return matrix_to_axis_angle(R)


def clean_feet(pose: torch.Tensor, trans: torch.Tensor, keys=()) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`ground` then :func:`lock_feet` (``keys``: the prompt's key frames, whose legs stay as asked):
    ``(pose, trans)`` -> ``(pose, trans)``."""
    trans = ground(pose, trans)
    return lock_feet(pose, trans, keys=keys), trans
