"""TPA (text-pose alignment): a pose encoder distilled from the teacher's original pipeline.

Paper, supplementary Sec. 1 ("TPA"): "TPA is distilled from CLIP for aligning 3D poses and texts. [...]
for the text encoder, TPA simply reuses the text encoder of CLIP. As for the pose encoder, TPA adopts the
ResNet-based network. TPA pose encoder takes in the 6D-rotation representation of the pose and predicts
the output of the original pipeline. The batch size is 1024, and the learning rate is 1e-4 [...]
CosineAnnealingLR [...] The number of training iterations is 1e6."

Why distil at all: the original pipeline (pose -> body mesh -> 5 renders -> image encoder -> mean
feature, ``teacher.Teacher.original_pipeline``) is slow (~25 poses/s here) and not differentiable through
the renderer. TPA replaces it by one MLP on the 21 body joints' 6D rotations, ``(N, 21, 6) -> (N, D)``,
fast and differentiable in the pose: that is what lets the text-to-pose generator (``text2pose``) be
trained by gradient descent against the teacher.

Loss (the authors' fragment; not contrastive): ``MSE(pred, target) + (1 - cos(pred, target))`` against
the pipeline feature (``distill_loss``). The MSE is on the raw prediction, so it also pins its norm near
1; ``encode_pose`` normalises anyway.

Training data (``train_tpa``). The paper samples poses from AMASS. The kit has the teacher's pose bank
(poses with their pipeline features, computed once when the teacher was trained) and adds, for coverage,
two kinds of *new* poses whose features it renders once and caches under ``cache/tpa/``:

- poses decoded from random latents of the pose prior (``prior``): the text-to-pose generator only ever
  produces prior-decoded poses, so TPA must be right on them;
- bank poses with Gaussian noise on the body joints' axis-angles, to fill in between bank poses.

Validation holds out bank poses (never trained on) and reports the cosine between TPA and the pipeline;
a constant predictor (the mean training feature) is reported beside it as the floor to beat.

The root and the hands are not inputs: the pipeline is rendered with the root at identity (the bank's
convention) and the hands are too small to see at the render size.
"""
from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .assets import REPO_ROOT, atomic_save
from .errors import OohmgError
from . import train
from .nets import ResNetMLP
from .rotations import DEFAULT_6D, axis_angle_to_rotation_6d, matrix_to_rotation_6d
from .skeleton import NUM_BODY_JOINTS, NUM_JOINTS, full_pose

TPA_ASSET = "tpa/tpa_lite.pt"
MADE_BY = "python -m oohmg_lite train tpa --config lite"
LICENCE = "MIT (kit)"
CACHE_DIR = REPO_ROOT / "cache" / "tpa"
POSE_DIM = NUM_BODY_JOINTS * 6  # 126


@dataclass
class TPAConfig:
    """Sizes, data and optimisation of the TPA pose encoder. ``paper()``: the supplementary's settings."""
    # network (nets.ResNetMLP)
    hidden: int = 1024
    blocks: int = 6
    dropout: float = 0.1
    # optimisation (train.fit: AdamW + CosineAnnealingLR)
    steps: int = 1_000_000
    batch_size: int = 1024
    lr: float = 1e-4
    weight_decay: float = 0.0
    # data: the bank's cached features plus new poses rendered once (cached)
    n_prior: int = 3000            # poses decoded from z ~ N(0, prior_scale^2 I)
    prior_scale: float = 1.0
    n_perturbed: int = 3000        # bank poses + N(0, perturb_sigma^2) on the body joints' axis-angles
    perturb_sigma: float = 0.25    # radians
    val_fraction: float = 0.05     # of the bank, held out (and of the new poses, reported separately)
    teacher: str = "mini"
    seed: int = 0
    threads: int = 2               # torch threads while training (0: leave as is); restored afterwards
    device: str = "cpu"            # "cpu", "cuda" or "auto"

    @classmethod
    def paper(cls) -> "TPAConfig":
        return cls()

    @classmethod
    def lite(cls) -> "TPAConfig":
        """~4-5 minutes on a CPU core (measured 258 s), plus ~75 s rendering 2000 new poses once; 2.5 MB."""
        # One thread, as the shipped weights were trained: a second one made these small matrices ~20x
        # slower on a shared two-core machine.
        return cls(hidden=256, blocks=4, steps=12000, batch_size=256, lr=1e-3, weight_decay=1e-4,
                   n_prior=1000, n_perturbed=1000, threads=1)

    @classmethod
    def quick(cls) -> "TPAConfig":
        """Seconds: tests and smoke runs (renders 16 new poses, cached)."""
        return dataclasses.replace(cls.lite(), hidden=64, blocks=1, steps=150, batch_size=64, n_prior=8,
                                   n_perturbed=8, threads=1)  # one thread: tiny matrices gain nothing from two


