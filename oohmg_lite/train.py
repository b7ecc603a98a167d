"""The one training loop every stage uses (TPA, text-to-pose, motion model, evaluators).

The supplementary trains every network the same way: a batch size, a starting learning rate "annealed by
the CosineAnnealingLR scheduler implemented by PyTorch", a number of iterations. ``fit`` is that loop,
written out so it can be read in one sitting (nanoGPT's ``train.py``), with three things a stage should
not have to think about:

- **Determinism.** ``batch_fn(step, batch_size, generator)`` builds the *global* batch of a step from a
  generator seeded by ``(seed, step)``, and the global RNG (dropout, anything random inside the model) is
  reseeded from ``(seed, step, rank)`` at every step. A run is therefore a function of its seed: resuming
  from a checkpoint ends with the same parameters as a run that was never interrupted, with no RNG state
  to save.
- **Data parallelism.** The same script runs under ``torchrun``. Each rank computes the same global batch
  and takes its contiguous slice ``[rank B / W, (rank + 1) B / W)`` of every tensor in it; the model is
  wrapped in ``DistributedDataParallel``, which averages gradients. With a loss that is a mean over the
  batch, the mean of W equal-sized slice means is the mean over the whole batch, so W processes take the
  same steps as one process with the combined batch. Randomness that must not depend on the number of
  processes (noise, masks) belongs in ``batch_fn``; dropout draws differ per rank, as in any DDP run.
- **Checkpoints.** Saved atomically by rank 0, resumed automatically, refused with an ``OohmgError`` when
  corrupt or made with other settings.

Around the loop, what every stage's ``train_X`` would otherwise write again: ``resolve_device``,
``holdout_split`` and ``recall_at`` (the held-out split and the Recall@K a stage reports on it),
``preset`` (a config, or the name of its lite / paper preset), ``torch_threads``, ``log_interval``, and
``asset_name`` (whether and under which name a file goes into the assets manifest). ``save_weights`` /
``load_weights`` ship the final weights: ``state_dict`` (float32) + config + metadata.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import random
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from .assets import assets_dir, atomic_save, load_checkpoint
from .errors import OohmgError

CKPT_FORMAT = "oohmg-lite-train-1"
WEIGHTS_FORMAT = "oohmg-lite-weights-1"
CKPT_EVERY = 1000  # fit's default checkpoint interval (steps); the CLI's --ckpt-every sets it for every stage


# ----------------------------------------------------------------------------------------------------
# Seeds and processes

def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and PyTorch's (CPU and CUDA) global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _mix(*ints: int) -> int:
    """A well-spread 63-bit seed from a few integers (nearby steps give unrelated streams)."""
    return int(np.random.SeedSequence([int(i) % 2**63 for i in ints]).generate_state(1, np.uint64)[0] >> 1)


# The third integer given to _mix tells fit's two streams of a step apart: the generator batch_fn draws the
# global batch from, and the global RNG (dropout) of each rank.
BATCH_STREAM, MODEL_STREAM = 0, 1


def get_dist() -> tuple[int, int]:
    """``(rank, world_size)``: from the process group if one is up, else from torchrun's environment."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def is_main() -> bool:
    """True on rank 0 (and in a plain single process): the one that logs and writes files."""
    return get_dist()[0] == 0


def init_distributed(device: str | torch.device | None = None) -> tuple[int, int]:
    """Join torchrun's process group when ``WORLD_SIZE > 1``; a no-op otherwise or when already joined.

    Backend: NCCL when ``device`` is CUDA (each rank on ``cuda:LOCAL_RANK``), gloo on CPU.
    Returns ``(rank, world_size)``.
    """
    world = int(os.environ.get("WORLD_SIZE", 1))
    if world > 1 and not dist.is_initialized():
        cuda = device is not None and torch.device(device).type == "cuda"
        if cuda:
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", 0)))
        try:
            dist.init_process_group(backend="nccl" if cuda else "gloo")
        except (RuntimeError, ValueError) as e:
            raise OohmgError(f"cannot join the torchrun process group: {str(e).splitlines()[0][:200]}") from None
    return get_dist()


