"""The experiments behind the supplementary's tables, re-measured with the kit's teacher (supp. Sec. 1, 2.3-2.5).

Each function trains what it needs from scratch on a ``steps`` budget, evaluates with the paper's metrics
(``metrics``) and returns plain rows (``list[dict]``, numbers and strings only), so that a notebook can
print them with :func:`markdown_table` and the CLI can write them as JSON (:func:`run_experiment`):

- :func:`lambda_l2_table` -- supplementary Table 1: the latent penalty ``lambda_L2 * mean(z^2)`` against
  the teacher ("CLIP") score, In-distrib. and TopK.
- :func:`text_vs_random` -- the main paper's Tab. 4 rows / supplementary Sec. 2.3: wordless training
  (Random), real texts (Text) and both (Random+Text), on texts of the kind Text trained on (*seen*) and on
  free-form paraphrases the captioner never writes (*unseen*).
- :func:`score_vs_tpa` -- supplementary Table 2: maximising the TPA score ("Score") against L_TPA with
  TPA checkpoints at different training stages (Sec. 2.5: Score degrades while TPA is unconverged).
- :func:`methods_table` -- the generator against the Matching / Optimize / VPoserOptimize baselines on
  every text-to-pose metric, with milliseconds per pose.
- :func:`completion_report` -- the motion model against interpolation on the whole held-out clips: per key
  gap errors, and realism statistics (acceleration, foot skating, jitter) next to the mocap's. No training.

Sizes come from an :class:`ExperimentConfig`: ``notebook()`` (each table in well under a minute or two
on two CPU cores: 200-step runs of a small generator), ``lite()`` (the CLI's long version) and
``paper()`` (the supplementary's sizes; a GPU's job). Runs are memoised within the process, so a run
that two tables share (e.g. Random + L_TPA at lambda_L2 = 0.1) trains once.

The teacher score is the *rendered* original pipeline of the kit's teacher (``metrics.teacher_score``),
never TPA's estimate: the generator was trained against TPA, so TPA would grade its own homework.
Its numbers differ in kind from the paper's CLIP scores (see ``PAPER`` and notebook 03).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..assets import atomic_write
from ..errors import OohmgError
from ..feet import CONTACT_HEIGHT_M  # a foot below it is on the floor: what feet.lock_feet keeps still
from ..motion_features import FPS
from ..skeleton import FEET, JOINT_INDEX, forward_kinematics

EXPERIMENTS = ("lambda", "text-vs-random", "score-vs-tpa", "methods", "completion", "paraphrases", "root-motion")

SEEN_TEXTS_SEED_OFFSET = 11  # seen_texts' draw of the training captions: a stream of its own

# The supplementary's numbers (BABEL texts, real CLIP ViT; AMASS poses), for side-by-side tables.
PAPER = {
    "lambda": {0.0: {"clip_score": 0.2711, "in_distrib": 0.0111, "top50": 0.7224},
               0.05: {"clip_score": 0.2702, "in_distrib": 0.0019, "top50": 0.7039},
               0.1: {"clip_score": 0.2694, "in_distrib": 0.0015, "top50": 0.6711},
               0.15: {"clip_score": 0.2689, "in_distrib": 0.0012, "top50": 0.6446}},
    "score_vs_tpa": {"iterations": ("1e4", "1e5", "1e6"),
                     "score": (0.2491, 0.2524, 0.2620), "tpa": (0.2557, 0.2613, 0.2601)},
}


@dataclass
class ExperimentConfig:
    """Sizes of the experiments. The generator's architecture and optimiser are those of
    ``text2pose.Text2PoseConfig`` with the fields below overriding them; each run is ``steps`` steps."""
    steps: int = 200                # generator steps per run (CosineAnnealingLR over them)
    batch_size: int = 256
    hidden: int = 128
    blocks: int = 2
    lr: float = 3e-3
    n_texts: int = 32               # texts per evaluation set (rendered: ~25 poses/s)
    caption_poses: int = 1000       # text modes train on captions of this many bank poses (0: all)
    captions_per_pose: int = 2
    tpa_steps: tuple = (30, 300)    # score_vs_tpa: short TPA runs (bank poses only), beside the shipped TPA
    cycle: str = "quick"            # metrics.CycleConfig preset of the methods table's Cycle loss
    optimize_steps: int = 300       # Adam steps of Optimize / VPoserOptimize (they stop earlier if converged)
    ks: tuple = (1, 5, 10)
    seed: int = 0
    threads: int = 1                # one thread: two on a busy 2-core machine were 10x slower, not faster

    @classmethod
    def notebook(cls) -> "ExperimentConfig":
        """Each table in about a minute on two CPU cores."""
        return cls()

    @classmethod
    def lite(cls) -> "ExperimentConfig":
        """The CLI's long version: the lite generator (``Text2PoseConfig.lite()`` sizes), 1000 steps a run,
        every bank pose's captions, 56 texts; about 20 minutes on one CPU core."""
        return cls(steps=1000, hidden=256, blocks=4, lr=1e-3, n_texts=56, caption_poses=0, captions_per_pose=4,
                   tpa_steps=(300, 3000), cycle="lite", optimize_steps=1000)

    @classmethod
    def paper(cls) -> "ExperimentConfig":
        """The supplementary's sizes (1e6 generator steps of batch 1024, hidden 1024, 6 blocks): a GPU's job."""
        return cls(steps=1_000_000, batch_size=1024, hidden=1024, blocks=6, lr=1e-3, n_texts=56, caption_poses=0,
                   captions_per_pose=4, tpa_steps=(10_000, 100_000), cycle="paper", optimize_steps=1000, threads=0)

    @classmethod
    def quick(cls) -> "ExperimentConfig":
        """Seconds: tests."""
        return cls(steps=4, batch_size=16, hidden=32, blocks=1, n_texts=6, caption_poses=12, captions_per_pose=1,
                   tpa_steps=(3,), cycle="tiny", optimize_steps=3)


