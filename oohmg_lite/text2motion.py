"""Text to motion, end to end: text -> pose -> pose prompt -> the pretrained motion model (supplementary Sec. 2.2).

    "Given a text, our text-to-pose generator synthesizes the text-consistent pose and places it in the
    middle of a sequence of masks to form the prompt. However, we found that in this manner, the motion
    generator usually generates a motion filled with similar poses. [...] we can use descriptions to
    specify the fore-pose, middle pose, and post-pose to construct a motion prompt. In our experiments, we
    found that adding an initial pose (which latent poses of VPoser is a zero vector) to the prompt can
    significantly improve the variation of the generated motions." -- supplementary, Sec. 2.2

The pieces live in their own modules: ``text2pose`` turns texts into poses, ``prompts`` builds the
``PosePrompt``, ``motion.MaskedMotionModel`` fills it in. This module is the glue, and what the CLI and
the notebooks call:

- :func:`generate_motion` -- a ``PosePrompt`` -> :class:`Motion`, latent 0 ("During inference, the values
  of the latent code are set as 0", Sec. 1).
- :func:`text_to_motion` -- the paper's recipe: the text's pose in the middle, the initial pose at frame 0.
- :func:`keys_to_motion` -- ``[(frame, text or pose), ...]``, e.g. the CLI's repeated ``--key FRAME:TEXT``.
- :func:`generate_motions` -- texts -> ``[(pose, trans)]``, the interface of ``baselines`` and
  ``metrics.motion_metrics_table``, batched through the motion model.
- :func:`pose_variety` -- how different a motion's frames are from each other: the number behind "a
  motion filled with similar poses".

**Any length** (up to ``MAX_SECONDS``; a deviation: the paper's motions fit the model's window). Past one
window (60 frames, 3 s at 20 fps) a motion is completed window by window (``motion.complete_long``), each
window conditioned on the frames already made; keys may sit anywhere on the timeline, and
:func:`text_prompts` repeats a text's pose in the middle of every 3-s stretch.

**Root orientation.** A key frame always gives the motion model its 21 body joints. It also gives the
root orientation (the pelvis's tilt; heading is not part of the representation) only when the key says
so (``prompts.Key.use_root``): poses a user passes do, generated poses (texts, the initial pose) do not,
because the text-to-pose generator and the prior produce a body with the root at identity, and keeping
that identity would stand every text upright (a "lying down" text would stay standing). One function
holds the rule, for prompts and for ``MaskedMotionModel.complete_poses`` alike: ``motion_features.keys_to_features``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch

from .errors import OohmgError
from .feet import clean_feet
from .motion import complete_long
from .motion_features import FPS, VEL, YAW_VEL, feature_joints, from_features, keys_to_features
from .prompts import Key, PosePrompt, PosesOfTexts, from_keys, kp_frames, with_initial_pose, with_root_path
from .skeleton import FEET, check_poses, forward_kinematics, root_relative_joints
from .texts import check_texts

MAX_SECONDS = 60.0  # longest motion; past one window (3 s) it is made window by window (motion.complete_long)


@dataclass
class Motion:
    """A generated motion. pose: ``(T, 24, 3)`` axis-angle (hands at rest); trans: ``(T, 3)`` pelvis
    position in metres (starting above the origin, heading +z); fps; prompt: the ``PosePrompt`` it was
    completed from. Works where a ``data.Clip`` does (``widgets.MotionPlayer``, ``viz.animate_gif``), and
    ``pose, trans = motion`` unpacks it."""

    pose: torch.Tensor
    trans: torch.Tensor
    fps: float
    prompt: PosePrompt | None = None

    def __len__(self) -> int:
        return self.pose.shape[0]

    def __iter__(self):
        return iter((self.pose, self.trans))

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (len(self) - 1) / self.fps

    def joints(self) -> torch.Tensor:
        """``(T, 24, 3)`` world joint positions (metres, y up) by forward kinematics."""
        return forward_kinematics(self.pose, self.trans)

    def save(self, path) -> Path:
        """Write the motion as ``.bvh`` or ``.glb`` (chosen by the suffix; see ``export``)."""
        from . import export
        p = Path(path)
        writers = {".bvh": export.write_bvh, ".glb": export.write_glb}
        if p.suffix.lower() not in writers:
            raise OohmgError(f"cannot write {p.name}: the suffix must be .bvh or .glb")
        return writers[p.suffix.lower()](p, self.pose, self.trans, fps=self.fps)


# -------------------------------------------------------------------------------------------- defaults
def _model(model):
    if model is None:
        from .motion import load_motion_model
        return load_motion_model()
    return model


def _generator(generator) -> PosesOfTexts:
    if generator is None:
        from .text2pose import load_text2pose
        return load_text2pose().generate
    if not callable(generator):
        raise OohmgError(f"generator must be a callable list[str] -> (N, 24, 3), got {type(generator).__name__}")
    return generator


def max_frames(fps: float = FPS) -> int:
    """The most frames a motion may have at ``fps``: ``MAX_SECONDS`` from the first frame to the last."""
    return int(round(MAX_SECONDS * float(fps))) + 1


def _check_length(T, model) -> int:
    if isinstance(T, bool) or not isinstance(T, int):
        raise OohmgError(f"T (the number of frames) must be an integer, got {T!r}")
    hi = max_frames(model.config.fps)
    if not 2 <= T <= hi:
        raise OohmgError(f"T must be in [2, {hi}] (at most {MAX_SECONDS:g} s at {model.config.fps:g} fps), got {T}")
    return T


def _check_fps(fps, model) -> float:
    mf = float(model.config.fps)
    try:
        ok = abs(float(fps) - mf) < 1e-6
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise OohmgError(f"the motion model generates at {mf:g} fps, got fps={fps!r}; "
                         f"resample the result instead (data.resample)")
    return mf


def _check_texts(texts) -> tuple[list[str], bool]:
    """A text or a list of texts -> (list, whether one text was given), by the kit's rules (``texts``)."""
    single = isinstance(texts, str)
    return check_texts([texts] if single else texts), single


