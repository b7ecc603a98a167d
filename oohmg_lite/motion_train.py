"""Training and evaluating the pretrained motion model and the motion VAE (supplementary Sec. 1, 2.6).

The model is ``motion``, a frame of motion ``motion_features``; this module is how the model learns and
how well it does, top to bottom:

- data: ``motion_sequences`` (every clip and its mirror at several speeds, as feature sequences, the
  held-out clips apart; ``amass_clips``: a user's AMASS files besides the shipped clips) and
  ``make_batch_fn`` (random crops and key-frame masks: Sec. 1's "randomly masks motion");
- ``motion_loss``: the reconstruction error of every real frame plus λ_KL times the KL divergence;
- evaluation: ``evaluate_completion`` / ``evaluate_gaps`` (completion from key frames, against
  ``lerp_feature_keys``, the Interpolation baseline), ``mean_acceleration`` (jitter), ``evaluate_vae``;
- ``train_motion``: either model with ``train.fit`` (CLI: ``python -m oohmg_lite train motion`` and
  ``train motion-vae``). What the masks reveal and why is told in ``motion``'s docstring.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import replace
from pathlib import Path

import torch
from torch import nn

from . import data, train
from .assets import register_asset
from .errors import OohmgError
from .motion import LICENCE, MADE_BY, VAE_MADE_BY, MaskedMotionModel, MotionConfig, MotionVAE
from .motion_features import (FPS, NUM_FEATURES, ROOT, VEL, YAW_VEL, body_error, feature_joints,
                              frame_mask_to_features, lerp_feature_keys, to_features)
from .rotations import rotation_6d_to_matrix
from .skeleton import BODY_SLICE, JOINT_INDEX, forward_kinematics


# ----------------------------------------------------------------------------------------------- data
def motion_sequences(config: MotionConfig, clips=None) -> dict[str, list[torch.Tensor]]:
    """Feature sequences for training and validation: ``{"train": [(T_i, 136)], "val": [...], "names":
    [...], "val_names": [...]}``.

    Every clip and its mirror (``data.mirror_clip``; with ``config.reverse`` each also played backwards,
    ``data.reverse_clip``) at each speed of ``config.speeds`` (resampled with ``data.resample``, then read
    at ``config.fps``). Validation:

    - ``config.val_clips`` names whole clips to hold out: they and their mirrors are left out of training
      (a mirror is the same motion: keeping it would leak), and validation gets them at speed 1 in
      windows of up to ``window`` frames (stride half a window, the last one flush with the end).
    - otherwise each sequence is split in time, its last ``val_fraction`` held out (segments of 7-30
      frames, where interpolating the keys is nearly exact: a weak test of generalisation).
    """
    clips = data.load_clips() if clips is None else list(clips)
    held = set(config.val_clips)
    missing = held - {c.name for c in clips}
    if missing:
        raise OohmgError(f"val_clips {sorted(missing)} are not among the clips {[c.name for c in clips]}")
    out = {"train": [], "val": [], "names": [], "val_names": []}
    W = config.window
    for c in clips:
        for cc in (c, data.mirror_clip(c)):
            if c.name in held:
                r = data.resample(cc, config.fps)
                f = to_features(r.pose, r.trans, config.fps)
                starts = sorted(set(range(0, max(1, len(f) - W), W // 2)) | {max(0, len(f) - W)})
                out["val"] += [f[a:a + W] for a in starts]
                out["val_names"] += [f"{cc.name}[{a}:{a + W}]" for a in starts]
                continue
            ways = (cc, data.reverse_clip(cc)) if config.reverse else (cc,)  # (reverse: notebook 04's row R)
            for v, s in itertools.product(ways, config.speeds):
                r = data.resample(v, config.fps / s)
                f = to_features(r.pose, r.trans, config.fps)
                cut = len(f) if held else max(2, int(round(len(f) * (1 - config.val_fraction))))
                out["train"].append(_looped(f[:cut], config.loop_frames))
                out["names"].append(f"{v.name}@{s}")
                if not held:
                    out["val"].append(f[cut:])
                    out["val_names"].append(f"{v.name}@{s}[{cut}:]")
    return out


def amass_clips(paths, config: MotionConfig) -> tuple[list[data.Clip], dict]:
    """The AMASS clips under ``paths`` (``data.load_amass_dir``) to train on besides the shipped ones, and
    what the weights' metadata records of them: the paths as given, the clips' count, frames and seconds
    at ``config.fps``. A clip shorter than ``config.min_len`` frames at that rate (the shortest crop
    ``make_batch_fn`` draws) is skipped and named under ``skipped``; none left is an ``OohmgError``."""
    paths = [str(p) for p in paths]
    clips, skipped = [], []
    for c in data.load_amass_dir(paths):
        (clips if data.resampled_length(c, config.fps) >= config.min_len else skipped).append(c)
    if not clips:
        raise OohmgError(f"no AMASS clip under {', '.join(paths)} lasts {config.min_len} frames at "
                         f"{config.fps:g} fps (the shortest training crop)")
    n = sum(data.resampled_length(c, config.fps) for c in clips)
    return clips, {"paths": paths, "clips": len(clips), "frames": n, "seconds": round(n / config.fps, 1),
                   "fps": config.fps, "skipped": [c.name for c in skipped]}


CYCLE_M = 0.08         # a clip whose last frame's body is this close to its first (mean per joint) is a cycle
HOLD_FOOT_M = 0.05     # a frame can be held still if its lowest joint is this close to the floor ...
HOLD_SPEED_M_S = 0.5   # ... and its root moves slower than this


def _looped(f: torch.Tensor, frames: int) -> torch.Tensor:
    """A cyclic clip (last body within ``CYCLE_M`` of the first; DeepMimic loops them: walk, run, dances,
    ...) repeated until it has at least ``frames`` frames; other clips as they are. The features hold no
    heading or position, only velocities, so the cycles join where the body does: the last frame of one
    cycle is the first of the next. Long walks for the motion model, from a 1.3-s walk cycle."""
    if frames <= len(f) or float(body_error(f[:1], f[-1:])) > CYCLE_M:
        return f
    reps = -(-(frames - 1) // (len(f) - 1))
    return torch.cat([f[:-1]] * reps + [f[-1:]])


def _holdable(s: torch.Tensor) -> torch.Tensor:
    """``(T,)`` bool: frames a person could hold still -- standing on the floor (lowest joint within
    ``HOLD_FOOT_M`` of it) and slow (root under ``HOLD_SPEED_M_S``), not mid-air or mid-stride."""
    low = feature_joints(s, trajectory=False)[..., 1].amin(-1)
    return (low < HOLD_FOOT_M) & (s[:, VEL].norm(dim=-1) < HOLD_SPEED_M_S)


def _hold(x: torch.Tensor, L: int, still: torch.Tensor, gen: torch.Generator) -> bool:
    """Make the crop ``x[:L]`` come to rest on one of its ``still`` frames (or, half the time, start from
    rest there): the frames after (before) it repeat its body, height and tilt with zero root velocity.
    The kit's mocap has no clip that holds still (notebook 04): this is how the model sees a held pose."""
    idx = still[:L].nonzero().flatten()
    if len(idx) == 0:
        return False
    h = int(idx[int(torch.randint(len(idx), (1,), generator=gen))])
    span = slice(h, L) if torch.rand(1, generator=gen) < 0.5 else slice(0, h + 1)
    x[span] = x[h]
    x[span, VEL.start:YAW_VEL + 1] = 0
    return True