def _config(config) -> ExperimentConfig:
    if config is None:
        return ExperimentConfig.notebook()
    if isinstance(config, str):
        if config not in ("notebook", "lite", "paper", "quick"):
            raise OohmgError(f"unknown experiment config {config!r}: use 'notebook', 'lite' or 'paper'")
        return getattr(ExperimentConfig, config)()
    if not isinstance(config, ExperimentConfig):
        raise OohmgError(f"config must be an ExperimentConfig or a preset name, got {type(config).__name__}")
    return config


# ----------------------------------------------------------------------------------------------------
# Texts

def unseen_texts(n: int | None = None) -> tuple[list[str], list[str]]:
    """Free-form paraphrases the captioner never writes (the shipped asset ``texts/paraphrases.jsonl``,
    :func:`retrieval.load_paraphrases`) and the concept each one names: ``(texts, concepts)``; ``n`` of the
    56, evenly spaced so every concept keeps a text."""
    from .retrieval import load_paraphrases

    rows = load_paraphrases()
    if n is not None and n < len(rows):
        rows = [rows[i] for i in np.linspace(0, len(rows) - 1, n).round().astype(int)]
    return [r["text"] for r in rows], [r["concept"] for r in rows]


def training_captions(config=None, bank=None) -> list[str]:
    """The real texts of the "text" modes: automatic captions (``captions.captions``) of the first
    ``caption_poses`` bank poses, ``captions_per_pose`` seeds each (``text2pose.caption_texts``)."""
    from ..text2pose import caption_texts

    c = _config(config)
    if bank is None:
        from ..teacher import load_bank
        bank = load_bank()
    poses = bank.poses if c.caption_poses <= 0 else bank.poses[:c.caption_poses]
    return caption_texts(poses, c.captions_per_pose, c.seed)


def seen_texts(config=None, bank=None) -> list[str]:
    """``n_texts`` of the text modes' own training captions (seeded): texts "seen" by Text and Random+Text."""
    c = _config(config)
    texts = training_captions(c, bank)
    g = torch.Generator().manual_seed(c.seed + SEEN_TEXTS_SEED_OFFSET)
    return [texts[i] for i in torch.randperm(len(texts), generator=g)[:c.n_texts].tolist()]


# ----------------------------------------------------------------------------------------------------
# Training (memoised) and evaluation

_RUNS: dict = {}


def clear_cache() -> None:
    """Forget the memoised runs (``train_generator``) and short TPAs (``short_tpa``)."""
    _RUNS.clear()


def generator_config(config=None, mode: str = "random", loss: str = "tpa", lambda_l2: float = 0.1,
                     steps: int | None = None):
    """The ``text2pose.Text2PoseConfig`` of one run: lite's architecture overridden by the experiment's sizes,
    with the paper's one proposal per text and the paper's loss, without the Matching pull and with the network's
    own answer, unrefined (these runs are the paper's ablations; the shipped generator's proposals, pull and steps
    of TPA are measured by the ``paraphrases`` experiment and notebook 03, sections 9-11)."""
    from ..text2pose import Text2PoseConfig

    c = _config(config)
    steps = c.steps if steps is None else int(steps)
    if steps < 1:
        raise OohmgError(f"steps must be >= 1, got {steps}")
    return dataclasses.replace(Text2PoseConfig.lite_without_pull(), hidden=c.hidden, blocks=c.blocks, heads=1,
                               epochs=1, iters_per_epoch=steps, batch_size=c.batch_size, lr=c.lr, seed=c.seed,
                               threads=c.threads, mode=mode, loss=loss, lambda_l2=float(lambda_l2)).check()


