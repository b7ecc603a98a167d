"""How well the foundation model matches texts to poses: retrieval from the pose bank, measured.

OOHMG never trains on text-pose pairs; everything it learns comes from the foundation model's similarity
between a text feature and the *original pipeline* feature of a pose (supplementary Sec. 1: five renders,
CLIP's image encoder, "the average for the features as the features of the 3D pose"). Before building on
that similarity, notebook 01 checks what it knows. The measurements here:

* ``heldout_retrieval``: text->pose and pose->text R@1 / R@5 on the poses and captions ``teacher_train``
  held out (its own split, rebuilt from the config), the poses rendered afresh by ``original_pipeline``.
* ``paraphrase_accuracy``: top-1 retrieval from the pose bank for hand-written texts that no caption
  template produces (``assets/texts/paraphrases.jsonl``), each judged *geometrically*: the retrieved pose's
  joints must show the expected concept by the captioner's own rules (``captions.concepts``).
* ``concept_accuracy``: the same check grouped per concept, for any texts (the paraphrases, or the
  captioner's sentences about fresh single-concept poses, ``caption_texts_by_concept``).
* ``pipeline_rate``: the original pipeline's cost, poses per second (``python -m oohmg_lite bench`` puts
  it beside TPA's).

A retrieval is an arg-max of cosine similarities: every feature is a unit vector, so ``text @ poses.T``
is the "CLIP score" of each pair.
"""
from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from ..assets import asset_path, read_manifest
from ..errors import OohmgError
from ..skeleton import check_poses
from ..teacher import unit_features as _feats
from ..train import preset, recall_at

# The hand-written paraphrases: a shipped asset (hash-checked), which tests/data/paraphrases.jsonl links to.
PARAPHRASES = "texts/paraphrases.jsonl"


# ------------------------------------------------------------------------------------------------
# Recall on paired features, and the held-out split of the teacher's training
# ------------------------------------------------------------------------------------------------

def recall_at_k(text_feats: torch.Tensor, pose_feats: torch.Tensor, ks=(1, 5)) -> dict[str, float]:
    """Text i's right pose is pose i: ``(N, D)`` and ``(N, D)`` -> ``{"R@k": fraction of texts whose pose
    ranks in the top k of all N}``. Chance is ``k / N``. The ranking is ``train.recall_at``'s (ties broken
    at random, in expectation), the one the teacher's training report gives."""
    t, p = _feats(text_feats, "text_feats"), _feats(pose_feats, "pose_feats")
    if t.shape != p.shape:
        raise OohmgError(f"text_feats {tuple(t.shape)} and pose_feats {tuple(p.shape)} must pair row by row")
    ks = tuple(ks)
    if not ks or any(isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in ks):
        raise OohmgError(f"ks must be positive integers, got {ks}")
    return recall_at(t @ p.T, ks)


def heldout_set(config="lite") -> tuple[torch.Tensor, list[str], np.ndarray]:
    """The poses and captions ``teacher_train`` held out: ``(N, 24, 3)`` poses, N captions (each a string
    no training pose was given), N source labels. Rebuilt from the config (same seeds, same split), so no
    training cache is needed; a few seconds (the captioner runs over every training pose to know which
    strings it saw)."""
    from ..teacher_train import TeacherConfig, build_poses, make_captions, split

    config = preset(TeacherConfig, config, "teacher")
    poses, labels, partner = build_poses(config, partners=True)
    train_idx, val_idx = split(config, len(poses), partner)
    _, _, keep, texts = make_captions(config, poses, labels, train_idx, val_idx)
    rows = val_idx[np.asarray(keep, dtype=int)]
    return poses[rows], list(texts), labels[rows]


def _poses(poses, what: str = "poses") -> torch.Tensor:
    """``(N, 24, 3)`` axis-angle -> float32 CPU tensor, or OohmgError (``skeleton.check_poses``)."""
    return check_poses(poses, what).detach().float().cpu()


@torch.no_grad()
def pipeline_features(poses, teacher, batch_size: int = 64, renderer: str = "pyrender") -> torch.Tensor:
    """``(N, 24, 3)`` -> ``(N, D)`` unit features: the teacher's original pipeline (renders 5 views of every
    pose; ~25 poses/s with pyrender, ~400 with ``renderer="torch"``), in chunks of ``batch_size``, quietly
    (no progress bar). ``metrics`` re-exports it."""
    poses = _poses(poses)
    kw = {} if renderer == "pyrender" else {"renderer": renderer}
    feats = torch.cat([teacher.original_pipeline(poses[s:s + batch_size], batch_size=batch_size, **kw)
                       for s in range(0, len(poses), batch_size)])
    return _feats(feats, "pipeline features")


