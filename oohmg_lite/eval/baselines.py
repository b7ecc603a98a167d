"""The baselines the paper compares with (main paper Sec. 4; supplementary Sec. 2.1), through the same
interface as the kit's own generators.

    "As for Interpolation / Matching / Optimize / VPoserOptimize / AvatarCLIP, we adopt and use their
    open-released code and make small revisions for evaluations. Particularly, Interpolation and AvatarCLIP
    are originally developed for generating motion using Top5 poses of a text." (Sec. 2.1)

Text-to-pose, ``generate(texts or (N, D) features) -> (N, 24, 3)`` axis-angle (root and hands at rest):

- :class:`Matching` -- retrieval: the bank pose whose cached original-pipeline feature best matches the
  text (AvatarCLIP's pose codebook lookup). Real poses, but only those the bank holds.
- :class:`Optimize` -- gradient ascent of TPA's cosine on the body pose itself (21 x 6D), from the rest
  pose. Free to leave the space of real poses.
- :class:`VPoserOptimize` -- the same ascent on the pose prior's latent z (from z = 0), decoded by the
  prior: poses stay near the prior's. This is the text-to-pose generator's objective solved per text
  by an optimiser instead of amortised by a network.

Both optimisers take ``objective``: ``"tpa"`` (default, cheap: TPA stands in for the pipeline) or
``"pipeline"``, the cosine through the original pipeline itself -- the torch renderer's differentiable
5 views and the teacher's image tower (``teacher.differentiable_pipeline``), as AvatarCLIP optimised
against CLIP through a renderer and as the paper ran these baselines (supplementary 2.1). Tables must say
which objective they used: the two are different baselines.

Text-to-motion, ``generate_motion(prompt, T) -> pose (T, 24, 3), trans (T, 3)``; ``generate_motions(texts,
T) -> [(pose, trans)]``:

- :class:`Interpolation` -- slerp between key poses (a ``prompts.PosePrompt``'s keys, or a text's Top5
  bank poses as AvatarCLIP does), holding the first and last.
- :class:`MatchingNearestWindow` -- match the text to a bank pose, then return the mocap window centred on
  the clip frame nearest to it.

Not reimplemented: AvatarCLIP's motion generation (its pose optimiser is ``Optimize(objective="pipeline")``)
and MotionCLIP (a pretrained motion auto-encoder aligned with CLIP on text-labelled
mocap, which the kit has no data for).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from ..errors import OohmgError
from ..motion_features import FPS
from ..rotations import (axis_angle_to_matrix, matrix_to_axis_angle, rotation_6d_to_axis_angle,
                        rotation_6d_to_matrix, slerp_matrix)
from ..skeleton import NUM_BODY_JOINTS, NUM_JOINTS, PELVIS_HEIGHT, forward_kinematics, full_pose
from ..teacher import unit_features


def _text_features(texts_or_features, encode_text) -> torch.Tensor:
    """``list[str]`` (through ``encode_text``) or ``(N, D)`` -> unit ``(N, D)``."""
    if isinstance(texts_or_features, (list, tuple, str)):
        f = encode_text(texts_or_features)  # a bare str is refused by the teacher with a clear message
    else:
        f = torch.as_tensor(texts_or_features, dtype=torch.float32)
    return unit_features(f, "text features")


# ============================================================================================== text-to-pose
class Matching:
    """Retrieval baseline: ``generate(texts) -> (N, 24, 3)``, the bank pose with the best teacher score.

    The bank's features are the teacher's original pipeline, computed once (``teacher.load_bank``), so a
    match costs one text encoding and one matrix product. ``match`` also returns the indices and scores.
    """

    def __init__(self, teacher=None, bank=None):
        if teacher is None:
            from ..teacher import load_teacher
            teacher = load_teacher("mini")
        if bank is None:
            from ..teacher import load_bank
            bank = load_bank()
        if bank.features.shape[1] != teacher.dim:
            raise OohmgError(f"the bank's features are {bank.features.shape[1]}-d but the teacher's "
                             f"{teacher.dim}-d: use the bank made with this teacher")
        self.teacher, self.bank = teacher, bank
        self.last_ms_per_pose = None

    def match(self, texts_or_features, k: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """``(N, k)`` bank indices and their ``(N, k)`` cosines, best first."""
        f = _text_features(texts_or_features, self.teacher.encode_text)
        s = f @ F.normalize(self.bank.features.float(), dim=-1).T
        top = s.topk(min(k, len(self.bank)), dim=-1)
        return top.indices, top.values

    def generate(self, texts_or_features) -> torch.Tensor:
        t0 = time.perf_counter()
        idx, _ = self.match(texts_or_features)
        out = self.bank.poses[idx[:, 0]].clone()
        self.last_ms_per_pose = 1000 * (time.perf_counter() - t0) / len(out)
        return out


@dataclass
class OptimResult:
    """What one optimisation did: ``steps`` taken, ``converged`` (stopped by the tolerance, not the step
    cap), wall time, the per-sample cosine with the text at the start and the end, the loss history."""
    steps: int
    converged: bool
    ms: float
    ms_per_pose: float
    start_cos: torch.Tensor
    final_cos: torch.Tensor
    losses: list = field(default_factory=list)


def optimise(params: torch.Tensor, loss_fn, steps: int, lr: float, tol: float, patience: int) -> tuple[int, bool, list]:
    """Adam on ``params`` until converged or ``steps`` is reached. ``loss_fn() -> (N,)`` per-sample losses
    (each sample's gradient is its own: the mean only scales them).

    Converged: the mean loss of the last ``patience`` steps differs from that of the ``patience`` steps
    before by less than ``tol``. Windows, not single steps: with a constant learning rate Adam keeps
    jittering around the optimum (by ~1e-3 here), so a step-to-step test may never pass while the
    windowed means have long stopped moving. Returns (steps taken, converged, mean losses)."""
    opt = torch.optim.Adam([params], lr=lr)
    losses = []
    for step in range(1, steps + 1):
        opt.zero_grad(set_to_none=True)
        loss = loss_fn().mean()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if step >= 2 * patience:
            recent = sum(losses[-patience:]) / patience
            before = sum(losses[-2 * patience:-patience]) / patience
            if abs(recent - before) < tol:
                return step, True, losses
    return steps, False, losses


OBJECTIVES = ("tpa", "pipeline")


class _TPAOptimizer:
    """Shared by :class:`Optimize` and :class:`VPoserOptimize`: text features from TPA's text encoder (the
    teacher's), a per-sample loss ``1 - cos(feature(pose), text) + regulariser``, Adam to convergence;
    the pose's feature is TPA's (``objective="tpa"``) or the differentiable original pipeline's
    (``"pipeline"``, through ``tpa.teacher``: a render and an image tower per step, ~100x slower)."""

    def __init__(self, tpa=None, steps: int = 1000, lr: float = 0.05, tol: float = 1e-4, patience: int = 10,
                 objective: str = "tpa"):
        if tpa is None:
            from ..tpa import load_tpa
            tpa = load_tpa()
        if steps < 1 or lr <= 0 or tol < 0 or patience < 1:
            raise OohmgError(f"need steps >= 1, lr > 0, tol >= 0, patience >= 1; got steps={steps}, lr={lr}, "
                             f"tol={tol}, patience={patience}")
        if objective not in OBJECTIVES:
            raise OohmgError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        self.tpa, self.steps, self.lr, self.tol, self.patience = tpa, steps, lr, tol, patience
        self.objective = objective
        self.last_run: OptimResult | None = None

    def _cos(self, body_matrots: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        if self.objective == "pipeline":
            from ..teacher import differentiable_pipeline
            eye = torch.eye(3, dtype=body_matrots.dtype, device=body_matrots.device)
            n = body_matrots.shape[0]
            full = torch.cat([eye.expand(n, 1, 3, 3), body_matrots, eye.expand(n, NUM_JOINTS - 1 - NUM_BODY_JOINTS,
                                                                               3, 3)], 1)  # root, hands at rest
            return (differentiable_pipeline(self.tpa.teacher, full) * f).sum(-1)
        return (self.tpa.encode_pose(body_matrots) * f).sum(-1)

    def _run(self, texts_or_features, init, to_matrots, regulariser, repeat: int = 1):
        """Optimise from ``init(N)``; ``repeat``: each text's feature ``repeat`` times (rows text-major within
        each repeat: ``N = repeat * texts``), one run per row."""
        f = _text_features(texts_or_features, self.tpa.encode_text)
        f = f.to(self.tpa.pose_encoder.inp.weight).repeat(repeat, 1)
        was = self.tpa.training
        self.tpa.eval()  # dropout off: the objective must be deterministic
        try:
            x = init(len(f)).requires_grad_()
            with torch.no_grad():
                start = self._cos(to_matrots(x), f)
            t0 = time.perf_counter()
            steps, conv, losses = optimise(
                x, lambda: 1 - self._cos(to_matrots(x), f) + regulariser(x), self.steps, self.lr, self.tol,
                self.patience)
            ms = 1000 * (time.perf_counter() - t0)
            with torch.no_grad():
                final = self._cos(to_matrots(x), f)
        finally:
            self.tpa.train(was)
        self.last_run = OptimResult(steps, conv, ms, ms / len(f), start.cpu(), final.cpu(), losses)
        return x.detach()


class Optimize(_TPAOptimizer):
    """Optimise the body pose itself against TPA (or the pipeline, ``objective``): ``generate(texts) -> (N, 24, 3)``.

    Parameters (``representation``): the 21 body joints' 6D rotations (``"6d"``, default: continuous,
    unlike axis-angle at pi) or their axis-angles (``"axis_angle"``), from the rest pose (identity).
    Loss per text: ``1 - cos(TPA(pose), f) + lambda_rest * mean((x - x_rest)^2)``: the small pull to rest
    is a sanity term of the kit (the paper gives none), so that joints TPA is blind to are not dragged
    anywhere by Adam's momentum; 0 turns it off. ``last_run`` records steps, time and cosines.
    """

    def __init__(self, tpa=None, steps: int = 1000, lr: float = 0.05, lambda_rest: float = 0.01, tol: float = 1e-4,
                 patience: int = 10, representation: str = "6d", objective: str = "tpa"):
        super().__init__(tpa, steps, lr, tol, patience, objective)
        if representation not in ("6d", "axis_angle"):
            raise OohmgError(f"representation must be '6d' or 'axis_angle', got {representation!r}")
        self.lambda_rest, self.representation = lambda_rest, representation

    def generate(self, texts_or_features) -> torch.Tensor:
        w = self.tpa.pose_encoder.inp.weight
        if self.representation == "6d":
            rest = torch.eye(3, device=w.device, dtype=w.dtype)[:2].reshape(6)
            to_matrots, back = rotation_6d_to_matrix, rotation_6d_to_axis_angle
        else:
            rest = torch.zeros(3, device=w.device, dtype=w.dtype)
            to_matrots, back = axis_angle_to_matrix, (lambda x: x)
        x = self._run(texts_or_features,
                      init=lambda n: rest.expand(n, NUM_BODY_JOINTS, len(rest)).clone(),
                      to_matrots=to_matrots,
                      regulariser=lambda x: self.lambda_rest * ((x - rest) ** 2).flatten(1).mean(1))
        return full_pose(back(x).float().cpu())


class VPoserOptimize(_TPAOptimizer):
    """Optimise the pose prior's latent against TPA or the pipeline (VPoser's own use: fit a latent, decode it):
    ``generate(texts) -> (N, 24, 3)``.

    From z = 0 (the prior's mean pose); loss per text ``1 - cos(TPA(decode(z)), f) + lambda_l2 * mean(z^2)``,
    the text-to-pose generator's latent penalty (the paper's lambda_L2 = 0.1, its Table 1).
    ``starts`` > 1 (the kit's option; the paper's baseline is one start): also from ``starts - 1`` latents
    drawn from N(0, I) (``seed``), keeping per text the run with the lowest final loss. One start finds the
    optimum nearest the mean pose; several find better ones (the README's "Several proposals").
    """

    def __init__(self, tpa=None, prior=None, steps: int = 1000, lr: float = 0.05, lambda_l2: float = 0.1,
                 tol: float = 1e-4, patience: int = 10, objective: str = "tpa", starts: int = 1, seed: int = 0):
        super().__init__(tpa, steps, lr, tol, patience, objective)
        if starts < 1:
            raise OohmgError(f"starts must be >= 1, got {starts}")
        if prior is None:
            from ..prior import load_prior
            prior = load_prior()
        self.prior, self.lambda_l2, self.starts, self.seed = prior, lambda_l2, starts, seed

    def generate(self, texts_or_features) -> torch.Tensor:
        was = self.prior.training
        self.prior.eval()
        dev = self.prior.mu.weight
        d = self.prior.config.latent_dim
        penalty = lambda z: self.lambda_l2 * (z ** 2).mean(1)  # noqa: E731  (per run; also picks the best start)

        def init(rows):  # the mean pose first (the single-start run), then draws from the prior
            z0 = torch.zeros(rows, d, dtype=dev.dtype)
            n = rows // self.starts
            z0[n:] = torch.randn(rows - n, d, generator=torch.Generator().manual_seed(self.seed))
            return z0.to(dev)
        try:
            z = self._run(texts_or_features, init=init, repeat=self.starts,
                          to_matrots=lambda z: self.prior.decode_matrot(z).to(self.tpa.pose_encoder.inp.weight),
                          regulariser=penalty)
            n = len(z) // self.starts
            if self.starts > 1:
                loss = (1 - self.last_run.final_cos).to(z) + penalty(z)
                z = z.view(self.starts, n, d)[loss.view(self.starts, n).argmin(0), torch.arange(n)]
            with torch.no_grad():
                return full_pose(self.prior.decode_axis_angle(z).float().cpu())
        finally:
            self.prior.train(was)


# ============================================================================================ text-to-motion
def _standing_trans(T: int) -> torch.Tensor:
    """``(T, 3)``: pelvis above the origin at the rest height (the pose baselines do not travel)."""
    t = torch.zeros(T, 3)
    t[:, 1] = PELVIS_HEIGHT
    return t


def interpolate_keys(keys: dict[int, torch.Tensor], T: int) -> torch.Tensor:
    """``{frame: (24, 3)}`` -> ``(T, 24, 3)``: every joint slerped between consecutive keys; before the first
    key and after the last the pose is held. The key frames hold their key poses exactly."""
    if not keys:
        raise OohmgError("interpolation needs at least one key pose")
    frames = sorted(keys)
    if frames[0] < 0 or frames[-1] >= T:
        raise OohmgError(f"key frames {frames} must lie in [0, {T})")
    R = axis_angle_to_matrix(torch.stack([torch.as_tensor(keys[f], dtype=torch.float32) for f in frames]))
    t = torch.arange(T, dtype=torch.float64)
    fr = torch.tensor(frames, dtype=torch.float64)
    i1 = torch.searchsorted(fr, t, right=True).clamp(1, max(1, len(frames) - 1))
    i0 = (i1 - 1).clamp(min=0)
    if len(frames) == 1:
        i1 = i0
    w = ((t - fr[i0]) / (fr[i1] - fr[i0]).clamp(min=1e-12)).clamp(0, 1).float()
    out = matrix_to_axis_angle(slerp_matrix(R[i0], R[i1], w[:, None, None].expand(-1, NUM_JOINTS, 1)))
    for f in frames:  # exactly the key, not its round trip through quaternions
        out[f] = torch.as_tensor(keys[f], dtype=torch.float32)
    return out


class _UsesMatching:
    """A motion baseline that picks its poses with ``Matching``, made when first needed (it loads the bank)."""
    _matching: "Matching | None" = None

    @property
    def matching(self) -> "Matching":
        if self._matching is None:
            self._matching = Matching()
        return self._matching


class Interpolation(_UsesMatching):
    """Slerp between key poses: ``generate_motion(prompt, T) -> pose (T, 24, 3), trans (T, 3)``.

    ``prompt``: a ``prompts.PosePrompt`` (its keys at their frames; its length is T); ``(K, 24, 3)``
    poses (spread over T by ``prompts.kp_frames``); or a text: its ``top`` best bank poses by teacher
    score (Top5, AvatarCLIP's use of the baseline, Sec. 2.1), best first, spread the same way.
    ``trans`` stands the pelvis still at the rest height: the baseline has no notion of travel.
    """

    def __init__(self, matching: Matching | None = None, top: int = 5):
        self._matching, self.top = matching, top

    def generate_motion(self, prompt, T: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        from ..prompts import kp_frames
        from ..prompts import PosePrompt

        if isinstance(prompt, PosePrompt):
            if T is not None and T != prompt.length:
                raise OohmgError(f"the prompt has {prompt.length} frames but T={T} was asked for")
            T = prompt.length
            keys = {f: k.pose for f, k in prompt.keys.items()}
        else:
            T = 60 if T is None else int(T)
            if isinstance(prompt, str):
                idx, _ = self.matching.match([prompt], k=self.top)
                poses = self.matching.bank.poses[idx[0]]
            else:
                poses = torch.as_tensor(prompt, dtype=torch.float32)
                if poses.dim() != 3 or poses.shape[1:] != (NUM_JOINTS, 3):
                    raise OohmgError(f"prompt must be a PosePrompt, a text or (K, 24, 3) poses, got "
                                     f"{tuple(poses.shape)}")
            keys = dict(zip(kp_frames(len(poses), T), poses))
        return interpolate_keys(keys, T), _standing_trans(T)

    def generate_motions(self, texts: list[str], T: int = 60) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [self.generate_motion(t, T) for t in texts]


class MatchingNearestWindow(_UsesMatching):
    """Retrieve a whole motion: ``generate_motion(text, T) -> pose (T, 24, 3), trans (T, 3)``.

    The text is matched to its bank pose (:class:`Matching`); every frame of the mocap clips (the shipped
    ones and their mirrors, resampled to ``fps``) is compared with it by root-relative joint positions;
    the T-frame window of the clip that holds the nearest frame, centred on that frame (shifted to stay
    inside the clip; a clip shorter than T holds its last frame), is returned, moved so that its pelvis
    starts above the origin. ``last_match`` records the clip, the frame and the distance (metres).
    """

    def __init__(self, matching: Matching | None = None, clips=None, fps: float = FPS):
        from .. import data

        self._matching = matching
        clips = data.load_clips() if clips is None else list(clips)
        clips = clips + [data.mirror_clip(c) for c in clips if not c.name.endswith("_mirror")]
        self.clips = [data.resample(c, fps) for c in clips]
        self.fps = fps
        frames = torch.cat([c.pose for c in self.clips]).clone()
        frames[:, 0] = 0
        self._joints = forward_kinematics(frames)
        self._owner = torch.cat([torch.full((len(c),), i) for i, c in enumerate(self.clips)])
        self._frame = torch.cat([torch.arange(len(c)) for c in self.clips])
        self.last_match = None

    def window_around(self, pose: torch.Tensor, T: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The T-frame mocap window centred on the clip frame nearest to ``pose (24, 3)``."""
        p = torch.as_tensor(pose, dtype=torch.float32).clone()
        p[0] = 0
        d = (self._joints - forward_kinematics(p[None])).norm(dim=-1).mean(-1)
        j = int(d.argmin())
        clip, t = self.clips[int(self._owner[j])], int(self._frame[j])
        start = max(0, min(t - T // 2, len(clip) - T))
        idx = (start + torch.arange(T)).clamp(max=len(clip) - 1)
        self.last_match = {"clip": clip.name, "frame": t, "start": start, "distance_m": float(d[j])}
        trans = clip.trans[idx].clone()
        trans[:, [0, 2]] -= trans[0, [0, 2]].clone()
        return clip.pose[idx].clone(), trans

    def generate_motion(self, text: str, T: int = 60) -> tuple[torch.Tensor, torch.Tensor]:
        if isinstance(text, (list, tuple)) and len(text) == 1:
            text = text[0]
        if not isinstance(text, str):
            raise OohmgError(f"MatchingNearestWindow takes one text, got {type(text).__name__}")
        if int(T) < 1:
            raise OohmgError(f"T must be >= 1, got {T}")
        return self.window_around(self.matching.generate([text])[0], int(T))

    def generate_motions(self, texts: list[str], T: int = 60) -> list[tuple[torch.Tensor, torch.Tensor]]:
        poses = self.matching.generate(list(texts))
        return [self.window_around(p, int(T)) for p in poses]