def _channels(names) -> torch.Tensor:
    """The body block's feature channels (6 per joint, ``motion_features.BODY``) of the named joints."""
    first = [6 * (JOINT_INDEX[n] - BODY_SLICE.start) for n in names]
    return torch.cat([torch.arange(c, c + 6) for c in first])


# Body parts that ``_mix_parts`` takes from other crops: each arm from the collar to the wrist, and the
# spine with the neck and head. The legs stay, with the root channels they move.
PARTS = {f"{side} arm": _channels([f"{side}_{j}" for j in ("collar", "shoulder", "elbow", "wrist")])
         for side in ("left", "right")}
PARTS["torso"] = _channels(["spine1", "spine2", "spine3", "neck", "head"])


def _mix_parts(x: torch.Tensor, seqs: list[torch.Tensor], weights: torch.Tensor, L: int, p: float,
               gen: torch.Generator) -> None:
    """Give the crop ``x[:L]``, each with probability ``p``, the left arm, right arm and torso of an
    ``L``-frame crop of another sequence (one drawn per part; a part stays when the one drawn is shorter):
    the arms of a punch on the legs of a walk. Fifteen clips show few combinations of what the body's parts
    do; a completion learnt from them should not hang on one (notebook 04, section 7)."""
    for cols in PARTS.values():
        if float(torch.rand(1, generator=gen)) >= p:
            continue
        other = seqs[int(torch.multinomial(weights, 1, generator=gen))]
        if len(other) < L:
            continue
        a = int(torch.randint(0, len(other) - L + 1, (1,), generator=gen))
        x[:L, cols] = other[a:a + L, cols]


