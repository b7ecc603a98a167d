"""Pose prompts: the "sequence of masks" with a few known poses that the motion generator completes.

Paper, supplementary Sec. 2.2 "OOHMG Prompt Details": "Given a text, our text-to-pose generator
synthesizes the text-consistent pose and places it in the middle of a sequence of masks to form the
prompt." A single pose tends to give a motion of similar poses, so a prompt may instead hold several
poses - "the fore-pose, middle pose, and post-pose" - and "adding an initial pose (which latent poses of
VPoser is a zero vector) to the prompt can significantly improve the variation of the generated motions"
(Table 3: Top10 0.3135 -> 0.3231 with the initial pose).

A :class:`PosePrompt` is ``T`` frames of which a few are known (``keys``); :meth:`PosePrompt.mask` and
:meth:`PosePrompt.known_poses` are what the motion generator takes. Texts are turned into poses by a
``generator`` callable ``text_to_pose(list[str]) -> (N, 24, 3)`` (or ``(N, 21, 3)`` body poses) passed in
by the caller, so this module does not depend on the text-to-pose network.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import torch

from .errors import OohmgError
from .motion_features import FPS
from .posecodes import CONCEPTS, concept_matrix
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, slerp_matrix
from .skeleton import (FEET, JOINT_INDEX, NUM_BODY_JOINTS, NUM_JOINTS, forward_kinematics, full_pose, mirror_pose,
                       root_relative_joints)
from .texts import check_texts

PosesOfTexts = Callable[[list], torch.Tensor]  # what a prompt calls "generator": list[str] -> (N, 24, 3) poses
SOURCES = ("text", "initial pose", "given")


@dataclass
class Key:
    """One known frame. pose: ``(24, 3)`` axis-angle; source: ``"text"``, ``"initial pose"`` or ``"given"``;
    text: the text it came from; use_root: whether the motion should follow this pose's root rotation
    (text-generated poses carry no meaningful root, so it is False for them)."""

    pose: torch.Tensor
    source: str = "given"
    text: str | None = None
    use_root: bool = False

    @property
    def label(self) -> str:
        if self.source == "initial pose":
            return "init"
        if self.source == "text":
            return self.text if len(self.text) <= 24 else self.text[:23] + "~"
        return "pose"


@dataclass
class PosePrompt:
    """A motion prompt: ``length`` frames, ``keys`` maps a frame index in ``[0, length)`` to a :class:`Key`."""

    length: int
    keys: dict[int, Key] = field(default_factory=dict)
    fps: float = FPS
    root_velocity: torch.Tensor | None = None  # (T, 3): the root path, see with_root_path; None: the model's own

    def __post_init__(self):
        if not isinstance(self.length, int) or self.length < 2:
            raise OohmgError(f"a prompt needs at least 2 frames, got T={self.length!r}")
        if not float(self.fps) > 0:
            raise OohmgError(f"fps must be positive, got {self.fps!r}")
        for f, k in self.keys.items():
            _check_frame(f, self.length)
            if not isinstance(k, Key):
                raise OohmgError(f"keys[{f}] must be a Key, got {type(k).__name__}")
            if k.source not in SOURCES:
                raise OohmgError(f"keys[{f}].source must be one of {SOURCES}, got {k.source!r}")
            k.pose = _as_pose(k.pose, f"keys[{f}].pose")
        self.keys = dict(sorted(self.keys.items()))
        if self.root_velocity is not None:
            try:
                v = torch.as_tensor(self.root_velocity, dtype=torch.float32)
            except (TypeError, ValueError, RuntimeError):
                v = torch.full((0,), float("nan"))
            if v.shape != (self.length, 3) or not torch.isfinite(v).all():
                raise OohmgError(f"root_velocity must be a finite ({self.length}, 3) tensor (sideways and forward "
                                 f"speed in m/s, turning in rad/s, per frame), got shape {tuple(v.shape)}")
            self.root_velocity = v

    @property
    def T(self) -> int:
        return self.length

    def mask(self) -> torch.Tensor:
        """``(T,)`` bool: True at the known frames."""
        m = torch.zeros(self.length, dtype=torch.bool)
        m[list(self.keys)] = True
        return m

    def root_mask(self) -> torch.Tensor:
        """``(T,)`` bool: True at the keys whose root orientation should be kept (given poses, not texts)."""
        m = torch.zeros(self.length, dtype=torch.bool)
        m[[f for f, k in self.keys.items() if k.use_root]] = True
        return m

    def known_poses(self) -> torch.Tensor:
        """``(T, 24, 3)`` axis-angle: the key poses at their frames, zeros (the masked frames) elsewhere."""
        out = torch.zeros(self.length, NUM_JOINTS, 3)
        for f, k in self.keys.items():
            out[f] = k.pose
        return out

    def __repr__(self) -> str:
        # One dot per ~4 masked frames, so that the spacing of the keys reads at a glance; a long prompt
        # (a walk has a key every half step) shows its first and last keys and counts the rest.
        parts, prev = [], -1
        items = list(self.keys.items())
        for i, (f, k) in enumerate(items):
            gap = f - prev - 1
            if len(items) > _REPR_KEYS and _REPR_KEYS // 2 <= i < len(items) - _REPR_KEYS // 2:
                if i == _REPR_KEYS // 2:
                    parts.append(f"...({len(items) - 2 * (_REPR_KEYS // 2)} more keys)...")
            else:
                parts.append("." * -(-gap // 4) + f"[{k.label}@{f}]")
            prev = f
        parts.append("." * -(-(self.length - prev - 1) // 4))
        path = ""
        if self.root_velocity is not None:
            top = float(self.root_velocity[:, :2].norm(dim=-1).max())
            path = " | root path: " + (f"travels, up to {top:.2f} m/s" if top > 0 else "stays in place")
        return f"PosePrompt(T={self.length}): " + "".join(parts) + path


_REPR_KEYS = 10  # PosePrompt's repr lists at most this many keys

# ------------------------------------------------------------------------------------------------- helpers
def _check_frame(f, T: int) -> int:
    if isinstance(f, bool) or not isinstance(f, int):
        raise OohmgError(f"key frames must be integers, got {f!r}")
    if not 0 <= f < T:
        raise OohmgError(f"key frame {f} is outside [0, {T})")
    return f


def _as_pose(p, what: str = "pose") -> torch.Tensor:
    """``(24, 3)`` or ``(21, 3)`` body pose (root and hands at rest) -> ``(24, 3)`` float32."""
    if not isinstance(p, torch.Tensor):
        try:
            p = torch.as_tensor(p, dtype=torch.float32)
        except (TypeError, ValueError):
            raise OohmgError(f"{what} must be a (24, 3) axis-angle pose or a text, got {type(p).__name__}") from None
    p = p.detach().float().cpu()
    if p.shape == (NUM_BODY_JOINTS, 3):
        p = full_pose(p)
    if p.shape != (NUM_JOINTS, 3):
        raise OohmgError(f"{what} must have shape (24, 3) or (21, 3), got {tuple(p.shape)}")
    if not torch.isfinite(p).all():
        raise OohmgError(f"{what} contains NaN or infinite values")
    return p


def _resolve(items: Sequence, generator: PosesOfTexts | None) -> list[Key]:
    """Texts -> :class:`Key` through one batched generator call; poses are kept as ``"given"``."""
    texts = [x for x in items if isinstance(x, str)]
    poses = iter(())
    if texts:
        if generator is None:
            raise OohmgError(f"the prompt holds texts ({texts[0]!r}, ...): pass generator=... "
                             "(a callable list[str] -> (N, 24, 3) poses, e.g. a text-to-pose generator)")
        check_texts(texts)
        out = generator(list(texts))
        if not isinstance(out, torch.Tensor) or out.dim() != 3 or out.shape[0] != len(texts):
            raise OohmgError(f"the generator must return ({len(texts)}, 24, 3) poses, got "
                             f"{tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__}")
        poses = iter(out)
    keys = []
    for x in items:
        if isinstance(x, str):
            keys.append(Key(_as_pose(next(poses), f"generated pose for {x!r}"), "text", x))
        else:
            keys.append(Key(_as_pose(x), "given", use_root=True))
    return keys


# ------------------------------------------------------------------------------------------- constructors
def from_keys(keys: Sequence[tuple[int, object]], T: int = 60, generator: PosesOfTexts | None = None,
              fps: float = FPS) -> PosePrompt:
    """A prompt from ``[(frame, pose or text), ...]``; frames must be distinct and in ``[0, T)``."""
    if not isinstance(T, int) or T < 2:
        raise OohmgError(f"a prompt needs at least 2 frames, got T={T!r}")
    keys = list(keys)
    if not keys:
        raise OohmgError("a prompt needs at least one key pose")
    frames = [_check_frame(f, T) for f, _ in keys]
    dup = sorted({f for f in frames if frames.count(f) > 1})
    if dup:
        raise OohmgError(f"duplicate key frames {dup}: one pose per frame")
    resolved = _resolve([x for _, x in keys], generator)
    return PosePrompt(T, dict(zip(frames, resolved)), fps)


def pose_prompt(pose_or_text, T: int = 60, generator: PosesOfTexts | None = None, fps: float = FPS) -> PosePrompt:
    """The paper's default prompt: one pose (or a text's generated pose) in the middle, frame ``T // 2``."""
    if not isinstance(T, int) or T < 2:
        raise OohmgError(f"a prompt needs at least 2 frames, got T={T!r}")
    return from_keys([(T // 2, pose_or_text)], T, generator, fps)


def fore_middle_post(fore, middle, post, T: int = 60, generator: PosesOfTexts | None = None,
                     fps: float = FPS) -> PosePrompt:
    """Three poses (or texts) steering the motion: fore at ``round(T / 6)``, middle at ``T // 2``, post at
    ``round(5 T / 6)`` (frames 10, 30, 50 of 60): evenly spread, a sixth of the clip from each end so
    that the generator still has frames to move into the first pose and out of the last."""
    if not isinstance(T, int) or T < 6:
        raise OohmgError(f"a fore/middle/post prompt needs at least 6 frames, got T={T!r}")
    frames = [round(T / 6), T // 2, min(T - 1, round(5 * T / 6))]
    return from_keys(list(zip(frames, (fore, middle, post))), T, generator, fps)


def with_initial_pose(prompt: PosePrompt, pose=None) -> PosePrompt:
    """A copy of ``prompt`` with the initial pose at frame 0 (Sec. 2.2, Table 3).

    pose: ``(24, 3)``; default the pose prior's zero-latent decode, ``prior.load_prior().initial_pose()``.
    """
    if not isinstance(prompt, PosePrompt):
        raise OohmgError(f"with_initial_pose takes a PosePrompt, got {type(prompt).__name__}")
    if 0 in prompt.keys:
        raise OohmgError(f"frame 0 already holds a key ({prompt.keys[0].label}); the initial pose goes there")
    if pose is None:
        from .prior import load_prior  # the prior is a lower layer; loaded only when needed
        pose = load_prior().initial_pose()
    keys = {0: Key(_as_pose(pose, "initial pose"), "initial pose"), **prompt.keys}
    return PosePrompt(prompt.length, keys, prompt.fps, prompt.root_velocity)


def kp_frames(K: int, T: int) -> list[int]:
    """Where a K-pose KP prompt places its poses in T frames: evenly, ``round((k + 1) T / (K + 1))``."""
    if K < 1 or T < K:
        raise OohmgError(f"cannot place {K} poses in {T} frames")
    return [min(T - 1, round((k + 1) * T / (K + 1))) for k in range(K)]


# ------------------------------------------------------------------------------------------- the root path
# The kit's mocap has no clip that holds still and no walk longer than one 1.3-s cycle (notebook 04), so
# the motion model cannot learn from it alone that a held pose stays in place or that a step keeps walking.
# A prompt can say both: a root path (the root's velocity at every frame, which the model keeps) and, for a
# pose that is a step, the steps themselves as keys. A rule of the kit's prompts, not of the paper.
_MOCAP: dict = {}
LEGS = [1, 2, 4, 5, 7, 8, 10, 11]  # hips, knees, ankles, feet: what a passing pose takes from the mocap
PLANTED_M, LIFTED_M = 0.05, 0.08    # a foot on the floor / lifted off it (heights of the ball of the foot)


def is_step(poses: torch.Tensor) -> torch.Tensor:
    """``(K, 24, 3)`` poses -> ``(K,)`` bool: the pose is a step (``posecodes``' "stride": one foot forward,
    one back, both low, the body upright -- as in walking; a lunge is not one)."""
    return torch.as_tensor(concept_matrix(forward_kinematics(poses.float()))[:, CONCEPTS.index("stride")])


def _mocap() -> dict:
    """What the mocap says about steps, computed once from every clip and its mirror at the model's rate:
    ``step_speed`` (the median root speed of its frames that are steps, m/s) and ``passing`` ({0: left,
    1: right foot swinging} -> poses in which that foot is lifted beside the planted one while the root
    moves: the middle of a step)."""
    if not _MOCAP:
        from . import data
        from .motion_features import VEL, to_features
        speeds, passing = [], {0: [], 1: []}
        for c in data.load_clips():
            for cc in (c, data.mirror_clip(c)):
                r = data.resample(cc, FPS)
                speed = to_features(r.pose, r.trans, FPS)[:, VEL].norm(dim=-1)
                speeds.append(speed[is_step(r.pose)])
                height = forward_kinematics(r.pose, r.trans)[:, list(FEET), 1]
                rel = root_relative_joints(r.pose)
                beside = (rel[:, FEET[0], 2] - rel[:, FEET[1], 2]).abs() < 0.15
                for sw in (0, 1):
                    ok = (height[:, sw] > LIFTED_M) & (height[:, 1 - sw] < PLANTED_M) & beside & (speed > 0.5)
                    passing[sw].append(r.pose[ok])
        _MOCAP["step_speed"] = float(torch.cat(speeds).median())
        _MOCAP["passing"] = {k: torch.cat(v) for k, v in passing.items()}
    return _MOCAP


def step_speed() -> float:
    """The median horizontal root speed (m/s) of the mocap's frames whose pose is a step (``is_step``)."""
    return _mocap()["step_speed"]


def step_frames(pose: torch.Tensor, fps: float = FPS) -> int:
    """Frames from one step to the next for a step ``pose``: the time its step length (how far apart the
    ankles are, front to back) takes at ``step_speed()``, 6 to 30 frames at 20 fps."""
    j = root_relative_joints(pose.float()[None])[0]
    length = float((j[JOINT_INDEX["left_ankle"], 2] - j[JOINT_INDEX["right_ankle"], 2]).abs())
    return int(min(1.5 * fps, max(0.3 * fps, round(fps * length / step_speed()))))


def passing_pose(step: torch.Tensor, next_step: torch.Tensor) -> torch.Tensor:
    """The middle of the step from ``step`` to ``next_step`` (both ``(24, 3)``): halfway between them (every
    joint slerped), with the legs of the nearest mocap passing pose whose swinging foot is the one that
    goes from behind to in front -- so the foot leaves the floor instead of sliding along it."""
    mid = matrix_to_axis_angle(slerp_matrix(axis_angle_to_matrix(step), axis_angle_to_matrix(next_step),
                                            torch.full((NUM_JOINTS, 1), 0.5)))
    j = root_relative_joints(step[None])[0]
    swing = 1 if j[JOINT_INDEX["left_ankle"], 2] > j[JOINT_INDEX["right_ankle"], 2] else 0  # the foot behind
    cand = _mocap()["passing"][swing]
    if not len(cand):
        return mid
    d = (root_relative_joints(cand)[:, LEGS] - root_relative_joints(mid[None])[0, LEGS]).norm(dim=-1).mean(-1)
    mid[LEGS] = cand[int(d.argmin())][LEGS]
    return mid


def with_root_path(prompt: PosePrompt, velocity: torch.Tensor | None = None) -> PosePrompt:
    """A copy of ``prompt`` with a root path: ``velocity (T, 3)`` per frame (sideways and forward speed in
    m/s in the body's heading frame, turning in rad/s), given to the motion model at every frame.

    Default: from the key poses. No text's key is a step (``is_step``): speed 0 everywhere -- a held pose
    stays in place. A text's key that is a step walks: the stretch it governs (from one step after the previous key
    that is not a step, or the start, to one step before the next one, or the end) gets a key every half
    step (``step_frames``): the step pose, a passing pose (``passing_pose``), the step mirrored
    (``skeleton.mirror_pose``: the other foot in front), the other passing pose, and so on, anchored on the
    step key; and forward speed ``step_speed()`` (ramping up and down over one step). Where the path
    moves, ``text2motion`` lets the planted foot carry the pelvis (``text2motion.plant_feet``).
    """
    if not isinstance(prompt, PosePrompt):
        raise OohmgError(f"with_root_path takes a PosePrompt, got {type(prompt).__name__}")
    if velocity is not None:
        return PosePrompt(prompt.length, dict(prompt.keys), prompt.fps, velocity)
    if not prompt.keys:
        raise OohmgError("with_root_path needs a prompt with at least one key")
    T = prompt.length
    frames, ks = list(prompt.keys), list(prompt.keys.values())
    # Only a text's pose walks: the text-to-pose generator gives one pose for "walking", while poses a user
    # gives are their own keys (a step among them is kept as given, with the root held).
    steps = [bool(s) and k.source == "text" for s, k in zip(is_step(torch.stack([k.pose for k in ks])), ks)]
    # A step repeated (text_prompts puts a text's pose in every 3 s) is one walk, not a restart every 3 s.
    keep = [not (steps[i] and i and steps[i - 1] and torch.equal(ks[i].pose, ks[i - 1].pose)) for i in range(len(ks))]
    frames, ks, steps = ([x for x, k in zip(xs, keep) if k] for xs in (frames, ks, steps))
    keys, speed = dict(zip(frames, ks)), torch.zeros(T)
    t = torch.arange(T, dtype=torch.float32)
    for i, (f, k) in enumerate(zip(frames, ks)):
        if not steps[i]:
            continue
        n = step_frames(k.pose, prompt.fps)
        # its stretch: to one step from a held key, halfway to another step, or to the prompt's end
        lo = 0 if i == 0 else (frames[i - 1] + n if not steps[i - 1] else (frames[i - 1] + f) // 2 + 1)
        hi = T - 1 if i == len(frames) - 1 else (frames[i + 1] - n if not steps[i + 1] else (f + frames[i + 1]) // 2)
        if lo > hi:
            continue
        cycle = [k.pose, None, mirror_pose(k.pose), None]
        cycle[1], cycle[3] = passing_pose(cycle[0], cycle[2]), passing_pose(cycle[2], cycle[0])
        half = n / 2
        for q in range(-int((f - lo) // half), int((hi - f) // half) + 1):
            g = int(round(f + q * half))
            if lo <= g <= hi and g not in keys:
                keys[g] = Key(cycle[q % 4], k.source, k.text)
        up = (t - (lo - n)) / n if lo > 0 else torch.ones(T)        # ramp up from a held key, not at the start
        down = ((hi + n) - t) / n if hi < T - 1 else torch.ones(T)
        inside = (t >= lo - n) & (t <= hi + n)
        speed = torch.maximum(speed, torch.where(inside, torch.minimum(up, down).clamp(0, 1), torch.zeros(T)) * step_speed())
    v = torch.zeros(T, 3)
    v[:, 1] = speed
    return PosePrompt(T, keys, prompt.fps, v)