# ----------------------------------------------------------------------------------------------------
# Pose input

def as_body_6d(poses: torch.Tensor) -> torch.Tensor:
    """Any pose format the kit uses -> ``(N, 21, 6)`` 6D body rotations (``"rows"``), differentiably.

    Accepts ``(N, 21, 6)`` 6D, ``(N, 21, 3)`` body axis-angle, ``(N, 24, 3)`` full SMPL axis-angle (root
    and hands dropped) or ``(N, 21, 3, 3)`` matrices.
    """
    if not isinstance(poses, torch.Tensor):
        try:
            poses = torch.as_tensor(np.asarray(poses), dtype=torch.float32)
        except (TypeError, ValueError):
            raise OohmgError(f"poses must be a tensor or array, got {type(poses).__name__}") from None
    if not poses.is_floating_point():
        poses = poses.float()
    shape = tuple(poses.shape)
    if poses.dim() == 4 and shape[1:] == (NUM_BODY_JOINTS, 3, 3):
        d6 = matrix_to_rotation_6d(poses, DEFAULT_6D)
    elif poses.dim() == 3 and shape[1:] == (NUM_BODY_JOINTS, 6):
        d6 = poses
    elif poses.dim() == 3 and shape[1:] == (NUM_BODY_JOINTS, 3):
        d6 = axis_angle_to_rotation_6d(poses)
    elif poses.dim() == 3 and shape[1:] == (NUM_JOINTS, 3):
        d6 = axis_angle_to_rotation_6d(poses[:, 1:1 + NUM_BODY_JOINTS])
    else:
        raise OohmgError(f"poses must have shape (N, 21, 6) 6D, (N, 21, 3) or (N, 24, 3) axis-angle, or "
                         f"(N, 21, 3, 3) matrices; got {shape}")
    if shape[0] == 0:
        raise OohmgError("poses is empty: give at least one pose")
    if not torch.isfinite(d6).all():
        raise OohmgError("poses contain NaN or infinite values")
    return d6


# ----------------------------------------------------------------------------------------------------
# The model

class PoseEncoder(ResNetMLP):
    """TPA's pose side: the ResNet-based network on the flattened 6D body pose, ``(N, 126) -> (N, D)``."""

    def __init__(self, dim: int, config: TPAConfig):
        super().__init__(POSE_DIM, dim, hidden=config.hidden, blocks=config.blocks, dropout=config.dropout)


class TPA(nn.Module):
    """Text-pose alignment: ``encode_pose`` (the distilled pose encoder) and ``encode_text`` (the teacher's).

    ``forward(d6 (N, 21, 6)) -> (N, D)`` is the raw, unnormalised prediction (what ``distill_loss`` and DDP
    see); ``encode_pose`` is the normalised feature, differentiable in the poses. The teacher is *not* a
    submodule: its weights stay out of TPA's state_dict and optimiser; it is loaded on the first
    ``encode_text`` when not given.
    """

    def __init__(self, dim: int, config: TPAConfig | None = None, teacher=None):
        super().__init__()
        self.config = config or TPAConfig.lite()
        self.dim = dim
        self.pose_encoder = PoseEncoder(dim, self.config)
        object.__setattr__(self, "_teacher", teacher)  # bypass nn.Module: not a submodule

    @property
    def teacher(self):
        if self._teacher is None:
            from .teacher import load_teacher
            object.__setattr__(self, "_teacher", load_teacher(self.config.teacher))
        return self._teacher

    def forward(self, d6: torch.Tensor) -> torch.Tensor:
        return self.pose_encoder(d6.reshape(d6.shape[0], POSE_DIM))

    def encode_pose(self, poses: torch.Tensor) -> torch.Tensor:
        """``(N, 21, 6) | (N, 21, 3) | (N, 24, 3) | (N, 21, 3, 3)`` -> ``(N, D)`` unit pose features."""
        d6 = as_body_6d(poses).to(self.pose_encoder.inp.weight)
        return F.normalize(self(d6), dim=-1)

    def encode_text(self, texts: list[str]) -> torch.Tensor:
        """``list[str]`` -> ``(N, D)`` unit text features: the teacher's text encoder, reused as is."""
        return self.teacher.encode_text(texts).to(self.pose_encoder.inp.weight)