# ----------------------------------------------------------------------------------------- the glue
def prompt_features(prompt: PosePrompt, fps: float = FPS) -> tuple[torch.Tensor, torch.Tensor]:
    """The motion model's input for a prompt: ``known (T, 136)`` features and ``mask (T, 136)`` bool.

    At each key frame the 21 body joints are known, and the root orientation where ``Key.use_root``
    (see the module's note); root height and velocities are never known (a pose has none):
    ``motion_features.keys_to_features``, the rule of ``MaskedMotionModel.complete_poses`` too.
    """
    if not isinstance(prompt, PosePrompt):
        raise OohmgError(f"expected a PosePrompt, got {type(prompt).__name__}")
    if not prompt.keys:
        raise OohmgError("the prompt has no key poses: nothing to complete")
    known, mask = keys_to_features({t: k.pose for t, k in prompt.keys.items()}, prompt.length,
                                   {t: k.use_root for t, k in prompt.keys.items()}, fps)
    if prompt.root_velocity is not None:  # the root path (prompts.with_root_path): given at every frame
        known[:, VEL.start:YAW_VEL + 1] = prompt.root_velocity
        mask[:, VEL.start:YAW_VEL + 1] = True
    return known, mask


@torch.no_grad()
def _complete(model, known: torch.Tensor, mask: torch.Tensor, latent: torch.Tensor | None) -> torch.Tensor:
    """``(N, T, 136)`` known features and mask -> ``(N, T, 136)``; latent None: 0, the paper's inference.
    Longer than one window: ``motion.complete_long``, each window conditioned on the frames already made."""
    if known.shape[1] > model.config.window:
        return complete_long(model, known, mask, latent)
    if latent is None:
        return model.complete(known, mask)
    was = model.training
    model.eval()
    try:
        x = model.normalise(known.to(model.feat_mean))
        return model.denormalise(model.generate(latent.to(x), x, mask.to(x.device)))
    finally:
        model.train(was)