def train_generator(config=None, mode: str = "random", loss: str = "tpa", lambda_l2: float = 0.1,
                    steps: int | None = None, tpa=None, texts: list[str] | None = None, progress: bool = False):
    """Train one generator (``text2pose.train_text2pose``) or return the same run made earlier in this process.

    tpa: default the shipped one; texts: the text modes' training texts (default ``training_captions``).
    Returns the model (eval mode) with ``.report`` and ``.history``.
    """
    from ..text2pose import train_text2pose
    from ..tpa import load_tpa

    c = _config(config)
    cfg = generator_config(c, mode, loss, lambda_l2, steps)
    tpa = load_tpa() if tpa is None else tpa
    if mode != "random" and texts is None:
        texts = training_captions(c)
    key = (json.dumps(dataclasses.asdict(cfg), sort_keys=True), id(tpa),
           None if mode == "random" else hashlib.sha256("\n".join(texts).encode()).hexdigest())
    if key not in _RUNS:
        _RUNS[key] = (tpa, train_text2pose(cfg, tpa=tpa, texts=None if mode == "random" else list(texts),
                                           progress=progress, evaluate=False))  # tpa kept: its id stays unique
    return _RUNS[key][1]


def evaluate_poses(poses: torch.Tensor, text_feats: torch.Tensor, teacher=None, prior=None, ks=(1, 5, 10),
                   concepts: list[str] | None = None) -> dict:
    """The paper's pose metrics of ``poses (N, 24, 3)`` generated for ``text_feats (N, D)``.

    ``teacher_score``: mean cos(text, rendered pipeline feature of its pose) (the paper's CLIP score);
    ``teacher_score_shuffled``: the same against the next text's pose (what a pose unrelated to its text
    gets: the score's floor on this set); ``in_distrib``: the prior's reconstruction error (metres);
    ``top{K}``: CLIP-R-precision among the N poses (chance K / N); with ``concepts`` (one per text):
    ``concept_acc``, the fraction of poses that show their text's concept by the captioner's rules.
    """
    from . import metrics
    from ..captions import concepts as pose_concepts

    if teacher is None:
        from ..teacher import load_teacher
        teacher = load_teacher()
    if prior is None:
        from ..prior import load_prior
        prior = load_prior()
    s = metrics.teacher_score(None, poses, teacher, text_feats=text_feats)
    roll = torch.roll(torch.arange(len(poses)), 1)
    out = {"teacher_score": s.mean,
           "teacher_score_shuffled": float((s.text_feats * s.pose_feats[roll]).sum(-1).mean()),
           "in_distrib": metrics.in_distrib(poses, prior)}
    out.update(metrics.topk_r_precision(s.text_feats, s.pose_feats, ks))
    if concepts is not None:
        found = pose_concepts(forward_kinematics(poses))
        out["concept_acc"] = float(np.mean([c in f for c, f in zip(concepts, found)]))
    return out


def _rounded(row: dict, digits: int = 4) -> dict:
    return {k: (round(v, digits) if isinstance(v, float) else v) for k, v in row.items()}


def _encode(texts: list[str]) -> torch.Tensor:
    from ..tpa import load_tpa
    return load_tpa().encode_text(list(texts)).float()


# ----------------------------------------------------------------------------------------------------
# The tables

def lambda_l2_table(lambdas=(0.0, 0.05, 0.1, 0.15), steps: int | None = None, texts: list[str] | None = None,
                    config=None) -> list[dict]:
    """Supplementary Table 1: one wordless generator (Random + L_TPA) per ``lambda_L2``.

    texts: the evaluation texts (default ``unseen_texts(n_texts)``). A row per lambda: ``lambda_l2``, the
    metrics of :func:`evaluate_poses`, the final training ``l2`` (mean z^2), ``train_s``, and the
    paper's numbers (``paper_clip_score``, ``paper_in_distrib``, ``paper_top50``) where it has them.
    """
    c = _config(config)
    if not lambdas:
        raise OohmgError("lambdas is empty")
    if texts is None:
        texts, _ = unseen_texts(c.n_texts)
    tf = _encode(texts)
    rows = []
    for lam in lambdas:
        if lam < 0:
            raise OohmgError(f"lambda_l2 must be >= 0, got {lam}")
        model = train_generator(c, "random", "tpa", lam, steps)
        row = {"lambda_l2": float(lam), **evaluate_poses(model.generate(tf), tf, ks=c.ks),
               "train_l2": model.report["final_l2"], "train_s": model.report["train_s"]}
        paper = PAPER["lambda"].get(round(float(lam), 4))
        if paper:
            row.update({f"paper_{k}": v for k, v in paper.items()})
        rows.append(_rounded(row))
    return rows