def barrier() -> None:
    """Wait for every rank (a no-op in one process)."""
    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def cleanup() -> None:
    """Leave the process group (call once at the end of a torchrun script)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def resolve_device(device: str | torch.device | None = None, model: nn.Module | None = None,
                   world: int = 1) -> torch.device:
    """The device a stage runs on. None: where ``model`` is (the CPU without one); ``"auto"``: CUDA when
    present, else the CPU; otherwise the named device. Under torchrun (``world > 1``) a CUDA rank uses
    ``cuda:LOCAL_RANK``. Asking for CUDA that PyTorch cannot see is an ``OohmgError``."""
    if device is None:
        p = next(model.parameters(), None) if model is not None else None
        dev = p.device if p is not None else torch.device("cpu")
    elif device == "auto":
        dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    else:
        dev = torch.device(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise OohmgError(f"device {dev} was asked for but PyTorch sees no CUDA GPU; use device='cpu'")
        if world > 1:
            dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    return dev


# ----------------------------------------------------------------------------------------------------
# Batches

def shard(batch: Any, rank: int, world: int) -> Any:
    """This rank's contiguous slice ``[rank B / W, (rank + 1) B / W)`` of every tensor in ``batch``.

    ``batch`` is a tensor or a (nested) tuple / list / dict of them; the first dimension is the batch.
    0-d tensors and non-tensors are passed through unchanged.
    """
    if world == 1:
        return batch
    if isinstance(batch, torch.Tensor):
        if batch.dim() == 0:
            return batch
        b = batch.shape[0]
        if b % world:
            raise OohmgError(f"a batch tensor of {b} rows cannot be split evenly over {world} processes; "
                             f"make the batch size a multiple of {world}")
        k = b // world
        return batch[rank * k:(rank + 1) * k]
    if isinstance(batch, dict):
        return {key: shard(v, rank, world) for key, v in batch.items()}
    if isinstance(batch, (tuple, list)):
        return type(batch)(shard(v, rank, world) for v in batch)
    return batch


def to_device(batch: Any, device: torch.device) -> Any:
    """Move every tensor of a (nested) batch to ``device``."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {key: to_device(v, device) for key, v in batch.items()}
    if isinstance(batch, (tuple, list)):
        return type(batch)(to_device(v, device) for v in batch)
    return batch


# ----------------------------------------------------------------------------------------------------
# Held-out data: the split, and the recall a stage reports on it

def holdout_split(n: int, fraction: float, rng: torch.Generator | np.random.Generator,
                  at_least: int = 1) -> tuple:
    """``(train, held_out)``: the sorted indices of ``n`` items, split by a random permutation drawn from
    ``rng``, whose first ``round(fraction * n)`` items (at least ``at_least``, never all) are held out.

    ``rng`` is a ``torch.Generator`` (the indices come back as tensors) or a NumPy ``Generator`` (arrays):
    each stage keeps the generator its shipped weights were split with (``tpa._split``,
    ``teacher_train.split``), so that the poses it held out stay held out.
    """
    k = min(n - 1, max(at_least, int(round(fraction * n)))) if n > 1 else 0
    if isinstance(rng, torch.Generator):
        perm = torch.randperm(n, generator=rng)
        return perm[k:].sort().values, perm[:k].sort().values
    perm = rng.permutation(n)
    return np.sort(perm[k:]), np.sort(perm[:k])


def recall_at(sim: torch.Tensor, ks=(1, 5), name: str = "R@") -> dict[str, float]:
    """Recall@K of a ``(Q, N)`` similarity matrix whose right answer for query i is column i:
    ``{f"{name}{k}": fraction of the queries whose answer ranks in the top k}``; chance is ``k / N``.

    Ties are broken uniformly at random, in expectation: with ``g`` columns strictly above the right one
    and ``e`` others equal to it, P(hit) = clamp((k - g) / (e + 1), 0, 1). So identical candidates score
    chance level, neither 0 nor 1; without ties it is the plain count of answers ranked in the top k.
    (The teacher's training report, ``retrieval.recall_at_k`` and ``metrics``' TopK all rank with it.)
    """
    own = sim.diagonal()[:, None]
    greater = (sim > own).sum(1).double()
    ties = ((sim == own).sum(1) - 1).double()
    return {f"{name}{k}": float(((k - greater) / (ties + 1)).clamp(0, 1).mean()) for k in ks}


