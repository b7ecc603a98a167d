"""The study's answer files: one JSON-lines file per participant, only ever appended to, and the simulated
participants that fill them for demos and tests.

* :func:`append_answer` / :func:`read_answers`: one whole line per write under an exclusive ``fcntl`` lock
  (two participants on one machine never interleave), flushed and fsync'ed; a reader skips and counts
  corrupt lines instead of failing;
* :func:`answers_path` / :func:`answer_files`: where a participant's file is, and every file of a class;
* :func:`simulate_participant` / :func:`simulate_class`: synthetic participants with known method
  qualities (a Thurstone model), to test everything downstream on a case whose answer is known.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import OohmgError
from .study_questions import CRITERIA, KINDS, StudyQuestion, check_ranks, make_answer, presentation_order

try:
    import fcntl  # POSIX; on Windows the file is appended without a lock
except ImportError:  # pragma: no cover
    fcntl = None


# ------------------------------------------------------------------------------------- writing and reading
def append_answer(path, record: dict) -> None:
    """Append ``record`` as one JSON line, safely.

    Opened in append mode (the file is never rewritten or truncated); an exclusive ``flock`` makes the
    check-and-write atomic with respect to other writers on this machine; the line goes out in one
    ``write``, then ``flush`` and ``fsync`` so that a crash loses at most the answer being written. If a
    previous writer died mid-line, a newline is written first so that this answer stays a whole line.
    """
    path = Path(path)
    line = (json.dumps(record, ensure_ascii=True, sort_keys=True) + "\n").encode()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "ab") as f:
            if fcntl is not None:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                size = os.fstat(f.fileno()).st_size
                if size:
                    with open(path, "rb") as r:
                        r.seek(size - 1)
                        if r.read(1) != b"\n":
                            line = b"\n" + line
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            finally:
                if fcntl is not None:
                    fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    except OSError as e:
        raise OohmgError(f"cannot append the answer to {path}: {e.strerror}") from None


def _check_record(rec) -> None:
    """Raise ValueError naming what is wrong with a parsed line."""
    if not isinstance(rec, dict):
        raise ValueError("not a JSON object")
    for k in ("participant", "question", "kind", "realness", "consistency"):
        if k not in rec:
            raise ValueError(f"missing {k!r}")
    if not isinstance(rec["participant"], str) or not isinstance(rec["question"], str):
        raise ValueError("participant and question must be strings")
    if rec["kind"] not in KINDS:
        raise ValueError(f"unknown kind {rec['kind']!r}")
    methods = sorted(rec["realness"]) if isinstance(rec["realness"], dict) else []
    if len(methods) < 2:
        raise ValueError("fewer than 2 ranked methods")
    for c in CRITERIA:
        try:
            check_ranks(rec[c], methods, c)
        except OohmgError as e:
            raise ValueError(str(e)) from None


@dataclass
class AnswerFile:
    """What :func:`read_answers` found: the valid ``records`` and the skipped lines ``(path, line, reason)``."""

    records: list = field(default_factory=list)
    corrupt: list = field(default_factory=list)


def read_answers(path, missing_ok: bool = True) -> AnswerFile:
    """Parse a JSON-lines answer file; corrupt lines (bad JSON, missing fields, invalid ranks, a line cut
    short by a crash) are skipped and listed, never raised."""
    path = Path(path)
    out = AnswerFile()
    if not path.exists():
        if missing_ok:
            return out
        raise OohmgError(f"answer file {path} does not exist")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise OohmgError(f"cannot read answer file {path}: {e.strerror}") from None
    for n, line in enumerate(raw.split(b"\n"), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line.decode("utf-8"))
            _check_record(rec)
        except RecursionError:  # json.loads on a line of thousands of nested brackets
            out.corrupt.append((str(path), n, "nested too deeply to be an answer"))
            continue
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError, TypeError) as e:
            out.corrupt.append((str(path), n, (str(e).splitlines() or [type(e).__name__])[0][:120]))
            continue
        out.records.append(rec)
    return out


def answered_questions(path, participant: str) -> set:
    """Ids of the questions ``participant`` has already answered in ``path`` (for resuming)."""
    return {r["question"] for r in read_answers(path).records if r["participant"] == participant}


def answers_path(folder, participant: str) -> Path:
    """``folder / "<participant>.jsonl"``, the participant's answer file, with every character other than
    letters, digits, ``-``, ``_`` and ``.`` replaced by ``_`` (a name is not trusted as a path)."""
    if not isinstance(participant, str) or not participant.strip():
        raise OohmgError("participant must be a non-empty string (a name or an anonymous code)")
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", participant.strip()).strip(".")
    if not stem:
        raise OohmgError(f"participant {participant!r} gives no usable file name: use letters or digits")
    return Path(folder) / f"{stem[:80]}.jsonl"


def answer_files(folder) -> list[Path]:
    """Every ``*.jsonl`` answer file in ``folder``, sorted by name ([] when there is none)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OohmgError(f"{folder} is not a folder")
    return sorted(folder.glob("*.jsonl")) if folder.exists() else []


# ------------------------------------------------------------------------------------------- simulation
def simulate_participant(questions: Sequence[StudyQuestion], true_quality: dict, noise: float = 0.5,
                         seed: int = 0, path=None, participant: str | None = None) -> list[dict]:
    """A synthetic participant (a Thurstone model): for each question and criterion, each method gets
    ``true_quality[method] + noise * N(0, 1)`` and the methods are ranked by it (highest = rank 1).
    Answers are appended to ``path`` when given. Returns the records."""
    rng = np.random.default_rng(seed)
    participant = participant or f"sim-{seed:03d}"
    recs = []
    for q in questions:
        missing = [m for m in q.methods if m not in true_quality]
        if missing:
            raise OohmgError(f"true_quality has no value for {missing}")
        order = presentation_order(q, participant)
        ranks = {}
        for c in CRITERIA:
            latent = {m: true_quality[m] + noise * rng.standard_normal() for m in order}
            best_first = sorted(order, key=lambda m: -latent[m])
            ranks[c] = {m: i + 1 for i, m in enumerate(best_first)}
        rec = make_answer(q, participant, order, ranks["realness"], ranks["consistency"])
        if path is not None:
            append_answer(path, rec)
        recs.append(rec)
    return recs

def simulate_class(questions: Sequence[StudyQuestion], folder, true_quality: dict, n: int = 25,
                   noise: float = 1.0, seed: int = 0) -> list[Path]:
    """``n`` SIMULATED participants (:func:`simulate_participant`, seeds ``seed .. seed + n - 1``), one
    answer file each in ``folder`` (``sim-000.jsonl``...), as a class would leave them. For demos and
    tests only: the qualities are made up, not measured."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise OohmgError(f"n must be a positive integer, got {n!r}")
    paths = []
    for s in range(seed, seed + n):
        who = f"sim-{s:03d}"
        p = answers_path(folder, who)
        simulate_participant(questions, true_quality, noise=noise, seed=s, path=p, participant=who)
        paths.append(p)
    return paths