def text_vs_random(steps: int | None = None, seen: list[str] | None = None,
                   unseen: tuple[list[str], list[str]] | list[str] | None = None, config=None,
                   modes=("random", "text", "random+text")) -> list[dict]:
    """Random vs Text vs Random+Text (all with L_TPA and lambda_L2 = 0.1), on seen and unseen texts.

    seen: texts of the kind the text modes trained on (default ``seen_texts``: some of their own training
    captions); unseen: free-form texts, optionally with their concepts (default ``unseen_texts(n_texts)``).
    A row per mode: ``seen_*`` and ``unseen_*`` teacher score, its shuffled floor, Top5 (or the largest K)
    and In-distrib., ``unseen_concept_acc`` when the concepts are known.
    """
    c = _config(config)
    seen = seen_texts(c) if seen is None else list(seen)
    if unseen is None:
        unseen = unseen_texts(c.n_texts)
    u_texts, u_concepts = (unseen if isinstance(unseen, tuple) else (list(unseen), None))
    sets = {"seen": (seen, None, _encode(seen)), "unseen": (u_texts, u_concepts, _encode(u_texts))}
    k = 5 if 5 in c.ks else max(c.ks)
    rows = []
    for mode in modes:
        model = train_generator(c, mode, "tpa", 0.1, steps)
        row = {"mode": mode}
        for name, (_, cons, tf) in sets.items():
            m = evaluate_poses(model.generate(tf), tf, ks=c.ks, concepts=cons)
            row[f"{name}_teacher_score"] = m["teacher_score"]
            row[f"{name}_shuffled"] = m["teacher_score_shuffled"]
            row[f"{name}_top{k}"] = m[f"top{k}"]
            row[f"{name}_in_distrib"] = m["in_distrib"]
            if "concept_acc" in m:
                row[f"{name}_concept_acc"] = m["concept_acc"]
        row["train_texts"] = model.report["texts"]
        rows.append(_rounded(row))
    return rows


def short_tpa(steps: int, config=None):
    """A TPA distilled for only ``steps`` steps (``tpa.train_tpa``: lite sizes, bank poses only, so nothing
    new is rendered), memoised; its held-out cosine to the pipeline is in ``.report["val_bank_cos"]``."""
    from ..tpa import TPAConfig, train_tpa

    c = _config(config)
    cfg = dataclasses.replace(TPAConfig.lite(), steps=int(steps), n_prior=0, n_perturbed=0, n_concept=0,
                              n_generated=0, seed=c.seed, threads=c.threads)
    key = ("tpa", json.dumps(dataclasses.asdict(cfg), sort_keys=True))
    if key not in _RUNS:
        _RUNS[key] = train_tpa(cfg, progress=False)
    return _RUNS[key]


def score_vs_tpa(steps: int | None = None, tpa_checkpoints=None, texts: list[str] | None = None,
                 config=None) -> list[dict]:
    """Supplementary Table 2: Text + Score against Text + L_TPA, each trained against TPAs of different stages.

    tpa_checkpoints: a list of TPA step counts (:func:`short_tpa`), TPA models, weight paths, or
    ``"shipped"`` (``tpa.load_tpa()``); default ``config.tpa_steps`` then ``"shipped"``. texts: the
    evaluation texts (default ``unseen_texts(n_texts)``). A row per TPA: its ``tpa`` label, ``tpa_steps``,
    ``tpa_val_cos`` (held-out cosine to the pipeline: how converged it is), the teacher score of each
    loss (``text_score`` / ``text_l_tpa``) and its shuffled floor, and the paper's numbers for the same
    rank of stage (1e4 / 1e5 / 1e6 iterations).
    """
    from ..tpa import TPA, load_tpa

    c = _config(config)
    if tpa_checkpoints is None:
        tpa_checkpoints = [*c.tpa_steps, "shipped"]
    if texts is None:
        texts, _ = unseen_texts(c.n_texts)
    tf = _encode(texts)
    captions = training_captions(c)
    rows = []
    for i, ck in enumerate(tpa_checkpoints):
        if isinstance(ck, TPA):
            tpa, label = ck, "given"
        elif ck == "shipped":
            tpa, label = load_tpa(), "shipped"
        elif isinstance(ck, int) and not isinstance(ck, bool):
            tpa, label = short_tpa(ck, c), f"{ck} steps"
        elif isinstance(ck, (str, Path)):
            tpa, label = load_tpa(ck), Path(ck).name
        else:
            raise OohmgError(f"tpa_checkpoints[{i}] must be a step count, a TPA, a path or 'shipped', got {ck!r}")
        row = {"tpa": label, "tpa_steps": int(tpa.report.get("steps", 0)) if getattr(tpa, "report", None) else None,
               "tpa_val_cos": (tpa.report or {}).get("val_bank_cos") if hasattr(tpa, "report") else None}
        for loss, col in (("score", "text_score"), ("tpa", "text_l_tpa")):
            model = train_generator(c, "text", loss, 0.1, steps, tpa=tpa, texts=captions)
            m = evaluate_poses(model.generate(tf), tf, ks=c.ks)
            row[col] = m["teacher_score"]
            row[f"{col}_shuffled"] = m["teacher_score_shuffled"]
        if i < 3 and len(tpa_checkpoints) <= 3:
            j = i + 3 - len(tpa_checkpoints)
            row.update(paper_iterations=PAPER["score_vs_tpa"]["iterations"][j],
                       paper_text_score=PAPER["score_vs_tpa"]["score"][j],
                       paper_text_l_tpa=PAPER["score_vs_tpa"]["tpa"][j])
        rows.append(_rounded(row))
    return rows