# ----------------------------------------------------------------------------------------------------
# Plain configs (what ``torch.load(weights_only=True)`` accepts)

def as_plain(obj: Any, where: str = "config") -> Any:
    """A dataclass / dict / list of numbers and strings as plain Python containers (checkpoint-safe)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise OohmgError(f"{where}: keys must be strings, got {k!r}")
            out[k] = as_plain(v, f"{where}.{k}")
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(as_plain(v, f"{where}[{i}]") for i, v in enumerate(obj))
    raise OohmgError(f"{where}: {type(obj).__name__} cannot go into a checkpoint; use numbers, strings, "
                     f"lists and dicts")


def _config_diff(old: Any, new: Any) -> dict:
    """``{"config.key": (old, new)}`` for the fields of two plain configs that differ (tuples equal lists)."""
    def canon(v):
        return json.dumps(v, sort_keys=True, default=str)
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return {} if canon(old) == canon(new) else {"config": (old, new)}
    return {f"config.{k}": (old.get(k), new.get(k)) for k in sorted(set(old) | set(new))
            if canon(old.get(k)) != canon(new.get(k))}


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def load_state(model: nn.Module, state: dict, source: str, strict: bool = True) -> None:
    """``model.load_state_dict`` whose mismatch is an ``OohmgError`` naming ``source`` (not a tensor dump)."""
    try:
        model.load_state_dict(state, strict=strict)
    except RuntimeError as e:
        first = str(e).strip().splitlines()
        raise OohmgError(f"{source} does not fit this model ({' '.join(first[1:2] or first[:1])[:200]}); "
                         f"was it made with another configuration?") from None


# ----------------------------------------------------------------------------------------------------
# The loop

def fit(model: nn.Module,
        batch_fn: Callable[[int, int, torch.Generator], Any],
        loss_fn: Callable[[nn.Module, Any], Any], *,
        steps: int, lr: float, batch_size: int, weight_decay: float = 0.0,
        grad_clip: float | None = None,
        ckpt_path: str | os.PathLike | None = None, config: Any = None, resume: bool = True,
        ckpt_every: int | None = None, log_every: int = 50, progress: bool = True, desc: str | None = None,
        seed: int = 0, device: str | torch.device | None = None, find_unused_parameters: bool = False,
        callback: Callable[[int, nn.Module, dict], None] | None = None) -> dict[str, list]:
    """Train ``model`` in place with AdamW + CosineAnnealingLR(T_max=steps); return the history.

    - ``batch_fn(step, batch_size, generator) -> batch``: the global batch of ``step`` (0-based), drawn
      from ``generator`` (a CPU ``torch.Generator`` seeded from ``(seed, step)``) or chosen from ``step``.
      Tensors, or tuples / lists / dicts of tensors, batch first. Under torchrun each rank keeps its slice.
    - ``loss_fn(model, batch) -> loss`` or ``(loss, {name: value})``: a scalar that is a *mean* over the
      batch (what makes W processes equal one). Under torchrun ``model`` is the DDP wrapper, so the loss
      must go through ``model(...)``; DDP synchronises only that call.
    - History: ``{"step": [...], "loss": [...], "lr": [...], name: [...]}``, one entry per ``log_every``
      steps, each the mean since the previous entry over all ranks (after a resume, the first entry
      averages the steps since the checkpoint). ``callback(step, model, logs)`` runs on every rank at
      those steps, after any checkpoint of that step: raising from it stops the run, resumable.
    - ``ckpt_path``: written every ``ckpt_every`` steps (default ``CKPT_EVERY``) and at the end (rank 0,
      atomically); with ``resume`` an existing one is loaded and training continues at its step on the
      same schedule. One made with other settings or another ``config`` is refused. A finished
      checkpoint makes ``fit`` load the weights and return at once.
    - ``device``: None keeps the model where it is; "auto" picks CUDA when present.
    - Dropout in ``model`` and any ``torch.rand*`` in ``loss_fn`` draw from the global generator, reseeded
      from ``(seed, step, rank)`` each step; the caller's global RNG state is restored on return.
    """
    ckpt_every = CKPT_EVERY if ckpt_every is None else ckpt_every
    _check_fit_settings(steps, batch_size, lr, log_every, ckpt_every)
    device = resolve_device(device, model, get_dist()[1])
    rank, world = init_distributed(device)
    if batch_size % world:
        raise OohmgError(f"batch_size={batch_size} must be a multiple of the {world} processes")
    config = as_plain(config)
    settings = {"steps": steps, "lr": lr, "batch_size": batch_size, "weight_decay": weight_decay,
                "grad_clip": grad_clip, "seed": seed}
    model.to(device)
    params, opt, sched = _optimiser(model, lr, weight_decay, steps)
    start, history = 0, {"step": [], "loss": [], "lr": []}
    if ckpt_path is not None and resume and Path(ckpt_path).exists():
        start, history = _resume(ckpt_path, model, opt, sched, settings, config)
    net = _data_parallel(model, device, world, find_unused_parameters)

    from tqdm.auto import tqdm  # imported here: importing the library should not pull in a progress bar
    bar = tqdm(total=steps, initial=start, desc=desc, disable=not (progress and rank == 0), dynamic_ncols=True)
    was_training = model.training
    model.train()
    sums: dict[str, torch.Tensor] = {}
    count = 0
    try:
        with torch.random.fork_rng(devices=_cuda_devices(device)):
            for step in range(start, steps):
                gen = torch.Generator().manual_seed(_mix(seed, step, BATCH_STREAM))
                batch = to_device(shard(batch_fn(step, batch_size, gen), rank, world), device)
                torch.manual_seed(_mix(seed, step, MODEL_STREAM, rank))
                logs = _optimiser_step(net, batch, loss_fn, opt, sched, params, grad_clip)
                _accumulate(sums, logs, device)
                count += 1
                done = step + 1
                bar.update(1)
                if done % log_every == 0 or done == steps:
                    row = _history_row(history, sums, count, world, done, opt.param_groups[0]["lr"], lr)
                    bar.set_postfix(loss=f"{row['loss']:.4g}")
                    sums, count = {}, 0
                if done % ckpt_every == 0 or done == steps:
                    _save_checkpoint(ckpt_path, rank, model, opt, sched, done, settings, config, history)
                # after the save, so that a callback that stops the run (raises) loses nothing
                if callback is not None and history["step"] and history["step"][-1] == done:
                    callback(done, model, {k: v[-1] for k, v in history.items() if v})
    finally:
        bar.close()
        model.train(was_training)
    return history


def _check_fit_settings(steps: int, batch_size: int, lr: float, log_every: int, ckpt_every: int) -> None:
    """Refuse a run whose counts are below one or whose learning rate is not a positive number."""
    if steps < 1 or batch_size < 1 or not 0 < lr < math.inf or log_every < 1 or ckpt_every < 1:
        raise OohmgError(f"fit needs steps, batch_size, log_every, ckpt_every >= 1 and lr > 0; got steps={steps}, "
                         f"batch_size={batch_size}, lr={lr}, log_every={log_every}, ckpt_every={ckpt_every}")


def _optimiser(model: nn.Module, lr: float, weight_decay: float, steps: int):
    """The supplementary's optimiser: ``(params, AdamW, CosineAnnealingLR(T_max=steps))`` on the trainable
    parameters."""
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise OohmgError("fit: the model has no trainable parameters")
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    return params, opt, torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)


def _resume(ckpt_path, model: nn.Module, opt, sched, settings: dict, config: Any) -> tuple[int, dict]:
    """Resuming: load a ``fit`` checkpoint made with the same settings and config into ``model``, ``opt``
    and ``sched``; return ``(its step, its history)``."""
    ck = load_checkpoint(ckpt_path)
    if not isinstance(ck, dict) or ck.get("format") != CKPT_FORMAT:
        raise OohmgError(f"{ckpt_path} is not a training checkpoint of oohmg_lite.train.fit; "
                         f"delete it or pass resume=False")
    diff = {k: (ck["settings"].get(k), v) for k, v in settings.items() if ck["settings"].get(k) != v}
    if config is not None and ck.get("config") is not None:
        diff.update(_config_diff(ck["config"], config))
    if diff:
        said = ", ".join(f"{k}: checkpoint {a} vs now {b}" for k, (a, b) in diff.items())
        raise OohmgError(f"{ckpt_path} was made with other settings ({said}); use the same settings, "
                         f"delete the checkpoint to start over, use another ckpt_path, or resume=False")
    load_state(model, ck["model"], f"checkpoint {ckpt_path}")
    try:
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
    except (ValueError, KeyError, RuntimeError) as e:
        raise OohmgError(f"checkpoint {ckpt_path} has an optimiser state that does not fit this model: "
                         f"{str(e).splitlines()[0][:200]}") from None
    return int(ck["step"]), ck["history"]


def _save_checkpoint(ckpt_path, rank: int, model: nn.Module, opt, sched, step: int, settings: dict,
                     config: Any, history: dict) -> None:
    """Checkpointing: rank 0 writes weights, optimiser, scheduler, step and history atomically (no RNG
    state: every step reseeds from ``(seed, step)``)."""
    if ckpt_path is not None and rank == 0:
        atomic_save({"format": CKPT_FORMAT, "model": _unwrap(model).state_dict(),
                     "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "step": step,
                     "settings": settings, "config": config, "history": history}, ckpt_path)


def _data_parallel(model: nn.Module, device: torch.device, world: int, find_unused_parameters: bool) -> nn.Module:
    """The module the loss calls: ``model`` itself in one process, its ``DistributedDataParallel`` wrapper
    under torchrun (which averages the gradients over ranks)."""
    if world == 1:
        return model
    return nn.parallel.DistributedDataParallel(
        model, device_ids=[device.index] if device.type == "cuda" else None,
        find_unused_parameters=find_unused_parameters)


def _cuda_devices(device: torch.device) -> list[int]:
    """The CUDA devices whose RNG ``fit`` forks (so that the caller's CUDA generator is restored too)."""
    if device.type != "cuda":
        return []
    return [device.index if device.index is not None else torch.cuda.current_device()]


def _optimiser_step(net: nn.Module, batch: Any, loss_fn: Callable, opt, sched, params: list,
                    grad_clip: float | None) -> dict:
    """One step of gradient descent on ``loss_fn(net, batch)``: backward, clip, AdamW, scheduler; returns
    ``{"loss": loss, **logs}``."""
    out = loss_fn(net, batch)
    loss, logs = out if isinstance(out, tuple) else (out, {})
    if not isinstance(loss, torch.Tensor) or loss.dim() != 0:
        raise OohmgError("loss_fn must return a scalar tensor (or (scalar tensor, dict of logs))")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip is not None:
        nn.utils.clip_grad_norm_(params, grad_clip)
    opt.step()
    sched.step()
    return {"loss": loss, **logs}


def _accumulate(sums: dict, logs: dict, device: torch.device) -> None:
    """Add a step's logs to the running float64 sums (kept on ``device``: no sync until a history row)."""
    for k, v in logs.items():
        v = torch.as_tensor(v.detach() if isinstance(v, torch.Tensor) else v, dtype=torch.float64, device=device)
        sums[k] = sums[k] + v if k in sums else v


def _history_row(history: dict, sums: dict, count: int, world: int, done: int, lr_now: float,
                 lr: float) -> dict:
    """A history row: the means of ``sums`` over ``count`` steps and all ranks, appended to ``history``
    at step ``done``; a loss that is no longer finite is an ``OohmgError``."""
    keys = sorted(sums)
    vals = torch.stack([sums[k] for k in keys]) / count
    if world > 1:  # the mean over ranks of equal-sized slices is the global mean
        dist.all_reduce(vals)
        vals /= world
    row = dict(zip(keys, vals.tolist()))
    if not math.isfinite(row["loss"]):
        raise OohmgError(f"the loss became {row['loss']} by step {done}: training diverged; "
                         f"try a lower lr (now {lr}) or grad_clip")
    history["step"].append(done)
    history["lr"].append(lr_now)
    for k, v in row.items():
        history.setdefault(k, []).append(v)
    return row


# ----------------------------------------------------------------------------------------------------
# Around the loop: what every stage's train_X does besides fit

def preset(cls: type, config: Any, stage: str) -> Any:
    """A stage's config: ``config`` itself, or ``cls.lite()`` / ``cls.paper()`` when it names one of the
    two presets; any other string is an ``OohmgError`` naming the ``stage``."""
    if not isinstance(config, str):
        return config
    if config not in ("lite", "paper"):
        raise OohmgError(f"unknown {stage} config {config!r}: use 'lite' or 'paper'")
    return getattr(cls, config)()


@contextlib.contextmanager
def torch_threads(n: int):
    """Run the block with ``n`` torch threads (0: as they are), then give the caller back its own count: a
    stage's ``threads`` setting must not leak into the notebook or script that trained it."""
    was = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(was)


def log_interval(steps: int, rows: int = 20, most: int = 100) -> int:
    """``fit``'s ``log_every`` for a run of ``steps``: about ``rows`` history rows, at least one every
    ``most`` steps (and never less than every step)."""
    return max(1, min(most, steps // rows))


def asset_name(out: str | os.PathLike, register: bool | None = None) -> str | None:
    """The name under which ``out`` goes into the assets manifest, or None when it is not to be registered.

    ``register`` None: when ``out`` lies inside ``assets/`` (that is how the shipped lite weights are
    made: ``python -m oohmg_lite train STAGE`` writes there). True for a file outside is an ``OohmgError``.
    """
    root, path = assets_dir().resolve(), Path(out).resolve()
    inside = path.is_relative_to(root)
    if not (inside if register is None else register):
        return None
    if not inside:
        raise OohmgError(f"cannot register {out} in the assets manifest: it is not inside {root}")
    return path.relative_to(root).as_posix()


# ----------------------------------------------------------------------------------------------------
# Shipped weights

def save_weights(model: nn.Module, path: str | os.PathLike, config: Any = None, **meta: Any) -> Path:
    """Write ``{"model": float32 state_dict, "config", "meta"}`` atomically (no optimiser: for shipping).

    ``config`` is a stage's config (dataclass or dict) so that the loader can rebuild the network; ``meta``
    holds anything else worth recording (training steps, final loss, data). Register the file with
    ``oohmg_lite.assets.register_asset`` afterwards to ship it (``asset_name`` gives its name).
    """
    state = {k: (v.detach().to("cpu", torch.float32) if v.is_floating_point() else v.detach().cpu())
             for k, v in _unwrap(model).state_dict().items()}
    return atomic_save({"format": WEIGHTS_FORMAT, "model": state, "config": as_plain(config),
                        "meta": as_plain(meta, "meta")}, path)


def read_weights(path_or_asset: str | os.PathLike) -> dict:
    """Load a ``save_weights`` file (or a ``fit`` checkpoint): ``{"model", "config", "meta"}``.

    A name in the assets manifest is hash-checked; loading is always ``weights_only=True``.
    """
    ck = load_checkpoint(path_or_asset)
    if not isinstance(ck, dict) or ck.get("format") not in (WEIGHTS_FORMAT, CKPT_FORMAT):
        raise OohmgError(f"{path_or_asset} is not an oohmg-lite weights file (save_weights) or checkpoint (fit)")
    return {"model": ck["model"], "config": ck.get("config"), "meta": ck.get("meta", {})}


def load_weights(model: nn.Module, path_or_asset: str | os.PathLike, strict: bool = True) -> dict:
    """Load weights into ``model`` in place (onto its device); return ``{"config", "meta"}`` of the file."""
    w = read_weights(path_or_asset)
    load_state(_unwrap(model), w["model"], f"weights {path_or_asset}", strict=strict)
    return {"config": w["config"], "meta": w["meta"]}