def make_batch_fn(seqs: list[torch.Tensor], config: MotionConfig):
    """``batch_fn(step, B, generator) -> {"x", "pad", "known", "zero_latent"}`` for ``train.fit``: random
    crops of 16..60 frames (padded to ``window``), and random key-frame masks."""
    W = config.window
    lens = torch.tensor([len(s) for s in seqs])
    weights = lens.float()
    # R[1, 1] of the heading-free root: cos of the pelvis's tilt from upright
    upright = [rotation_6d_to_matrix(s[:, ROOT])[:, 1, 1] > math.cos(math.pi / 4) for s in seqs]
    still = [_holdable(s) for s in seqs] if config.p_hold > 0 else None

    def batch_fn(step: int, B: int, gen: torch.Generator) -> dict:
        x = torch.zeros(B, W, NUM_FEATURES)
        pad = torch.ones(B, W, dtype=torch.bool)
        frames = torch.zeros(B, W, dtype=torch.bool)
        root = torch.rand(B, generator=gen) < config.p_root
        track = torch.zeros(B, dtype=torch.bool)
        idx = torch.multinomial(weights, B, replacement=True, generator=gen)
        for b in range(B):
            s = seqs[int(idx[b])]
            hi = min(W, len(s))
            lo = min(config.min_len, hi)
            L = hi if torch.rand(1, generator=gen) < 0.5 else int(torch.randint(lo, hi + 1, (1,), generator=gen))
            start = int(torch.randint(0, len(s) - L + 1, (1,), generator=gen))
            x[b, :L] = s[start:start + L]
            if config.p_mix > 0:
                _mix_parts(x[b], seqs, weights, L, config.p_mix, gen)
            pad[b, :L] = False
            if still is not None and torch.rand(1, generator=gen) < config.p_hold:
                # a held sample always gives its root path: velocity 0 is what says "stay"
                track[b] = _hold(x[b], L, still[int(idx[b])][start:start + L], gen)
            if torch.rand(1, generator=gen) < config.p_dense:
                # dense keys too, so that the residual to the interpolation shrinks as the keys close in
                g = int(torch.randint(2, config.max_dense_gap + 1, (1,), generator=gen))
                keys = torch.arange(int(torch.randint(0, g, (1,), generator=gen)) % L, L, g)
            else:
                k = int(torch.randint(1, config.max_keys + 1, (1,), generator=gen))
                keys = torch.randperm(L, generator=gen)[:k]
            frames[b, keys] = True
            if torch.rand(1, generator=gen) < config.p_first:
                frames[b, 0] = True
            # Body-only keys (every text-generated pose) should read as upright unless the body says
            # otherwise: a tilted root is revealed more often, so a hidden one mostly means upright.
            if not bool(upright[int(idx[b])][start:start + L][frames[b, :L]].all()):
                root[b] = torch.rand(1, generator=gen) < config.p_root_tilted
        known = frame_mask_to_features(frames, root=False)
        known[..., ROOT] = frames[..., None] & root[:, None, None]
        if config.p_vel > 0:  # drawn only when used, so the batches of older configs stay the same
            vel = torch.rand(B, generator=gen) < config.p_vel
            known[..., VEL.start:YAW_VEL + 1] = frames[..., None] & vel[:, None, None]
        if config.p_vel_track > 0:
            track |= torch.rand(B, generator=gen) < config.p_vel_track
            known[..., VEL.start:YAW_VEL + 1] |= (track[:, None] & ~pad)[..., None]
        zero = torch.rand(B, generator=gen) < config.p_zero_latent
        # Trim to the longest crop: the padding past it would only cost attention time.
        n = int((~pad).sum(1).max())
        return {"x": x[:, :n], "pad": pad[:, :n], "known": known[:, :n], "zero_latent": zero}

    return batch_fn