def methods_table(texts: list[str] | None = None, generator=None, config=None, steps: int | None = None) -> list[dict]:
    """The generator against the baselines on every text-to-pose metric (``metrics.pose_metrics_table``).

    generator: a ``text2pose.TextToPose`` (default: the shipped wordless one when it is in the manifest,
    else a :func:`train_generator` run). A row per method: ``method``, ``teacher_score`` (the teacher score,
    rendered), ``in_distrib``, ``cycle_loss`` (held-out, ``metrics.cycle_loss``) and its ``cycle_floor``,
    ``top{K}``, ``ms_per_pose`` (generation alone, text encoding included, all N texts in one batch).
    """
    from . import metrics
    from .baselines import Matching, Optimize, VPoserOptimize
    from ..prior import load_prior
    from ..teacher import load_bank, load_teacher
    from ..tpa import load_tpa

    c = _config(config)
    if texts is None:
        texts, _ = unseen_texts(c.n_texts)
    teacher, prior, tpa = load_teacher(), load_prior(), load_tpa()
    if generator is None:
        from ..assets import read_manifest
        from ..text2pose import T2P_ASSET, load_text2pose
        generator = (load_text2pose() if T2P_ASSET in read_manifest()["files"] and steps is None
                     else train_generator(c, "random", "tpa", 0.1, steps))
    cycle = {"tiny": metrics.CycleConfig(hidden=16, steps=5, batch_size=8)}.get(c.cycle) or \
        getattr(metrics.CycleConfig, c.cycle)()
    methods = {"Ours (Random+L_TPA)": generator.generate,
               "Matching": Matching(teacher, load_bank()).generate,
               "Optimize": Optimize(tpa, steps=c.optimize_steps).generate,
               "VPoserOptimize": VPoserOptimize(tpa, prior, steps=c.optimize_steps).generate}
    threads = torch.get_num_threads()
    if c.threads > 0:
        torch.set_num_threads(c.threads)
    try:
        table = metrics.pose_metrics_table(methods, list(texts), teacher, prior, ks=c.ks, cycle=cycle)
    finally:
        torch.set_num_threads(threads)
    return [_rounded({"method": name, **row}) for name, row in table.items()]


# ----------------------------------------------------------------------------------------------------
# Printing and the CLI's long version

# ------------------------------------------------------------------------------------ motion completion


def realism_stats(joints: list[torch.Tensor], fps: float = FPS) -> dict:
    """Realism of motions ``[(T_i, 24, 3)]`` world joints, pooled over frames:

    - ``accel_*``: per-frame mean joint acceleration (m/s^2, second differences) -- mean, median, p95, max;
    - ``foot_skating_m_s``: mean horizontal speed of a foot while it is on the floor (both frames below
      ``CONTACT_HEIGHT_M``), and ``foot_contact_fraction``, how often a foot is on it;
    - ``jitter_m_s3``: mean joint jerk (third differences), what high-frequency shaking adds to.
    """
    acc, jerk, skate, contact = [], [], [], []
    for j in joints:
        j = j.double()
        if len(j) < 4:
            continue
        acc.append((j[2:] - 2 * j[1:-1] + j[:-2]).norm(dim=-1).mean(-1) * fps ** 2)
        jerk.append((j[3:] - 3 * j[2:-1] + 3 * j[1:-2] - j[:-3]).norm(dim=-1).mean(-1) * fps ** 3)
        f = j[:, list(FEET)]
        on = (f[1:, :, 1] < CONTACT_HEIGHT_M) & (f[:-1, :, 1] < CONTACT_HEIGHT_M)
        v = (f[1:, :, [0, 2]] - f[:-1, :, [0, 2]]).norm(dim=-1) * fps
        skate.append(v[on])
        contact.append(on.flatten().double())
    a, k, sk, c = torch.cat(acc), torch.cat(jerk), torch.cat(skate), torch.cat(contact)
    return {"accel_mean_m_s2": float(a.mean()), "accel_median_m_s2": float(a.median()),
            "accel_p95_m_s2": float(a.quantile(0.95)), "accel_max_m_s2": float(a.max()),
            "foot_skating_m_s": float(sk.mean()) if len(sk) else float("nan"),
            "foot_contact_fraction": float(c.mean()), "jitter_m_s3": float(k.mean()), "frames": int(len(a) + 2 * len(acc))}


def heldout_clips(model=None, trained: bool = False) -> tuple[list[str], list[torch.Tensor]]:
    """The motion model's held-out clips (``config.val_clips``) and their mirrors, whole, at its fps:
    names and ``(T, 136)`` features. ``trained=True``: the other clips instead, those it learnt from."""
    from .. import data
    from ..motion import load_motion_model, to_features
    model = model or load_motion_model()
    c = model.config
    names, feats = [], []
    chosen = [n for n in data.list_clips() if n not in c.val_clips] if trained else list(c.val_clips)
    for clip in data.load_clips(chosen):
        for cc in (clip, data.mirror_clip(clip)):
            r = data.resample(cc, c.fps)
            names.append(cc.name)
            feats.append(to_features(r.pose, r.trans, c.fps))
    return names, feats