def heldout_retrieval(teacher, config="lite", max_poses: int | None = None, renderer: str = "pyrender") -> dict:
    """Held-out retrieval of the teacher's training (``teacher_train.evaluate``), reproduced from shipped
    weights: the held-out poses are rendered by ``original_pipeline`` and matched to their held-out captions.

    Returns ``{"n", "text->pose R@1", "text->pose R@5", "pose->text R@1", "pose->text R@5", "chance R@1",
    "chance R@5", "seconds"}``. ``max_poses`` takes an even subset (faster; chance rises as N falls);
    ``renderer="torch"`` renders with ``render_torch`` (~15x faster; the shipped lite teacher was trained
    on its renders). The training run's own figures are the manifest's ``val`` of ``teacher/mini.pt``.
    """
    t0 = time.perf_counter()
    poses, texts, _ = heldout_set(config)
    if max_poses is not None:
        if max_poses < 2:
            raise OohmgError(f"max_poses must be at least 2, got {max_poses}")
        pick = np.linspace(0, len(poses) - 1, num=min(max_poses, len(poses))).round().astype(int)
        poses, texts = poses[pick], [texts[i] for i in pick]
    txt = _feats(teacher.encode_text(texts), "text features")
    img = pipeline_features(poses, teacher, batch_size=256 if renderer == "torch" else 64, renderer=renderer)
    n = len(texts)
    out = {"n": n, **{f"text->pose {k}": v for k, v in recall_at(txt @ img.T).items()},
           **{f"pose->text {k}": v for k, v in recall_at(img @ txt.T).items()},
           "chance R@1": 1 / n, "chance R@5": min(1.0, 5 / n)}
    out["seconds"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------------
# Retrieval from the pose bank, judged by the pose's geometry
# ------------------------------------------------------------------------------------------------

def _check_bank(teacher, bank) -> None:
    if bank.features.shape[1] != teacher.dim or getattr(bank, "teacher", teacher.name) != teacher.name:
        raise OohmgError(f"the pose bank holds features of teacher {bank.teacher!r} ({bank.features.shape[1]}-d), "
                         f"not of {teacher.name!r} ({teacher.dim}-d): re-encode it first, "
                         f"bank.features = teacher.original_pipeline(bank.poses); bank.teacher = teacher.name")


@torch.no_grad()
def retrieve(teacher, bank, texts: list[str], k: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """Each text's ``k`` best bank poses: ``(M, k)`` cosine scores and ``(M, k)`` indices, best first."""
    _check_bank(teacher, bank)
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= len(bank):
        raise OohmgError(f"k must be an integer in 1..{len(bank)}, got {k!r}")
    top = (teacher.encode_text(texts) @ bank.features.T).topk(k, dim=-1)
    return top.values, top.indices


def shown_concepts(poses: torch.Tensor) -> list[set[str]]:
    """``(N, 24, 3)`` axis-angle -> the concepts each pose shows (``captions.concepts`` on its joints)."""
    from ..captions import concepts
    from ..skeleton import forward_kinematics

    return concepts(forward_kinematics(torch.as_tensor(poses, dtype=torch.float32).reshape(-1, 24, 3)))


def concept_hits(teacher, bank, texts: list[str], expected: list[str]) -> list[dict]:
    """Top-1 retrieval judged by geometry: for text i, does the best bank pose show ``expected[i]``?

    Returns one dict per text: ``text``, ``concept`` (expected), ``index`` (bank row), ``score`` (cosine),
    ``shown`` (sorted concepts of the retrieved pose), ``hit`` (bool).
    """
    from ..captions import CONCEPTS

    if len(texts) != len(expected):
        raise OohmgError(f"got {len(texts)} texts but {len(expected)} expected concepts")
    unknown = sorted({c for c in expected if c not in CONCEPTS})
    if unknown:
        raise OohmgError(f"unknown concepts {unknown}; choose from captions.CONCEPTS")
    scores, idx = retrieve(teacher, bank, texts, k=1)
    shown = shown_concepts(bank.poses[idx[:, 0]])
    return [{"text": t, "concept": c, "index": int(i), "score": float(s), "shown": sorted(sh), "hit": c in sh}
            for t, c, i, s, sh in zip(texts, expected, idx[:, 0].tolist(), scores[:, 0].tolist(), shown)]


def read_text_rows(path, fields: tuple[str, ...], what: str) -> list[dict]:
    """A hand-written JSON-lines file of ``{field: str, ...}`` objects -> their rows (those ``fields`` only,
    as strings; blank lines skipped). ``path`` is a shipped asset's name (hash-checked) or any file;
    ``what`` names the file in errors. A missing, empty or malformed file is one ``OohmgError``."""
    p = asset_path(path) if str(path) in read_manifest()["files"] else Path(path)
    if not p.is_file():
        raise OohmgError(f"{what} {p} does not exist")
    rows = []
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            rows.append({f: str(row[f]) for f in fields})
        except (json.JSONDecodeError, KeyError, TypeError):
            raise OohmgError(f"{p}:{n} is not a JSON object with " + " and ".join(map(repr, fields))) from None
    if not rows:
        raise OohmgError(f"{what} {p} holds no rows")
    return rows


def load_paraphrases(path=PARAPHRASES) -> list[dict]:
    """The hand-written paraphrases: a JSON-lines file of ``{"text": ..., "concept": ...}``; ``path`` is the
    shipped asset's name (``PARAPHRASES``, hash-checked) or any file of that form."""
    return read_text_rows(path, ("text", "concept"), "paraphrase file")


def paraphrase_accuracy(teacher, bank, path=PARAPHRASES) -> list[dict]:
    """``concept_hits`` for every row of the paraphrase file (texts no caption template writes)."""
    rows = load_paraphrases(path)
    return concept_hits(teacher, bank, [r["text"] for r in rows], [r["concept"] for r in rows])


def per_concept(hits: list[dict]) -> dict[str, dict]:
    """Rows of ``concept_hits`` grouped by expected concept (first-seen order): ``{concept: {"hits", "n",
    "accuracy"}}``."""
    out: dict[str, dict] = {}
    for h in hits:
        d = out.setdefault(h["concept"], {"hits": 0, "n": 0})
        d["hits"] += int(h["hit"])
        d["n"] += 1
    for d in out.values():
        d["accuracy"] = d["hits"] / d["n"]
    return out


def concept_accuracy(teacher, bank, texts_by_concept: dict[str, list[str]]) -> dict[str, float]:
    """Per concept, the fraction of its texts whose top-1 bank pose shows that concept."""
    texts = [t for ts in texts_by_concept.values() for t in ts]
    expected = [c for c, ts in texts_by_concept.items() for _ in ts]
    if not texts:
        raise OohmgError("texts_by_concept holds no text")
    return {c: d["accuracy"] for c, d in per_concept(concept_hits(teacher, bank, texts, expected)).items()}


def concept_chance(bank, concepts_wanted=None) -> dict[str, float]:
    """The share of bank poses showing each concept: the top-1 accuracy of a retrieval that ignores the
    text (a random bank pose)."""
    from ..captions import CONCEPTS, concept_matrix
    from ..skeleton import forward_kinematics

    M = concept_matrix(forward_kinematics(bank.poses))
    share = dict(zip(CONCEPTS, M.mean(0).tolist()))
    return {c: share[c] for c in (concepts_wanted or CONCEPTS)}


def caption_texts_by_concept(n_per_concept: int = 8, seed: int = 2024) -> dict[str, list[str]]:
    """The captioner's own sentences about fresh poses: for each concept, jittered copies of its example
    pose (no yaw, no borrowed arms, seeds unlike training's) that show that concept *alone*, each captioned
    with one fact, so the sentence names the concept. In-distribution wording, unseen poses and seeds."""
    from ..captions import CONCEPTS, captions, concept_poses
    from ..skeleton import forward_kinematics

    poses, labels = concept_poses(n_per_concept, np.random.default_rng(seed), mix_arms=0.0, yaw=False)
    joints = forward_kinematics(poses)
    texts = captions(joints, seed=seed, n_facts=1)
    out: dict[str, list[str]] = {c: [] for c in CONCEPTS}
    for lab, shown, t in zip(labels, shown_concepts(poses), texts):
        if shown == {lab}:
            out[lab].append(t)
    return {c: ts for c, ts in out.items() if ts}


# ------------------------------------------------------------------------------------------------
# How the teacher "sees" one pose, and what seeing costs
# ------------------------------------------------------------------------------------------------

@torch.no_grad()
def view_features(teacher, images) -> torch.Tensor:
    """One pose's ``(V, H, W, 3)`` uint8 renders -> ``(V, D)``: each view's own unit feature (the mean of
    these, renormalised, is ``teacher.encode_images(images[None])``)."""
    im = torch.as_tensor(np.asarray(images)) if not isinstance(images, torch.Tensor) else images
    if im.ndim != 4:
        raise OohmgError(f"images must be one pose's views (V, H, W, 3), got {tuple(im.shape)}")
    return teacher.encode_images(im[:, None])  # each view as a one-view "pose"


def pipeline_rate(teacher, poses: torch.Tensor, repeats: int = 3) -> float:
    """The original pipeline's throughput on ``poses`` ``(N, 24, 3)``: poses per second, the median of
    ``repeats`` timed runs after one warm-up (as ``bench`` measures it)."""
    if repeats < 1:
        raise OohmgError(f"repeats must be at least 1, got {repeats}")
    poses = torch.as_tensor(poses, dtype=torch.float32)
    pipeline_features(poses[:1], teacher)  # warm-up: the GL context and the first allocations
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        pipeline_features(poses, teacher)
        times.append(time.perf_counter() - t0)
    return len(poses) / statistics.median(times)
