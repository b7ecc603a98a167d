"""``python -m oohmg_lite bench``: the kit's speed, measured side by side in one run.

Absolute times on a shared machine are noise; what the paper argues is a *ratio*: TPA replaces the
original pipeline (render 5 views + image encoder) with one network call, and the generator replaces a
per-text optimisation with one forward pass. So every number here is measured in the same process, on
the same poses and texts, one after the other, and the report gives the ratios next to the times.

Each measurement is the median of ``repeats`` runs after one warm-up. A stage whose shipped weights are
missing is reported as skipped with the reason, never guessed.

Batches: pyrender draws one pose at a time, so its rate does not depend on the batch and it is timed on
``n_poses``; the batched stages are timed at realistic batches, the torch renderer and its pipeline at
``TORCH_BATCH_FACTOR * n_poses`` (256 with the default 32) and TPA at ``TPA_BATCH_FACTOR * n_poses``
(1,024), so that their rates measure throughput and not per-call overhead.
"""
from __future__ import annotations

import os
import platform
import statistics
import time

import torch

from ..errors import OohmgError

TEXT = "a person raising both arms above the head"
TORCH_BATCH_FACTOR = 8
TPA_BATCH_FACTOR = 32


def _fresh_texts():
    """A new wording per call, so that no stage answers from a cache of text features (the mini teacher
    caches sentence embeddings): "one text, text encoding included" means encoding it every time."""
    i = 0
    while True:
        i += 1
        yield f"{TEXT}, take {i}"


def _median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: first calls pay for lazy loading and allocation
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "cuda": torch.cuda.is_available()}