@torch.no_grad()
def completion_report(model=None, gaps=(5, 10, 20, 30), trained: bool = False) -> dict:
    """The motion model against interpolation on the whole held-out clips and their mirrors (issue 10,
    supplementary Sec. 1's "pretrained motion generator" as a completer): a key frame every ``gap`` frames
    and the last, the body (21 joints and root tilt) known there, latent 0; longer clips window by window
    (``motion.complete_long``). Errors are ``motion.body_error`` (mean per-joint position error of the body
    without its root, metres) over the frames that are not keys, pooled over clips.

    Two baselines, so that what the model's base buys is told from what its learned residual buys:
    ``interpolation_m`` (linear, what the generator's residual starts from unless ``cubic_base``) and
    ``cubic_m`` (Catmull-Rom through the same keys, ``motion.interpolate_known(cubic=True)``).
    ``model_key_m``: the model's error at the keys themselves (0 when it reproduces its prompt).
    ``trained=True``: the same test on the clips the model was trained on (at speed 1): what it learnt,
    against what it carries to motions it never saw.

    Returns ``{"rows": [{"gap", "model_m", "interpolation_m", "cubic_m", "model_over_interpolation",
    "model_key_m", "frames"}], "realism": {"mocap": ..., "gap<g>": {"model": ..., "interpolation": ...,
    "cubic": ...}}, "clips": [...]}`` (``realism_stats`` of the world joints; the baselines interpolate the
    root channels too).
    """
    from ..motion import (body_error, complete_long, feature_joints, frame_mask_to_features,
                         interpolate_known, lerp_feature_keys, load_motion_model)
    model = model or load_motion_model()
    fps = model.config.fps
    names, clips = heldout_clips(model, trained)
    rows, realism = [], {"mocap": realism_stats([feature_joints(f, fps) for f in clips], fps)}
    for g in gaps:
        err = {"model": [], "interpolation": [], "cubic": [], "key": []}
        joints = {"model": [], "interpolation": [], "cubic": []}
        for f in clips:
            T = len(f)
            keys = sorted(set(range(0, T, int(g))) | {T - 1})
            fm = torch.zeros(T, dtype=torch.bool)
            fm[keys] = True
            made = {"model": complete_long(model, f[None], frame_mask_to_features(fm[None]))[0],
                    "interpolation": lerp_feature_keys(f, keys),
                    "cubic": interpolate_known(f[None], fm[None, :, None].expand(1, T, f.shape[-1]), cubic=True)[0][0]}
            for k, pred in made.items():
                e = body_error(pred, f)
                err[k].append(e[~fm])
                joints[k].append(feature_joints(pred, fps))
            err["key"].append(body_error(made["model"], f)[fm])
        m, i, c, k = (float(torch.cat(err[n]).mean()) for n in ("model", "interpolation", "cubic", "key"))
        rows.append({"gap": int(g), "model_m": m, "interpolation_m": i, "cubic_m": c,
                     "model_over_interpolation": m / i, "model_key_m": k,
                     "frames": int(sum(len(e) for e in err["model"]))})
        realism[f"gap{g}"] = {n: realism_stats(j, fps) for n, j in joints.items()}
    return {"rows": rows, "realism": realism, "clips": names,
            "metric": "mean per-joint body position error (m) at the frames between keys (model_key_m: at the "
                      "keys); latent 0"}


def clip_root_speeds(still_m_s: float = 0.2) -> list[dict]:
    """What the motion data says about root motion (issue 10, section 2): per shipped clip, its length (s),
    the mean horizontal root speed (m/s), the fraction of frames slower than ``still_m_s`` and the net
    distance travelled (m). A model can learn "a held pose stays put" only from clips that hold still."""
    from .. import data
    from ..motion import VEL, to_features
    rows = []
    for name in data.list_clips():
        c = data.resample(data.load_clip(name), FPS)
        speed = to_features(c.pose, c.trans, FPS)[:, VEL].norm(dim=-1)
        rows.append({"clip": name, "seconds": len(speed) / FPS, "mean_speed_m_s": float(speed.mean()),
                     "still_fraction": float((speed < still_m_s).float().mean()),
                     "net_travel_m": float((c.trans[-1, [0, 2]] - c.trans[0, [0, 2]]).norm())})
    return rows


MOTION_PROMPTS = "texts/motion_prompts_heldout.jsonl"
HOLD_RADIUS_M = 0.5          # issue 10: a held pose keeps its pelvis this close to where it started
WALK_MIN_SWAPS = 8           # ... and a locomotion text, over 15 s, swaps its lead foot this often
WALK_MIN_TRAVEL_M = 3.0      # ... and travels this far


def load_motion_prompts(path=MOTION_PROMPTS) -> list[dict]:
    """The held-out motion texts: JSON lines ``{"text", "kind"}``, kind ``"hold"`` (a pose to hold) or
    ``"locomotion"`` (walk, run, stroll, march, jog, ...), written by hand without the captioner in view."""
    from .retrieval import read_text_rows
    rows = read_text_rows(path, ("text", "kind"), "motion prompt file")
    for n, r in enumerate(rows, 1):
        if r["kind"] not in ("hold", "locomotion"):
            raise OohmgError(f"{path}, row {n}: kind must be 'hold' or 'locomotion', got {r['kind']!r}")
    return rows