def motion_loss(model: nn.Module, batch: dict, lambda_kl: float, key_weight: float = 1.0,
                lambda_vel: float = 0.0, input_noise: float = 0.0,
                lambda_residual: float = 0.0, lambda_pos: float = 0.0) -> tuple[torch.Tensor, dict]:
    """Weighted MSE over the real frames (normalised units; key frames count ``key_weight`` times, so
    that the motion passes through its prompt) + ``lambda_vel`` * MSE of the frame-to-frame differences
    (a jittery motion can sit close to every frame and still move wrongly between them) + ``lambda_kl``
    * KL(q(z|x) || N(0, I)) + ``lambda_residual`` * the body's mean squared residual + ``lambda_pos`` * the
    body's mean joint position error in metres (``body_error``: what completion is judged on; normalised
    rotation entries weigh a hip and a wrist alike, positions do not). ``input_noise``: see
    ``MaskedMotionModel.forward``."""
    inner = model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model
    x = inner.normalise(batch["x"])
    if input_noise > 0:
        out = model(x, batch["known"], batch["pad"], batch["zero_latent"], input_noise=input_noise)
    else:
        out = model(x, batch["known"], batch["pad"], batch["zero_latent"])
    real = (~batch["pad"]).to(x)
    w = real * (1 + (key_weight - 1) * batch["known"].any(-1).to(x))
    rec = (((out["pred"] - x) ** 2).mean(-1) * w).sum() / w.sum()
    mu, logvar = out["mu"], out["logvar"]
    kl = (0.5 * (mu ** 2 + logvar.exp() - 1 - logvar)).sum(-1).mean()
    logs = {"rec": rec.detach(), "kl": kl.detach()}
    loss = rec + lambda_kl * kl
    if lambda_vel > 0:
        dp, dx = out["pred"].diff(dim=1), x.diff(dim=1)
        wv = real[:, 1:] * real[:, :-1]
        vel = (((dp - dx) ** 2).mean(-1) * wv).sum() / wv.sum().clamp(min=1)
        loss = loss + lambda_vel * vel
        logs["vel"] = vel.detach()
    if lambda_residual > 0:  # the body's residual to the base: worth paying only where it lowers the error
        r = ((out["residual"][..., :ROOT.stop] ** 2).mean(-1) * real).sum() / real.sum()
        loss = loss + lambda_residual * r
        logs["residual"] = r.detach()
    if lambda_pos > 0:  # what completion is judged on: where the joints are (metres), not rotation entries
        keep = ~batch["pad"]  # padded frames hold no rotation to take apart
        pos = body_error(inner.denormalise(out["pred"])[keep], batch["x"][keep]).mean()
        loss = loss + lambda_pos * pos
        logs["pos"] = pos.detach()
    return loss, logs


# ------------------------------------------------------------------------------------------ evaluation
@torch.no_grad()
def evaluate_completion(model: MaskedMotionModel, seqs: list[torch.Tensor], n_keys: int = 3,
                        min_len: int = 8, gap: int | None = None) -> dict:
    """Complete each sequence (cropped to ``window``) from ``n_keys`` evenly spaced key frames (first and
    last included) -- or, with ``gap``, from a key every ``gap`` frames and the last one -- with latent 0.
    Returns mean per-joint body position errors in metres: ``key`` at the key frames, ``other`` at the
    rest, and ``interp_other`` for linear interpolation of the key poses."""
    key_err, other_err, interp_err = [], [], []
    for s in seqs:
        s = s[: model.config.window]
        T = len(s)
        if T < min_len:
            continue
        if gap is not None:
            keys = sorted(set(range(0, T, int(gap))) | {T - 1})
        else:
            keys = sorted({int(round(i * (T - 1) / (n_keys - 1))) for i in range(n_keys)})
        fm = torch.zeros(T, dtype=torch.bool)
        fm[keys] = True
        pred = model.complete(s, fm)
        e = body_error(pred, s)
        key_err.append(e[fm])
        other_err.append(e[~fm])
        interp_err.append(body_error(lerp_feature_keys(s, keys), s)[~fm])
    cat = lambda xs: float(torch.cat(xs).mean()) if xs else float("nan")  # noqa: E731
    return {"key": cat(key_err), "other": cat(other_err), "interp_other": cat(interp_err),
            "sequences": len(key_err)}


@torch.no_grad()
def evaluate_gaps(model: MaskedMotionModel, seqs: list[torch.Tensor], gaps=(5, 10, 20, 30)) -> dict:
    """``{"gap<g>": evaluate_completion(..., gap=g)}``: completion against interpolation as keys thin out."""
    return {f"gap{g}": evaluate_completion(model, seqs, gap=g) for g in gaps}


