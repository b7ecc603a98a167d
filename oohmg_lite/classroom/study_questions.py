"""The study's questions and answers as data: a question, its seeded presentation order, ranks -> scores, and
one answer record. The lowest of the ``study_*`` modules; every other one builds on it.

Paper, supplementary Sec. 2.7: "a subject will be provided with a text description and several shuffled
generation contents from different methods, following two queries in terms of text consistency and
realness. [...] we randomly change the order of the presentation order of different methods." With ``n``
methods, rank ``r`` scores ``n + 1 - r`` (3, 2, 1 for the three pose methods; 4, 3, 2, 1 for the four
motion methods).
"""
from __future__ import annotations

import datetime
import hashlib
import random
from dataclasses import dataclass
from typing import Sequence

import torch

from ..errors import OohmgError

KINDS = ("pose", "motion")
CRITERIA = ("realness", "consistency")
QUERIES = {  # the two queries of Sec. 2.7, as put to the participant
    "realness": "Which is more vivid, like a real-world {kind}? (1 = most real)",
    "consistency": "Which is more in line with the text? (1 = most consistent)",
}
RECORD_VERSION = 1


def _item_pose(x):
    """A result as ``(pose, trans)`` tensors: ``(24, 3)`` / ``(T, 24, 3)`` axis-angle, or a Clip-like."""
    if hasattr(x, "pose"):
        return torch.as_tensor(x.pose, dtype=torch.float32), getattr(x, "trans", None)
    return torch.as_tensor(x, dtype=torch.float32), None


@dataclass
class StudyQuestion:
    """One question: ``items`` maps a method name to its result for ``text`` - a ``(24, 3)`` axis-angle
    pose for ``kind="pose"``, a ``(T, 24, 3)`` motion (or a ``data.Clip``) for ``kind="motion"``."""

    id: str
    kind: str
    text: str
    items: dict

    def __post_init__(self):
        if not isinstance(self.id, str) or not self.id:
            raise OohmgError(f"question id must be a non-empty string, got {self.id!r}")
        if self.kind not in KINDS:
            raise OohmgError(f"question {self.id}: kind must be one of {KINDS}, got {self.kind!r}")
        if not isinstance(self.items, dict) or len(self.items) < 2:
            raise OohmgError(f"question {self.id}: needs results of at least 2 methods, got "
                             f"{len(self.items) if isinstance(self.items, dict) else type(self.items).__name__}")
        want = 2 if self.kind == "pose" else 3
        for m, x in self.items.items():
            if not isinstance(m, str) or not m:
                raise OohmgError(f"question {self.id}: method names must be non-empty strings, got {m!r}")
            try:
                p, _ = _item_pose(x)
            except (TypeError, ValueError, RuntimeError):
                raise OohmgError(f"question {self.id}: result of {m!r} is not an array") from None
            if p.dim() != want or p.shape[-2:] != (24, 3):
                shape = "(24, 3)" if want == 2 else "(T, 24, 3)"
                raise OohmgError(f"question {self.id}: {self.kind} result of {m!r} must be {shape}, got {tuple(p.shape)}")

    @property
    def methods(self) -> list[str]:
        return sorted(self.items)


def make_questions(texts: Sequence[str], results: dict, kind: str, prefix: str | None = None) -> list[StudyQuestion]:
    """One question per text. ``results[method]`` is a sequence (or a stacked tensor) with one result per
    text. Ids are ``"{prefix}-{i:02d}"`` (prefix defaults to ``kind``)."""
    texts = list(texts)
    if not texts:
        raise OohmgError("make_questions needs at least one text")
    for m, r in results.items():
        if len(r) != len(texts):
            raise OohmgError(f"method {m!r} has {len(r)} results for {len(texts)} texts")
    prefix = kind if prefix is None else prefix
    return [StudyQuestion(f"{prefix}-{i:02d}", kind, t, {m: r[i] for m, r in results.items()})
            for i, t in enumerate(texts)]


def presentation_order(question: StudyQuestion, participant: str, seed: int = 0) -> list[str]:
    """The methods in the order shown to ``participant`` (Sec. 2.7: randomised per question).

    Seeded by sha256 of (seed, participant, question id), not Python's ``hash`` (salted per process), so
    the same participant sees the same order after a restart and on another machine.
    """
    h = hashlib.sha256(f"{seed}|{participant}|{question.id}".encode()).digest()
    order = question.methods
    random.Random(int.from_bytes(h[:8], "little")).shuffle(order)
    return order


def rank_scores(ranks: dict) -> dict:
    """``{method: rank}`` (1 = best) -> ``{method: score}`` with score ``n + 1 - rank``."""
    n = len(ranks)
    return {m: n + 1 - r for m, r in ranks.items()}


def check_ranks(ranks: dict, methods: Sequence[str], criterion: str = "ranks") -> dict:
    """``ranks`` must give each of ``methods`` a distinct rank in 1..n; returns it with int values."""
    methods = sorted(methods)
    if not isinstance(ranks, dict) or sorted(ranks) != methods:
        raise OohmgError(f"{criterion}: expected a rank for each of {methods}, got {sorted(ranks) if isinstance(ranks, dict) else ranks!r}")
    vals = list(ranks.values())
    if any(isinstance(v, bool) or not isinstance(v, int) for v in vals) or sorted(vals) != list(range(1, len(methods) + 1)):
        raise OohmgError(f"{criterion}: ranks must be 1..{len(methods)}, each used once, got {sorted(vals)}")
    return {m: int(r) for m, r in ranks.items()}


def make_answer(question: StudyQuestion, participant: str, order: Sequence[str], realness: dict,
                consistency: dict, seed: int = 0, elapsed_s: float | None = None) -> dict:
    """One answer record (one JSON line): ranks keyed by the real method names, and the order shown."""
    rec = {"v": RECORD_VERSION, "participant": str(participant), "question": question.id, "kind": question.kind,
           "text": question.text, "order": list(order), "seed": seed,
           "realness": check_ranks(realness, question.methods, "realness"),
           "consistency": check_ranks(consistency, question.methods, "consistency"),
           "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    if elapsed_s is not None:
        rec["elapsed_s"] = round(float(elapsed_s), 2)
    return rec