def lead_swaps(joints: torch.Tensor, margin: float = 0.03) -> int:
    """How often the feet swap which one is ahead (by more than ``margin`` m) along the pelvis's travel:
    ``(T, 24, 3)`` world joints -> a count. A walk swaps about twice a second; a glide or a hold, hardly."""
    ahead = joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]
    ahead = ahead / ahead.norm().clamp_min(1e-6)
    lead = (joints[:, JOINT_INDEX["left_ankle"], [0, 2]] - joints[:, JOINT_INDEX["right_ankle"], [0, 2]]) @ ahead
    side = torch.sign(lead[lead.abs() > margin])
    return int((side[1:] != side[:-1]).sum())


def root_motion_stats(joints: torch.Tensor, fps: float = FPS) -> dict:
    """Where a motion's pelvis goes: ``(T, 24, 3)`` world joints -> ``max_drift_m`` (the farthest it gets
    from its start along the floor), ``travel_m`` (start to end), ``lead_swaps``, ``foot_skating_m_s`` and
    ``floor_m``, the median height of the lowest joint (negative: the body sinks into the floor)."""
    xz = joints[:, 0, [0, 2]]
    return {"max_drift_m": float((xz - xz[0]).norm(dim=-1).max()), "travel_m": float((xz[-1] - xz[0]).norm()),
            "lead_swaps": lead_swaps(joints), "foot_skating_m_s": realism_stats([joints], fps)["foot_skating_m_s"],
            "floor_m": float(joints[..., 1].amin(-1).median())}


def root_motion_report(model=None, generator=None, seconds: float = 15.0, root_path: bool = True,
                       fix_feet: bool = True) -> dict:
    """Issue 10, section 2, on the held-out motion texts (``load_motion_prompts``): ``seconds``-long motions
    (``text2motion.text_to_motion``), each judged on its pelvis and feet (``root_motion_stats``). A hold
    passes when its pelvis stays within ``HOLD_RADIUS_M`` of its start; a locomotion text when it swaps its
    lead foot at least ``WALK_MIN_SWAPS`` times and travels at least ``WALK_MIN_TRAVEL_M`` (both scaled to
    15 s). Foot skating and the lowest joint's height stand beside the mocap's own (every clip,
    ``realism_stats``). Counts come with their 95 % Wilson intervals. fix_feet: see
    ``text2motion.generate_motion`` (False: the model's own height and legs)."""
    from .. import data
    from ..motion import load_motion_model
    from ..text2motion import text_to_motion
    from .heldout import wilson
    model = model or load_motion_model()
    fps = model.config.fps
    rows = load_motion_prompts()
    T = int(round(seconds * fps)) + 1
    motions = text_to_motion([r["text"] for r in rows], T=T, generator=generator, model=model, root_path=root_path,
                             fix_feet=fix_feet)
    scale = seconds / 15.0
    out_rows = []
    for r, m in zip(rows, motions):
        st = root_motion_stats(m.joints(), fps)
        ok = (st["max_drift_m"] <= HOLD_RADIUS_M if r["kind"] == "hold" else
              st["lead_swaps"] >= WALK_MIN_SWAPS * scale and st["travel_m"] >= WALK_MIN_TRAVEL_M * scale)
        out_rows.append({**r, **{k: round(v, 4) if isinstance(v, float) else v for k, v in st.items()}, "pass": bool(ok)})
    summary = {}
    for kind in ("hold", "locomotion"):
        sel = [x for x in out_rows if x["kind"] == kind]
        k, n = sum(x["pass"] for x in sel), len(sel)
        lo, hi = wilson(k, n)
        summary[kind] = {"passed": k, "n": n, "ci95": [round(lo, 3), round(hi, 3)],
                         "foot_skating_m_s": round(sum(x["foot_skating_m_s"] for x in sel) / n, 4),
                         "floor_m": round(sum(x["floor_m"] for x in sel) / n, 4)}
    clips = [forward_kinematics(c.pose, c.trans) for c in (data.resample(cl, fps) for cl in data.load_clips())]
    mocap = [realism_stats([j], fps)["foot_skating_m_s"] for j in clips]
    mocap = [v for v in mocap if v == v]  # clips whose feet never rest on the floor have no skating
    summary["mocap_foot_skating_m_s"] = {"min": round(min(mocap), 4), "max": round(max(mocap), 4),
                                         "mean": round(sum(mocap) / len(mocap), 4)}
    floor = [float(j[..., 1].amin(-1).median()) for j in clips]
    summary["mocap_floor_m"] = {"min": round(min(floor), 4), "max": round(max(floor), 4),
                                "mean": round(sum(floor) / len(floor), 4)}
    return {"seconds": seconds, "root_path": root_path, "fix_feet": fix_feet, "rows": out_rows, "summary": summary,
            "criteria": f"hold: pelvis within {HOLD_RADIUS_M} m of its start; locomotion: >= {WALK_MIN_SWAPS} "
                        f"lead swaps and >= {WALK_MIN_TRAVEL_M} m per 15 s"}