def run(n_poses: int = 32, repeats: int = 3, frames: int = 60, threads: int | None = None, seed: int = 0,
        pipeline_steps: int | None = None) -> dict:
    """Measure every available stage; returns a JSON-ready dict of settings, times, ratios and skips.

    pipeline_steps: the most steps of VPoserOptimize through the original pipeline; None (default) runs it
    as a user does, until it converges (its own tolerance and patience, 150-250 steps for a text), timed
    once; a small number keeps a smoke run short (its time is then a lower bound)."""
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    from .. import data
    bank = data.mocap_poses()
    g = torch.Generator().manual_seed(seed)
    idx = torch.randperm(len(bank), generator=g)[:n_poses]
    poses = bank[idx]
    batch, tpa_batch = TORCH_BATCH_FACTOR * n_poses, TPA_BATCH_FACTOR * n_poses
    many = bank[torch.randint(len(bank), (max(batch, tpa_batch),), generator=g)]
    out: dict = {"settings": {"n_poses": n_poses, "torch_batch": batch, "tpa_batch": tpa_batch, "repeats": repeats,
                              "frames": frames, "text": TEXT, "seed": seed, "pipeline_steps": pipeline_steps},
                 "machine": machine(), "results": {}, "ratios": {}, "skipped": {}}
    res, skipped = out["results"], out["skipped"]

    def attempt(name, fn):
        try:
            fn()
        except OohmgError as e:
            skipped[name] = str(e)

    state: dict = {}

    def render_stage():
        from ..render import Renderer
        for size in (64, 224):
            r = Renderer(image_size=size)
            s = _median_seconds(lambda: r.render(poses, progress=False), repeats)
            res[f"render_5views_{size}px_poses_per_s"] = n_poses / s

    def torch_render_stage():
        from ..render_torch import TorchRenderer
        r = TorchRenderer(image_size=64)
        res["render_5views_64px_torch_poses_per_s"] = batch / _median_seconds(lambda: r.render(many[:batch]), repeats)

    def teacher_stage():
        from ..teacher import load_teacher
        t = state["teacher"] = load_teacher("mini")
        s = _median_seconds(lambda: t.original_pipeline(poses), repeats)
        res["original_pipeline_poses_per_s"] = n_poses / s
        s = _median_seconds(lambda: t.original_pipeline(many[:batch], renderer="torch"), repeats)
        res["original_pipeline_torch_poses_per_s"] = batch / s

    def tpa_stage():
        from ..tpa import load_tpa
        tpa = state["tpa"] = load_tpa()
        with torch.no_grad():  # the same axis-angle poses the pipeline renders; TPA converts them to 6D
            s = _median_seconds(lambda: tpa.encode_pose(many[:tpa_batch]), repeats)
        res["tpa_poses_per_s"] = tpa_batch / s

    def t2p_stage():
        from ..text2pose import load_text2pose
        g = state["t2p"] = load_text2pose()
        texts = _fresh_texts()
        res["text_to_pose_ms"] = 1000 * _median_seconds(lambda: g.generate([next(texts)]), repeats)

    def vposer_stage():
        from .baselines import VPoserOptimize
        from ..prior import load_prior
        opt = VPoserOptimize(state["tpa"], load_prior())
        texts = _fresh_texts()
        res["vposer_optimize_ms"] = 1000 * _median_seconds(lambda: opt.generate([next(texts)]), repeats)
        res["vposer_optimize_steps"] = opt.last_run.steps
        # Through the differentiable original pipeline (the paper's baseline: CLIP through a renderer): a
        # render and an image tower per step, run to convergence (or pipeline_steps) and timed once.
        limit = {} if pipeline_steps is None else {"steps": pipeline_steps}
        opt = VPoserOptimize(state["tpa"], load_prior(), objective="pipeline", **limit)
        res["vposer_optimize_pipeline_ms"] = 1000 * _median_seconds(lambda: opt.generate([next(texts)]), 1)
        res["vposer_optimize_pipeline_steps"] = opt.last_run.steps

    def motion_stage():
        from .baselines import Interpolation
        from ..motion import load_motion_model
        from ..text2motion import text_to_motion
        model, g = load_motion_model(), state["t2p"].generate
        texts = _fresh_texts()
        res["text_to_motion_ms"] = 1000 * _median_seconds(
            lambda: text_to_motion(next(texts), T=frames, generator=g, model=model), repeats)
        # 30 s at the model's 20 fps, window by window (time linear in the length)
        res["text_to_motion_30s_ms"] = 1000 * _median_seconds(
            lambda: text_to_motion(next(texts), T=601, generator=g, model=model), repeats)
        interp = Interpolation()
        res["interpolation_ms"] = 1000 * _median_seconds(lambda: interp.generate_motion(next(texts), frames), repeats)

    attempt("render", render_stage)
    attempt("render_torch", torch_render_stage)
    attempt("original_pipeline", teacher_stage)
    attempt("tpa", tpa_stage)
    attempt("text_to_pose", t2p_stage)
    if "tpa" in state:
        attempt("vposer_optimize", vposer_stage)
    if "t2p" in state:
        attempt("text_to_motion", motion_stage)

    r = out["ratios"]
    if "tpa_poses_per_s" in res and "original_pipeline_poses_per_s" in res:
        r["tpa_speedup_over_original_pipeline"] = res["tpa_poses_per_s"] / res["original_pipeline_poses_per_s"]
    for name, torch_key, gl_key in (("torch_render_speedup_over_pyrender", "render_5views_64px_torch_poses_per_s",
                                     "render_5views_64px_poses_per_s"),
                                    ("torch_pipeline_speedup_over_pyrender", "original_pipeline_torch_poses_per_s",
                                     "original_pipeline_poses_per_s")):
        if torch_key in res and gl_key in res:
            r[name] = res[torch_key] / res[gl_key]
    if "text_to_pose_ms" in res and "vposer_optimize_ms" in res:
        r["generator_speedup_over_vposer_optimize"] = res["vposer_optimize_ms"] / res["text_to_pose_ms"]
    if "text_to_pose_ms" in res and "vposer_optimize_pipeline_ms" in res:  # a lower bound with pipeline_steps
        r["generator_speedup_over_vposer_optimize_pipeline"] = res["vposer_optimize_pipeline_ms"] / res["text_to_pose_ms"]
    if "text_to_motion_ms" in res and "interpolation_ms" in res:
        r["text_to_motion_over_interpolation_time"] = res["text_to_motion_ms"] / res["interpolation_ms"]
    return out


def format_report(rep: dict) -> str:
    lines = [f"oohmg-lite bench: {rep['settings']['n_poses']} poses, median of {rep['settings']['repeats']}, "
             f"torch {rep['machine']['torch']} on {rep['machine']['cpu_count']} CPUs "
             f"({rep['machine']['torch_threads']} threads)"]
    for k, v in rep["results"].items():
        lines.append(f"  {k:40s} {v:12.2f}")
    for k, v in rep["ratios"].items():
        lines.append(f"  {k:40s} {v:12.1f}x")
    for k, why in rep["skipped"].items():
        lines.append(f"  {k:40s} skipped: {why}")
    return "\n".join(lines)
