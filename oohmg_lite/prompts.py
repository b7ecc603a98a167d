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
from .skeleton import NUM_BODY_JOINTS, NUM_JOINTS, full_pose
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
        # One dot per ~4 masked frames, so that the spacing of the keys reads at a glance.
        parts, prev = [], -1
        for f, k in self.keys.items():
            gap = f - prev - 1
            parts.append("." * -(-gap // 4) + f"[{k.label}@{f}]")
            prev = f
        parts.append("." * -(-(self.length - prev - 1) // 4))
        return f"PosePrompt(T={self.length}): " + "".join(parts)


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
    return PosePrompt(prompt.length, keys, prompt.fps)


def kp_frames(K: int, T: int) -> list[int]:
    """Where a K-pose KP prompt places its poses in T frames: evenly, ``round((k + 1) T / (K + 1))``."""
    if K < 1 or T < K:
        raise OohmgError(f"cannot place {K} poses in {T} frames")
    return [min(T - 1, round((k + 1) * T / (K + 1))) for k in range(K)]