def count_cell(fraction: float, n: int) -> str:
    """A fraction of ``n`` texts (a TopK, a concept accuracy) -> ``"13/16 [0.57, 0.93]"``: the count and its
    95 % Wilson interval (``heldout.wilson``). Where ties made the count an expectation (``metrics.topk_r_precision``
    and ``motion_topk`` break ties at random in expectation) it keeps one decimal: ``"2.9/32 [...]"``."""
    from .heldout import wilson

    k = float(fraction) * n
    if abs(k - round(k)) <= 5e-5 * n:   # a whole count, up to the 4 decimals rows are rounded to
        k = round(k)
    lo, hi = wilson(k, n)
    return f"{k if isinstance(k, int) else round(k, 1)}/{n} [{lo:.2f}, {hi:.2f}]"


def markdown_table(rows: list[dict], columns: list[str] | None = None, digits: int = 4,
                   counts: dict[str, int] | None = None) -> str:
    """Rows of plain dicts -> a GitHub markdown table (columns: the union of the rows' keys, in order).

    digits: decimals of the floats; counts: ``{column: n}``, columns of fractions of ``n`` texts, printed
    as a count with its interval (:func:`count_cell`) instead of a fraction.
    """
    if not rows:
        raise OohmgError("no rows to print")
    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    counts = counts or {}

    def cell(k, v):
        if v is None:
            return ""
        if k in counts and isinstance(v, (int, float)):
            return count_cell(v, counts[k])
        if isinstance(v, float):
            return f"{v:.{digits}f}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(cell(k, r.get(k)) for k in columns) + " |" for r in rows]
    return "\n".join(lines)


def run_experiment(name: str, config="lite", out: str | Path | None = None, progress: bool = True) -> dict:
    """Run one experiment (``name`` in ``EXPERIMENTS``, or ``"all"``) at a preset and return
    ``{"experiment", "config", "preset", "rows", "seconds", "command"}`` (for "all": ``rows`` is a dict by
    experiment); ``out``: also write it as JSON. ``python -m oohmg_lite experiment NAME --config lite --json OUT``.
    """
    names = EXPERIMENTS if name == "all" else (name,)
    if any(n not in EXPERIMENTS for n in names):
        raise OohmgError(f"unknown experiment {name!r}: use one of {EXPERIMENTS} or 'all'")
    preset = config if isinstance(config, str) else "custom"
    c = _config(config)
    fns = {"lambda": lambda: lambda_l2_table(config=c), "text-vs-random": lambda: text_vs_random(config=c),
           "score-vs-tpa": lambda: score_vs_tpa(config=c), "methods": lambda: methods_table(config=c)}
    extra = {}

    def completion():
        rep, seen = completion_report(), completion_report(trained=True)
        extra["completion"] = {"realism": rep["realism"], "clips": rep["clips"], "metric": rep["metric"],
                               "trained_clips": {"clips": seen["clips"], "rows": seen["rows"]}}
        return rep["rows"]
    fns["completion"] = completion

    def paraphrases():  # the held-out suite (heldout.py): the shipped models on a user's words
        from .heldout import paraphrase_report
        rep = paraphrase_report()
        extra["paraphrases"] = {"vs_matching": rep["vs_matching"]}
        return rep["rows"]
    fns["paraphrases"] = paraphrases

    def root_motion():  # issue 10 section 2: held poses stay, locomotion walks (15-s motions)
        rep = root_motion_report()
        extra["root-motion"] = {"summary": rep["summary"], "criteria": rep["criteria"], "seconds_of_motion": rep["seconds"]}
        return rep["rows"]
    fns["root-motion"] = root_motion
    clock = time.time()
    rows, seconds = {}, {}
    for n in names:
        t0 = time.time()
        rows[n] = fns[n]()
        seconds[n] = round(time.time() - t0, 1)
        if progress:
            # stderr: stdout is the CLI's JSON lines
            print(f"{n} ({seconds[n]} s)\n{markdown_table(rows[n])}\n", file=sys.stderr, flush=True)
    result = {"experiment": name, "preset": preset, "config": dataclasses.asdict(c),
              "rows": rows[name] if name != "all" else rows,
              "seconds": seconds[name] if name != "all" else {**seconds, "total": round(time.time() - clock, 1)},
              "command": f"python -m oohmg_lite experiment {name} --config {preset}"
                         + (f" --json {out}" if out is not None else ""),
              "torch_threads": c.threads, "torch": torch.__version__}
    if name in extra:
        result.update(extra[name])
    else:
        result.update(extra)
    if out is not None:
        text = json.dumps(result, indent=1) + "\n"
        atomic_write(Path(out), lambda tmp: Path(tmp).write_text(text))
    return result