def distill_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The authors' distillation loss: ``MSE(pred, target) + mean(1 - cos(pred, target))``; ``(N, D)`` each."""
    if pred.shape != target.shape:
        raise OohmgError(f"distill_loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    return F.mse_loss(pred, target) + (1 - F.cosine_similarity(pred, target, dim=-1)).mean()


@torch.no_grad()
def pipeline_cosine(tpa: TPA, poses: torch.Tensor, features: torch.Tensor, batch: int = 2048) -> torch.Tensor:
    """``(N,)`` cosine between TPA's pose feature and the pipeline's ``features (N, D)`` (eval mode)."""
    was = tpa.training
    tpa.eval()
    try:
        out = torch.cat([tpa.encode_pose(poses[s:s + batch]) for s in range(0, len(poses), batch)])
    finally:
        tpa.train(was)
    return (out * F.normalize(features.to(out), dim=-1)).sum(-1)


# ----------------------------------------------------------------------------------------------------
# Training data

def _teacher_key(teacher) -> str:
    """A fingerprint of the teacher's weights (or its name), so cached features follow the teacher."""
    h = hashlib.sha256(str(getattr(teacher, "name", type(teacher).__name__)).encode())
    if isinstance(teacher, nn.Module):
        for k, v in sorted(teacher.state_dict().items()):
            h.update(k.encode())
            h.update(v.detach().cpu().float().contiguous().numpy().tobytes())
    return h.hexdigest()[:12]


def pipeline_features_cached(teacher, poses: torch.Tensor, cache_dir: Path = CACHE_DIR) -> torch.Tensor:
    """``(N, 24, 3)`` poses -> ``(N, D)`` original-pipeline features, rendered once and cached on disk.

    The cache file is named by a hash of the poses and of the teacher's weights. The renders (which do not
    depend on the teacher) are cached too, beside it, so that a retrained teacher only re-encodes them:
    ``teacher.encode_images(render(poses))`` is exactly ``teacher.original_pipeline(poses)``.
    """
    h = hashlib.sha256(poses.float().contiguous().numpy().tobytes()).hexdigest()[:16]
    path = Path(cache_dir) / f"pipeline_{h}_{_teacher_key(teacher)}.pt"
    if path.exists():
        got = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(got, torch.Tensor) and got.shape[0] == len(poses):
            return got
    if hasattr(teacher, "encode_images") and hasattr(teacher, "image_size"):
        from .teacher_train import render_cached
        renders = render_cached(poses, teacher.image_size, Path(cache_dir))
        feats = torch.cat([teacher.encode_images(np.array(renders[s:s + 256]))
                           for s in range(0, len(poses), 256)]).float()
    else:
        feats = teacher.original_pipeline(poses).float()
    atomic_save(feats, path)
    return feats


def new_poses(config: TPAConfig, bank_poses: torch.Tensor, prior) -> tuple[torch.Tensor, np.ndarray]:
    """The extra training poses ``(M, 24, 3)`` (root and hands at identity) and their labels.

    ``prior`` decodes ``n_prior`` random latents; ``n_perturbed`` bank poses get Gaussian noise on the 21
    body joints. Deterministic in ``config.seed``.
    """
    g = torch.Generator().manual_seed(config.seed + 7)
    parts, labels = [], []
    if config.n_prior:
        z = config.prior_scale * torch.randn(config.n_prior, prior.config.latent_dim, generator=g)
        with torch.no_grad():
            parts.append(full_pose(prior.decode_axis_angle(z).float()))
        labels += ["prior"] * config.n_prior
    if config.n_perturbed:
        base = bank_poses[torch.randint(len(bank_poses), (config.n_perturbed,), generator=g)].clone()
        base[:, 1:1 + NUM_BODY_JOINTS] += config.perturb_sigma * torch.randn(
            config.n_perturbed, NUM_BODY_JOINTS, 3, generator=g)
        base[:, [0, 22, 23]] = 0
        parts.append(base)
        labels += ["perturbed"] * config.n_perturbed
    if not parts:
        return torch.zeros(0, NUM_JOINTS, 3), np.array([], dtype=str)
    return torch.cat(parts), np.array(labels)


def _split(n: int, fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(train indices, held-out indices) of ``n`` items, at least one held out when ``fraction > 0``."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    k = min(n - 1, max(1, int(round(fraction * n)))) if fraction > 0 and n > 1 else 0
    return perm[k:].sort().values, perm[:k].sort().values


# ----------------------------------------------------------------------------------------------------
# Training

def train_tpa(config: TPAConfig | str | None = None, quick: bool = False, out: str | Path | None = None,
              teacher=None, bank=None, prior=None, progress: bool = True, register: bool | None = None,
              cache_dir: str | Path = CACHE_DIR, ckpt_path: str | Path | None = None) -> TPA:
    """Distil the TPA pose encoder; return it (eval mode) with ``.report`` (metrics) and ``.history``.

    config: a ``TPAConfig`` or ``"lite"`` / ``"paper"``; quick: ``TPAConfig.quick()``. teacher / bank /
    prior default to the shipped ones (``teacher.load_teacher``, ``teacher.load_bank``,
    ``prior.load_prior``). out: where to save the weights (``train.save_weights``); register: record it in
    the assets manifest (default: when ``out`` is inside ``assets/``). Runs under ``torchrun``.
    """

    if isinstance(config, str):
        if config not in ("lite", "paper"):
            raise OohmgError(f"unknown TPA config {config!r}: use 'lite' or 'paper'")
        config = getattr(TPAConfig, config)()
    config = TPAConfig.quick() if quick else (config or TPAConfig.lite())
    threads = torch.get_num_threads()
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    try:
        return _train_tpa(config, out, teacher, bank, prior, progress, register, Path(cache_dir), ckpt_path)
    finally:
        torch.set_num_threads(threads)


def _train_tpa(config, out, teacher, bank, prior, progress, register, cache_dir, ckpt_path) -> TPA:

    clock = time.time()
    if bank is None:
        from .teacher import load_bank
        bank = load_bank()
    if teacher is None and (config.n_prior or config.n_perturbed):  # only new poses need the teacher
        from .teacher import load_teacher
        teacher = load_teacher(config.teacher)
    dim = bank.features.shape[1]
    if teacher is not None and dim != teacher.dim:
        raise OohmgError(f"the bank's features are {bank.features.shape[1]}-d but the teacher's are "
                         f"{teacher.dim}-d: they come from different teachers")
    if prior is None and config.n_prior:
        from .prior import load_prior
        prior = load_prior()

    # 1. data: held-out bank poses; new poses rendered once (cached) and split the same way
    b_train, b_val = _split(len(bank), config.val_fraction, config.seed)
    extra, extra_labels = new_poses(config, bank.poses[b_train], prior)
    extra_feats = torch.zeros(0, dim)
    if len(extra):
        # one cache entry per source (the prior's poses do not depend on the bank); under torchrun rank 0
        # renders and caches, the other ranks wait and read the cache
        def features():
            out = torch.zeros(len(extra), dim)
            for lab in np.unique(extra_labels):
                rows = torch.from_numpy(np.flatnonzero(extra_labels == lab))
                out[rows] = pipeline_features_cached(teacher, extra[rows], Path(cache_dir))
            return out
        train.init_distributed(train.resolve_device(config.device))
        if train.is_main():
            extra_feats = features()
        train.barrier()
        if not train.is_main():
            extra_feats = features()
    e_train, e_val = _split(len(extra), config.val_fraction, config.seed + 1)
    t_data = time.time() - clock
    poses = torch.cat([bank.poses[b_train], extra[e_train]])
    feats = F.normalize(torch.cat([bank.features[b_train], extra_feats[e_train]]).float(), dim=-1)
    d6 = as_body_6d(poses)

    # 2. distillation
    torch.manual_seed(config.seed)
    model = TPA(dim, config, teacher=teacher)

    def batch_fn(step, bs, g):
        i = torch.randint(len(d6), (bs,), generator=g)
        return d6[i], feats[i]

    def loss_fn(net, batch):
        x, y = batch
        pred = net(x)
        with torch.no_grad():
            cos = F.cosine_similarity(pred, y, dim=-1).mean()
        return distill_loss(pred, y), {"cos": cos}

    hist = train.fit(model, batch_fn, loss_fn, steps=config.steps, lr=config.lr, batch_size=config.batch_size,
                     weight_decay=config.weight_decay, grad_clip=1.0, ckpt_path=ckpt_path, config=config,
                     progress=progress, seed=config.seed, desc="tpa", device=train.resolve_device(config.device),
                     log_every=max(1, min(100, config.steps // 20)))
    model.eval().requires_grad_(False)
    model.cpu()

    # 3. held-out cosine vs the pipeline, and the constant predictor's as the floor
    mean_feat = F.normalize(feats.mean(0), dim=-1)
    report = {"steps": config.steps, "final_loss": hist["loss"][-1], "final_train_cos": hist["cos"][-1],
              "data": {"bank_train": len(b_train), "bank_val": len(b_val), "new_train": len(e_train),
                       "new_val": len(e_val),
                       "new_sources": {str(k): int(v) for k, v in zip(*np.unique(extra_labels, return_counts=True))}},
              "timings_s": {"data": round(t_data, 1), "train": round(time.time() - clock - t_data, 1)}}
    for name, (p, f) in {"val_bank": (bank.poses[b_val], bank.features[b_val]),
                         "val_new": (extra[e_val], extra_feats[e_val])}.items():
        if len(p):
            c = pipeline_cosine(model, p, f)
            report[f"{name}_cos"] = round(float(c.mean()), 4)
            report[f"{name}_cos_p10"] = round(float(c.quantile(0.1)), 4)
            report[f"{name}_cos_mean_predictor"] = round(float((F.normalize(f.float(), dim=-1) @ mean_feat).mean()), 4)
    model.report, model.history = report, hist

    if out is not None and train.is_main():
        from .assets import assets_dir
        out = Path(out)
        train.save_weights(model, out, {**dataclasses.asdict(config), "dim": dim}, **report)
        inside = out.resolve().is_relative_to(assets_dir().resolve())
        if register if register is not None else inside:
            from .assets import register_asset
            name = out.resolve().relative_to(assets_dir().resolve()).as_posix()
            register_asset(name, made_by=MADE_BY, licence=LICENCE, config=train.as_plain(config),
                           teacher=config.teacher, teacher_key=_teacher_key(model.teacher),
                           **_upstream_hashes(config.teacher), **report)
    return model


def _upstream_hashes(teacher_name: str) -> dict:
    """sha256 of the shipped teacher, bank and prior TPA was made from (a retrained teacher makes TPA stale)."""
    from .assets import read_manifest
    files = read_manifest()["files"]
    names = {"teacher_sha256": "teacher/mini.pt", "bank_sha256": "bank/bank.npz",
             "prior_sha256": "prior/vposer_lite.pt"}
    if teacher_name != "mini":
        names.pop("teacher_sha256")
    return {k: files[v]["sha256"] for k, v in names.items() if v in files}


_CACHE: dict = {}


def load_tpa(path: str | Path | None = None, teacher=None) -> TPA:
    """The shipped TPA (hash-checked through the assets manifest), or one saved by ``train_tpa(out=...)``;
    eval mode, frozen. ``teacher``: the text encoder to use (default: the config's, loaded on demand)."""
    from .train import read_weights
    key = str(path or TPA_ASSET)
    if key not in _CACHE or teacher is not None:
        w = read_weights(key)
        cfg = dict(w["config"] or {})
        dim = cfg.pop("dim", None)
        if dim is None:
            raise OohmgError(f"{key} has no feature size in its config: not a TPA weights file")
        model = TPA(int(dim), TPAConfig(**{k: v for k, v in cfg.items() if k in TPAConfig.__dataclass_fields__}),
                    teacher=teacher)
        train.load_state(model, w["model"], f"weights {key}")
        model.eval().requires_grad_(False)
        model.report, model.source = w["meta"], key
        if teacher is not None:
            return model
        _CACHE[key] = model
    return _CACHE[key]