def mean_acceleration(pose: torch.Tensor, trans: torch.Tensor, fps: float = FPS) -> float:
    """Mean joint acceleration (m/s^2) of a motion ``pose (T, 24, 3)``, ``trans (T, 3)``: second
    differences of the world joints. Jitter shows up here (real mocap: ~11-14 m/s^2 at 20 fps)."""
    j = forward_kinematics(pose, trans)
    if len(j) < 3:
        raise OohmgError(f"mean_acceleration needs at least 3 frames, got {len(j)}")
    return float(((j[2:] - 2 * j[1:-1] + j[:-2]) * fps * fps).norm(dim=-1).mean())


@torch.no_grad()
def evaluate_vae(model: MotionVAE, seqs: list[torch.Tensor], min_len: int = 16) -> float:
    """Mean ``reconstruction_error`` (metres) over the sequences (cropped to ``window``)."""
    errs = [float(model.reconstruction_error(s[: model.config.window][None]))
            for s in seqs if len(s) >= min_len]
    return sum(errs) / max(1, len(errs))


# ------------------------------------------------------------------------------------------- training
def train_motion(config: MotionConfig | None = None, quick: bool = False, out: str | Path | None = None,
                 vae: bool = False, progress: bool = True, ckpt_path: str | Path | None = None,
                 register: bool = False, clips=None, amass=None) -> MaskedMotionModel:
    """Train the masked motion model (or, with ``vae`` / ``config.vae``, the motion VAE) with ``train.fit``
    (runs under ``torchrun``). Saves to ``out`` with the held-out errors in the metadata; with
    ``register`` the file (inside ``assets/``) is recorded in the manifest. ``clips``: default the shipped
    ones; ``amass``: AMASS files or folders whose clips are trained on besides them (``amass_clips``,
    recorded in the metadata under ``amass``); ``config.val_clips`` stay held out either way."""
    clock = time.time()
    vae = vae or (config is not None and config.vae)
    config = MotionConfig.quick(vae) if quick else replace(config or MotionConfig.lite(vae), vae=vae)
    clips = data.load_clips() if clips is None else list(clips)
    extra, amass_meta = amass_clips(amass, config) if amass else ([], None)
    seqs = motion_sequences(config, clips + extra)
    torch.manual_seed(config.seed)
    model = (MotionVAE if vae else MaskedMotionModel)(config)
    model.set_normalisation(torch.cat(seqs["train"]))
    hist = train.fit(model, make_batch_fn(seqs["train"], config),
                     lambda m, b: motion_loss(m, b, config.lambda_kl, config.key_weight, config.lambda_vel,
                                              config.input_noise, config.lambda_residual, config.lambda_pos),
                     steps=config.steps, lr=config.lr, batch_size=config.batch_size, grad_clip=1.0,
                     weight_decay=config.weight_decay,
                     ckpt_path=ckpt_path, config=config, progress=progress, seed=config.seed,
                     log_every=max(1, min(50, config.steps // 20)),
                     desc="motion-vae" if vae else "motion")
    model.eval()
    model.history = hist
    model.amass = amass_meta
    if train.is_main():
        if vae:
            held = {"train_recon_m": evaluate_vae(model, seqs["train"]),
                    "val_recon_m": evaluate_vae(model, seqs["val"])}
        else:
            tr, va = evaluate_completion(model, seqs["train"]), evaluate_completion(model, seqs["val"])
            held = {"train_3keys": tr, "val_3keys": va, "val_gaps": evaluate_gaps(model, seqs["val"]),
                    "metric": "mean per-joint body position error (m), latent 0; interp_other: linear "
                              "interpolation of the keys"}
        model.held_out = held
        if out is not None:
            split = (f"whole clips {', '.join(config.val_clips)} and their mirrors, at speed 1"
                     if config.val_clips else f"last {config.val_fraction:.0%} of every clip")
            meta = {"steps": config.steps, "final_loss": hist["loss"][-1] if hist["loss"] else None,
                    "held_out": held, "val_split": split, "train_s": round(time.time() - clock, 1)}
            if amass_meta:
                meta["amass"] = amass_meta
            train.save_weights(model, out, config, **meta)
            name = train.asset_name(out, register)
            if name is not None:
                register_asset(name, made_by=VAE_MADE_BY if vae else MADE_BY, licence=LICENCE,
                               config=train.as_plain(config), **meta)
    return model