def _latents(n: int, model, seed: int | None) -> torch.Tensor | None:
    """None (latent 0) without a seed; with one, ``(n, latent_dim)`` draws from N(0, I) (the prior the
    encoder's KL term pulls towards): other motions for the same prompt, reproducibly."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise OohmgError(f"seed must be an integer or None, got {seed!r}")
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, model.config.latent_dim, generator=g)


def plant_feet(feats: torch.Tensor, path: torch.Tensor, fps: float = FPS) -> torch.Tensor:
    """``(T, 136)`` features and the prompt's root path ``(T, 3)`` (``PosePrompt.root_velocity``) ->
    features whose root, where the path moves, is carried by the planted foot, as in walking, instead of
    gliding at the path's speed while the feet slide. The planted foot is the one that moves backwards
    along the path (relative to the pelvis, as a supporting foot does while the body passes over it); the
    pelvis's horizontal velocity there becomes minus that foot's (the ball of the foot, in the body's
    heading frame, the turn between the two frames included). Turning and the still frames are left as
    they are."""
    moving = path[:, :2].norm(dim=-1) > 0
    if not bool(moving.any()):
        return feats
    feet = feature_joints(feats, fps, trajectory=False)[:, list(FEET)]  # pelvis over the origin, heading 0
    a, b = feet[:-1], feet[1:]
    # the next frame's feet in this frame's heading (the body turns by the yaw velocity in between)
    psi = feats[:-1, YAW_VEL, None] / fps
    c, s = torch.cos(psi), torch.sin(psi)
    bx, bz = c * b[..., 0] + s * b[..., 2], -s * b[..., 0] + c * b[..., 2]
    step = torch.stack([bx - a[..., 0], bz - a[..., 2]], -1)          # (T - 1, 2 feet, 2)
    way = path[:-1, :2] / path[:-1, :2].norm(dim=-1, keepdim=True).clamp_min(1e-9)
    planted = (step * way[:, None]).sum(-1).argmin(-1)                 # the foot going backwards most
    v = -step[torch.arange(len(step)), planted]
    v = torch.cat([v, v[-1:]]) * fps
    out = feats.clone()
    out[moving, VEL] = v[moving].to(out.dtype)
    return out


def generate_motions_from_prompts(prompts: Sequence[PosePrompt], model=None, seed: int | None = None,
                                  fix_feet: bool = True) -> list[Motion]:
    """Complete several prompts in one pass of the motion model (prompts of one length are batched).
    fix_feet: see :func:`generate_motion`."""
    model = _model(model)
    prompts = list(prompts)
    if not prompts:
        raise OohmgError("no prompts given")
    fps = float(model.config.fps)
    for p in prompts:
        if not isinstance(p, PosePrompt):
            raise OohmgError(f"expected PosePrompts, got {type(p).__name__}")
        _check_length(p.length, model)
    out: list[Motion | None] = [None] * len(prompts)
    z_all = _latents(len(prompts), model, seed)
    for T in sorted({p.length for p in prompts}):
        idx = [i for i, p in enumerate(prompts) if p.length == T]
        feats = [prompt_features(prompts[i], fps) for i in idx]
        known = torch.stack([k for k, _ in feats])
        mask = torch.stack([m for _, m in feats])
        z = None if z_all is None else z_all[idx]
        feats = _complete(model, known, mask, z).cpu()
        for j, i in enumerate(idx):
            if prompts[i].root_velocity is not None:
                feats[j] = plant_feet(feats[j], prompts[i].root_velocity, fps)
        pose, trans = from_features(feats, fps)
        for j, i in enumerate(idx):
            p, t = pose[j], trans[j]
            if fix_feet and prompts[i].root_velocity is not None:  # feet on the floor, kept still there
                p, t = clean_feet(p, t, keys=sorted(prompts[i].keys))
            out[i] = Motion(p, t, fps, prompts[i])
    return out


def generate_motion(prompt: PosePrompt, model=None, seed: int | None = None, fix_feet: bool = True) -> Motion:
    """Complete one ``PosePrompt`` (up to ``max_frames()``; past one window, window by window) -> :class:`Motion`.

    model: a ``motion.MaskedMotionModel`` (default ``load_motion_model()``). seed: None (default) uses
    latent 0, the paper's inference, so the same prompt always gives the same motion; an integer draws the
    latent from N(0, I) with that seed instead (a reproducible variation the paper does not use).
    fix_feet: where the prompt has a root path, lift the body onto the floor and keep a foot that is on
    it from sliding (``feet.clean_feet``, an addition of the kit); False: the model's own height and legs.
    """
    if not isinstance(prompt, PosePrompt):
        raise OohmgError(f"generate_motion takes a PosePrompt (see prompts.pose_prompt), got {type(prompt).__name__}")
    return generate_motions_from_prompts([prompt], model, seed, fix_feet)[0]


def text_prompts(texts: Sequence[str], T: int = 60, initial_pose: bool = True,
                 generator: PosesOfTexts | None = None, fps: float = FPS, window: int = 60,
                 root_path: bool = True) -> list[PosePrompt]:
    """The paper's prompt for each text: its generated pose at frame ``T // 2`` (``prompts.pose_prompt``)
    and, with ``initial_pose``, the prior's zero-latent pose at frame 0 (``prompts.with_initial_pose``).
    The generator is called once for all texts.

    Longer than a window (``window``, 60 frames = 3 s; a deviation, the paper's motions fit one): the
    pose goes in the middle of every window-long stretch (frames 30, 90, 150, ...), so that each 3 s
    of the motion is the paper's prompt and the text holds all along.

    root_path: give the motion model the root path of the keys (``prompts.with_root_path``: a held pose
    stays in place, a step walks); False: the model predicts the root's motion itself, the paper's way."""
    texts, _ = _check_texts(texts)
    poses = _generator(generator)(texts)
    if not isinstance(poses, torch.Tensor) or poses.dim() != 3 or poses.shape[0] != len(texts):
        raise OohmgError(f"the generator must return ({len(texts)}, 24, 3) poses, got "
                         f"{tuple(poses.shape) if isinstance(poses, torch.Tensor) else type(poses).__name__}")
    init = None
    if initial_pose:
        from .prior import load_prior
        init = load_prior().initial_pose()
    frames = [T // 2] if T <= window else list(range(window // 2, T, window))
    out = []
    for text, pose in zip(texts, poses):
        p = PosePrompt(T, {f: Key(pose, "text", text) for f in frames}, fps)
        p = with_initial_pose(p, init) if initial_pose else p
        out.append(with_root_path(p) if root_path else p)
    return out


def text_to_motion(texts, T: int = 60, fps: float = FPS, initial_pose: bool = True,
                   generator: PosesOfTexts | None = None, model=None, seed: int | None = None,
                   root_path: bool = True, fix_feet: bool = True):
    """Text(s) -> :class:`Motion` (a list of them for a list of texts), the paper's way (Sec. 2.2).

    T: frames, in ``[2, max_frames()]`` (60 = 3 s at 20 fps; up to ``MAX_SECONDS``, window by window);
    fps: must be the model's (20);
    initial_pose: add the initial pose at frame 0 (default, the paper's choice; Table 3);
    generator: ``list[str] -> (N, 24, 3)`` (default ``load_text2pose().generate``); model: the motion
    model (default ``load_motion_model()``); seed: see :func:`generate_motion`; root_path: see
    :func:`text_prompts` (on by default: held poses stay in place, steps walk); fix_feet: see
    :func:`generate_motion`.
    """
    texts, single = _check_texts(texts)
    model = _model(model)
    T = _check_length(T, model)
    fps = _check_fps(fps, model)
    prompts = text_prompts(texts, T, initial_pose, generator, fps, model.config.window, root_path)
    motions = generate_motions_from_prompts(prompts, model, seed, fix_feet)
    return motions[0] if single else motions


def keys_to_motion(keys: Sequence[tuple[int, object]], T: int = 60, fps: float = FPS, initial_pose: bool = True,
                   generator: PosesOfTexts | None = None, model=None, seed: int | None = None,
                   root_path: bool = True, fix_feet: bool = True) -> Motion:
    """``[(frame, text or (24, 3) / (21, 3) pose), ...]`` -> :class:`Motion`.

    Texts go through ``generator`` (loaded only when a key is a text). With ``initial_pose`` the initial
    pose goes to frame 0 unless a key is already there: then the user's key is the start. root_path: see
    :func:`text_prompts`; fix_feet: see :func:`generate_motion`.
    """
    model = _model(model)
    T = _check_length(T, model)
    fps = _check_fps(fps, model)
    keys = list(keys)
    for item in keys:
        if not (isinstance(item, (tuple, list)) and len(item) == 2):
            raise OohmgError(f"each key must be a (frame, text or pose) pair, got {item!r}")
    key_texts = [x for _, x in keys if isinstance(x, str)]
    gen = None
    if key_texts:  # checked before the generator is loaded, so that a bad text fails at once
        check_texts(key_texts)
        gen = _generator(generator)
    prompt = from_keys(keys, T, gen, fps)
    if initial_pose and 0 not in prompt.keys:
        prompt = with_initial_pose(prompt)
    if root_path:
        prompt = with_root_path(prompt)
    return generate_motion(prompt, model, seed, fix_feet)


def generate_motions(texts: list[str], T: int = 60, initial_pose: bool = True,
                     generator: PosesOfTexts | None = None, model=None) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """``[(pose (T, 24, 3), trans (T, 3))]``, one per text: the baselines' interface, for
    ``metrics.motion_metrics_table``."""
    return [(m.pose, m.trans) for m in text_to_motion(list(texts), T, initial_pose=initial_pose,
                                                      generator=generator, model=model)]


def complete_kp(condition_poses: torch.Tensor, T: int = 60, initial_pose: bool = False, model=None) -> Motion:
    """The KP protocol (Sec. 2.6) for the motion model: ``(K, 24, 3)`` condition poses placed at
    ``prompts.kp_frames(K, T)`` as body-only keys (cluster poses have no meaningful root), completed.
    ``initial_pose`` off by default: KP asks whether the given poses are kept, not what else is added."""
    c = check_poses(condition_poses, "condition poses", lead="K").float()
    model = _model(model)
    keys = {f: Key(p, "given", use_root=False) for f, p in zip(kp_frames(len(c), T), c)}
    prompt = PosePrompt(_check_length(T, model), keys, float(model.config.fps))
    if initial_pose and 0 not in prompt.keys:
        prompt = with_initial_pose(prompt)
    return generate_motion(prompt, model)


# ------------------------------------------------------------------------------------------ diagnosis
def pose_variety(motion) -> float:
    """Mean distance (metres per joint) between the body poses of every pair of frames: 0 for a motion
    that holds one pose, larger the more the body changes. Root-relative joints (where the body stands and
    faces does not count), as ``metrics.kp`` measures. motion: a :class:`Motion`, ``(pose, trans)`` or a
    ``(T, 24, 3)`` pose."""
    pose = motion.pose if isinstance(motion, Motion) else motion[0] if isinstance(motion, (tuple, list)) else motion
    if not isinstance(pose, torch.Tensor) or pose.dim() != 3 or pose.shape[1:] != (24, 3) or len(pose) < 2:
        raise OohmgError("pose_variety needs a motion of at least 2 frames, (T, 24, 3)")
    j = root_relative_joints(pose.float())
    d = (j[:, None] - j[None]).norm(dim=-1).mean(-1)
    T = len(pose)
    return float(d.sum() / (T * (T - 1)))
