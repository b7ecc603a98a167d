"""The human-evaluation study: questions, a ranking widget, append-only answer files, a score table.

Paper, supplementary Sec. 2.7 "Human Evaluation": "a subject will be provided with a text description and
several shuffled generation contents from different methods, following two queries in terms of text
consistency and realness. [...] 25 human evaluators [...] 50 questions (25 for pose and 25 for motion).
[...] we randomly change the order of the presentation order of different methods. There are three pose
generation methods and four motion generation methods. For the pose generation method with ranks 1st,
2nd, and 3rd, we assign scores 3, 2 and 1 [...] for the motion generation method with ranks 1st, 2nd, 3rd,
and 4th, we assign scores 4, 3, 2 and 1." In general, with ``n`` methods rank ``r`` scores ``n + 1 - r``.

The pieces:

* :class:`StudyQuestion` (a text and one result per method) and :func:`make_questions`;
* :func:`presentation_order`: the shuffle, seeded by participant and question, so that a resumed session
  shows the same order; the order shown is recorded with each answer;
* :func:`append_answer` / :func:`read_answers`: a JSON-lines file that is only ever appended to, one whole
  line per write under an exclusive ``fcntl`` lock (two participants on one machine never interleave),
  flushed and fsync'ed; a reader skips and counts corrupt lines instead of failing;
* :class:`StudyWidget`: the questionnaire in a notebook (ipywidgets);
* :func:`aggregate` and :func:`score_table_markdown`: mean score per kind, method and criterion with a 95%
  interval by bootstrap over participants (and a t-interval);
* :func:`simulate_participant`: a synthetic participant with known method qualities, to test all of it.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import math
import os
import random
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..errors import OohmgError

try:
    import fcntl  # POSIX; on Windows the file is appended without a lock
except ImportError:  # pragma: no cover
    fcntl = None

KINDS = ("pose", "motion")
CRITERIA = ("realness", "consistency")
QUERIES = {  # the two queries of Sec. 2.7, as put to the participant
    "realness": "Which is more vivid, like a real-world {kind}? (1 = most real)",
    "consistency": "Which is more in line with the text? (1 = most consistent)",
}
RECORD_VERSION = 1


# ------------------------------------------------------------------------------------------------ questions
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


# ----------------------------------------------------------------------------------------- the answer file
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


# ------------------------------------------------------------------------------------------- aggregation
@dataclass
class ScoreRow:
    """Mean score of one method on one criterion for one kind of question, with two 95% intervals:
    ``ci_*`` by bootstrap over participants, ``t_*`` a t-interval over the participants' mean scores.
    ``rank_counts[k]`` is how often the method was ranked ``k + 1``."""

    kind: str
    method: str
    criterion: str
    mean: float
    ci_low: float
    ci_high: float
    t_low: float
    t_high: float
    n_participants: int
    n_answers: int
    rank_counts: list


@dataclass
class StudyTable:
    rows: list
    n_records: int
    n_participants: int
    corrupt: list
    duplicates: int
    level: float = 0.95

    def get(self, kind: str, method: str, criterion: str) -> ScoreRow:
        for r in self.rows:
            if (r.kind, r.method, r.criterion) == (kind, method, criterion):
                return r
        raise OohmgError(f"no scores for kind={kind!r}, method={method!r}, criterion={criterion!r}")

    def ordering(self, kind: str, criterion: str) -> list[str]:
        """Methods from the best mean score to the worst."""
        rows = [r for r in self.rows if r.kind == kind and r.criterion == criterion]
        return [r.method for r in sorted(rows, key=lambda r: -r.mean)]


def _stable_seed(*parts) -> int:
    return int.from_bytes(hashlib.sha256("|".join(map(str, parts)).encode()).digest()[:8], "little")


def aggregate(paths, n_boot: int = 2000, seed: int = 0, level: float = 0.95) -> StudyTable:
    """Score table over the answer files ``paths`` (one path or several).

    A participant's score for a method is the mean of ``n + 1 - rank`` over their answers; the table's
    mean is the mean over participants (equal to the mean over answers when everyone answered every
    question). The bootstrap resamples participants with replacement ``n_boot`` times (seeded), because
    answers of one participant are not independent. A second answer of a participant to a question (e.g.
    a session run twice) is ignored and counted in ``duplicates``; corrupt lines are skipped, counted in
    ``corrupt`` and reported with a warning.
    """
    from scipy import stats

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    records, corrupt, seen, dups = [], [], set(), 0
    for p in paths:
        f = read_answers(p, missing_ok=False)
        corrupt += f.corrupt
        for r in f.records:
            key = (r["participant"], r["question"])
            if key in seen:
                dups += 1
                continue
            seen.add(key)
            records.append(r)
    if corrupt:
        where = "; ".join(f"{Path(p).name}:{n} ({why})" for p, n, why in corrupt[:3])
        warnings.warn(f"skipped {len(corrupt)} corrupt answer line(s): {where}{' ...' if len(corrupt) > 3 else ''}",
                      stacklevel=2)
    # per (kind, criterion, method, participant): list of scores; rank counts per (kind, criterion, method)
    scores: dict = {}
    counts: dict = {}
    for r in records:
        n = len(r["realness"])
        for c in CRITERIA:
            for m, rank in r[c].items():
                scores.setdefault((r["kind"], c, m), {}).setdefault(r["participant"], []).append(n + 1 - rank)
                cnt = counts.setdefault((r["kind"], c, m), [])
                cnt.extend([0] * (n - len(cnt)))
                cnt[rank - 1] += 1
    rows = []
    alpha = 1 - level
    for (kind, c, m) in sorted(scores, key=lambda k: (KINDS.index(k[0]), k[2], CRITERIA.index(k[1]))):
        per = scores[(kind, c, m)]
        x = np.array([np.mean(v) for _, v in sorted(per.items())])
        mean = float(x.mean())
        rng = np.random.default_rng(_stable_seed(seed, kind, c, m))
        boot = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(1)
        lo, hi = (float(v) for v in np.quantile(boot, [alpha / 2, 1 - alpha / 2]))
        if len(x) > 1:
            half = float(stats.t.ppf(1 - alpha / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
        else:
            half = float("nan")
        rows.append(ScoreRow(kind, m, c, mean, lo, hi, mean - half, mean + half, len(x),
                             sum(len(v) for v in per.values()), counts[(kind, c, m)]))
    return StudyTable(rows, len(records), len({r["participant"] for r in records}), corrupt, dups, level)


def score_table_markdown(table: StudyTable, digits: int = 2) -> str:
    """The score table as Markdown: one table per kind, methods best first (by the mean of both
    criteria), each cell ``mean [bootstrap CI]``."""
    out = []
    pct = f"{round(table.level * 100)}%"
    for kind in KINDS:
        rows = [r for r in table.rows if r.kind == kind]
        if not rows:
            continue
        methods = sorted({r.method for r in rows},
                         key=lambda m: -np.mean([r.mean for r in rows if r.method == m]))
        n_p = max(r.n_participants for r in rows)
        out.append(f"**{kind}** ({n_p} participants; score = n + 1 - rank; mean [{pct} bootstrap CI])\n")
        out.append("| method | realness | consistency | answers |")
        out.append("|---|---|---|---|")
        for m in methods:
            cells = []
            for c in CRITERIA:
                r = next((r for r in rows if r.method == m and r.criterion == c), None)
                cells.append("-" if r is None else f"{r.mean:.{digits}f} [{r.ci_low:.{digits}f}, {r.ci_high:.{digits}f}]")
            n = max(r.n_answers for r in rows if r.method == m)
            out.append(f"| {m} | {cells[0]} | {cells[1]} | {n} |")
        out.append("")
    if table.corrupt or table.duplicates:
        out.append(f"Skipped: {len(table.corrupt)} corrupt line(s), {table.duplicates} duplicate answer(s).")
    return "\n".join(out).rstrip() + "\n"


# ----------------------------------------------------------------------------------------------- widget
def _item_image(q: StudyQuestion, method: str, dpi: int) -> bytes:
    """A static PNG of one result: the skeleton of a pose, or a filmstrip of a motion (``viz``)."""
    from . import viz
    from ..skeleton import forward_kinematics

    pose, trans = _item_pose(q.items[method])
    trans = None if trans is None else torch.as_tensor(trans, dtype=torch.float32)
    joints = forward_kinematics(pose, trans)
    if q.kind == "pose":
        fig = viz.pose_grid(joints[None], legend=False, panel_size=2.2)
    else:
        fig = viz.motion_filmstrip(joints, n=4, view="side", trajectory=False, titles=False, panel_size=1.5)
    return viz.figure_png(fig, dpi=dpi)


class StudyWidget:
    """The questionnaire in a notebook (ipywidgets); display it with ``display(w)`` or as a cell's value.

    Shows "question k of N", the text, the results side by side under neutral labels A, B, C... in the
    participant's presentation order, and under each two rank selectors (realness, consistency). "Next"
    checks that each criterion's ranks are a permutation of 1..n, appends the answer to ``path`` (keyed
    by the real method names, with the order shown) and moves on. Questions already answered by this
    participant in ``path`` are skipped, so a closed notebook resumes where it stopped.

    view: ``"image"`` (static ``viz`` pictures, work everywhere) or ``"3d"`` (``widgets.PoseViewer`` /
    ``MotionPlayer``, needs a live kernel). For tests: set ``selectors[i][criterion].value`` and call
    ``next_button.click()``.
    """

    def __init__(self, questions: Sequence[StudyQuestion], participant: str, path, seed: int = 0,
                 view: str = "image", dpi: int = 60):
        import ipywidgets as W

        if not isinstance(participant, str) or not participant.strip():
            raise OohmgError("participant must be a non-empty string (a name or an anonymous code)")
        questions = list(questions)
        if not questions:
            raise OohmgError("the study needs at least one question")
        ids = [q.id for q in questions]
        if len(set(ids)) != len(ids):
            raise OohmgError("question ids must be unique")
        if view not in ("image", "3d"):
            raise OohmgError(f"view must be 'image' or '3d', got {view!r}")
        self.questions, self.participant, self.path = questions, participant.strip(), Path(path)
        self.seed, self.view, self.dpi = seed, view, dpi
        done = answered_questions(self.path, self.participant)
        self._todo = [i for i, q in enumerate(questions) if q.id not in done]
        self._pos = 0
        self._W = W
        self.progress = W.HTML()
        self.prompt = W.HTML()
        self.items_box = W.HBox(layout=W.Layout(flex_flow="row wrap"))
        self.status = W.HTML()
        self.next_button = W.Button(description="Next", button_style="primary", icon="arrow-right")
        self.next_button.on_click(self._on_next)
        self.widget = W.VBox([self.progress, self.prompt, self.items_box, W.HBox([self.next_button, self.status])])
        self.selectors: list[dict] = []
        self.order: list[str] = []
        self._show()

    # -- state
    @property
    def current(self) -> StudyQuestion | None:
        """The question on screen (None when all are answered)."""
        return self.questions[self._todo[self._pos]] if self._pos < len(self._todo) else None

    @property
    def finished(self) -> bool:
        return self.current is None

    def _ipython_display_(self):
        from IPython.display import display
        display(self.widget)

    # -- drawing
    def _show(self) -> None:
        W = self._W
        q = self.current
        if q is None:
            self.progress.value = f"<b>All {len(self.questions)} questions answered. Thank you!</b>"
            self.prompt.value, self.items_box.children, self.selectors = "", (), []
            self.next_button.disabled = True
            return
        k = self._todo[self._pos] + 1
        self.progress.value = f"question {k} of {len(self.questions)}"
        self.prompt.value = (f"<h3>&ldquo;{_html(q.text)}&rdquo;</h3>"
                             f"<p>Rank the {len(q.items)} {q.kind}s below. Realness: "
                             f"{QUERIES['realness'].format(kind=q.kind)} Consistency: {QUERIES['consistency']}</p>")
        self.order = presentation_order(q, self.participant, self.seed)
        n = len(self.order)
        options = [("-", 0)] + [(_ordinal(r), r) for r in range(1, n + 1)]
        cards, self.selectors = [], []
        for i, m in enumerate(self.order):
            sel = {c: W.Dropdown(options=options, value=0, description=c, layout=W.Layout(width="200px"))
                   for c in CRITERIA}
            self.selectors.append(sel)
            cards.append(W.VBox([W.HTML(f"<b>{chr(65 + i)}</b>"), self._item_view(q, m), *sel.values()],
                                layout=W.Layout(border="1px solid #ddd", padding="4px", margin="2px")))
        self.items_box.children = cards
        self.status.value = ""
        self._shown_at = time.monotonic()

    def _item_view(self, q: StudyQuestion, method: str):
        if self.view == "3d":
            from . import widgets
            pose, trans = _item_pose(q.items[method])
            size = dict(width=260, height=260)
            if q.kind == "pose":
                return widgets.PoseViewer(pose, **size)
            # the motion's own fps (the study's motions are the model's 20 fps when a bare tensor is given)
            fps = getattr(q.items[method], "fps", None) or 20.0
            return widgets.MotionPlayer(pose, trans=trans, fps=fps, **size)
        return self._W.Image(value=_item_image(q, method, self.dpi), format="png")

    # -- answering
    def ranks(self) -> dict:
        """``{criterion: {method: rank}}`` as currently selected (0 = not chosen yet)."""
        return {c: {m: int(self.selectors[i][c].value) for i, m in enumerate(self.order)} for c in CRITERIA}

    def _on_next(self, _button=None) -> None:
        q = self.current
        if q is None:
            return
        r = self.ranks()
        n = len(self.order)
        for c in CRITERIA:
            if sorted(r[c].values()) != list(range(1, n + 1)):
                self.status.value = (f"<span style='color:#c00'>{c}: give each of A..{chr(64 + n)} a different "
                                     f"rank from 1 to {n}</span>")
                return
        rec = make_answer(q, self.participant, self.order, r["realness"], r["consistency"], self.seed,
                          elapsed_s=time.monotonic() - self._shown_at)
        append_answer(self.path, rec)
        self._pos += 1
        self._show()


def _ordinal(r: int) -> str:
    return f"{r}{'st' if r == 1 else 'nd' if r == 2 else 'rd' if r == 3 else 'th'}"


def _html(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# ------------------------------------------------------------------------------------ the kit's study
# The paper's study compared three pose methods and four motion methods (Sec. 2.7). The kit's stand-ins,
# each a method the kit implements (AvatarCLIP and MotionCLIP are not reimplemented, see ``baselines``):
POSE_METHODS = ("oohmg", "matching", "vposer_optimize")
MOTION_METHODS = ("oohmg", "oohmg_no_initial_pose", "interpolation", "matching_window")
METHOD_LABELS = {
    "oohmg": "OOHMG (wordless text-to-pose generator; for motions: pose prompt + initial pose -> motion model)",
    "matching": "Matching (best bank pose by the teacher's score)",
    "vposer_optimize": "VPoserOptimize (prior latent optimised against TPA, per text)",
    "oohmg_no_initial_pose": "OOHMG without the initial pose (the text's pose alone in the prompt; Table 3)",
    "interpolation": "Interpolation (slerp through the text's Top5 bank poses)",
    "matching_window": "MatchingNearestWindow (the mocap window around the matched pose)",
}

# Free-form texts, none a caption template's wording: the first half says what a body *is doing* at a
# moment (good pose questions), the second what it *does* (good motion questions). build_study shuffles
# them with its seed; with the defaults the 25 pose and 25 motion questions get different texts.
STUDY_TEXTS = (
    "reaching for the sky", "a student raising her left hand to ask a question",
    "raising the right hand to take an oath", "imitating an airplane with wings spread wide",
    "sleepwalking like a zombie with arms stretched in front", "standing akimbo, looking impatient",
    "fingers laced on top of the head", "a bouncer with his arms folded", "crouching all the way down",
    "down on one knee to propose", "a fencer's long step forward with the front knee bent",
    "balancing like a flamingo on the left foot", "a flamingo stance on the right leg",
    "bending forward at the waist to pick something up", "touching the toes with straight legs",
    "leaning back to look at the ceiling", "leaning to the left side", "leaning to the right side",
    "sitting on an invisible chair", "a star shape with arms and legs spread", "a boxer's left jab",
    "throwing a right punch", "standing still with arms relaxed", "someone celebrating with both fists up",
    "a goalkeeper spreading out to block a shot",
    "a person doing jumping jacks", "someone walking forward", "a footballer kicking a ball with the right foot",
    "kicking forward with the left leg", "doing a squat and standing up again", "kneeling down slowly",
    "stepping into a lunge", "waving with the right hand", "raising both arms and lowering them",
    "a boxer throwing punches", "bending down to touch the toes", "stretching the arms out to the sides",
    "sitting down on a chair", "a dancer leaning to one side", "someone stretching after waking up",
    "marching on the spot", "reaching forward to grab something", "putting the hands on the hips",
    "crossing the arms", "balancing on one leg", "a person bowing", "doing a side stretch to the left",
    "a child hopping on one foot", "picking something up from the floor", "throwing a ball overhand",
)


def default_pose_methods(names: Sequence[str] = POSE_METHODS, optimize_steps: int = 300) -> dict:
    """``{name: generate(texts) -> (N, 24, 3)}`` for the pose methods named (see ``METHOD_LABELS``),
    built from the shipped assets (text-to-pose generator, TPA, prior, bank, teacher)."""
    from ..eval import baselines
    from ..prior import load_prior
    from ..teacher import load_bank, load_teacher
    from ..text2pose import load_text2pose
    from ..tpa import load_tpa

    makers = {
        "oohmg": lambda: load_text2pose().generate,
        "matching": lambda: baselines.Matching(load_teacher("mini"), load_bank()).generate,
        "optimize": lambda: baselines.Optimize(load_tpa(), steps=optimize_steps).generate,
        "vposer_optimize": lambda: baselines.VPoserOptimize(load_tpa(), load_prior(), steps=optimize_steps).generate,
    }
    unknown = [n for n in names if n not in makers]
    if unknown:
        raise OohmgError(f"unknown pose method(s) {unknown}: use some of {sorted(makers)}")
    return {n: makers[n]() for n in names}


def default_motion_methods(names: Sequence[str] = MOTION_METHODS) -> dict:
    """``{name: generate(texts, T) -> [Motion]}`` for the motion methods named (see ``METHOD_LABELS``).
    Every result is a ``text2motion.Motion`` (``pose (T, 24, 3)``, ``trans (T, 3)``, 20 fps)."""
    from ..eval import baselines
    from .. import text2motion
    from ..teacher import load_bank, load_teacher

    fps = 20.0
    matching = None

    def _matching():
        nonlocal matching
        if matching is None:
            matching = baselines.Matching(load_teacher("mini"), load_bank())
        return matching

    def wrap(gen):
        return lambda texts, T: [text2motion.Motion(p, t, fps) for p, t in gen(list(texts), T)]

    makers = {
        "oohmg": lambda: lambda texts, T: text2motion.text_to_motion(list(texts), T, initial_pose=True),
        "oohmg_no_initial_pose": lambda: lambda texts, T: text2motion.text_to_motion(list(texts), T, initial_pose=False),
        "interpolation": lambda: wrap(baselines.Interpolation(_matching()).generate_motions),
        "matching_window": lambda: wrap(baselines.MatchingNearestWindow(_matching(), fps=fps).generate_motions),
    }
    unknown = [n for n in names if n not in makers]
    if unknown:
        raise OohmgError(f"unknown motion method(s) {unknown}: use some of {sorted(makers)}")
    return {n: makers[n]() for n in names}


def study_texts(texts: Sequence[str] | None = None, n_pose: int = 25, n_motion: int = 25,
                seed: int = 0) -> tuple[list[str], list[str]]:
    """The texts of the pose and of the motion questions: ``texts`` (default ``STUDY_TEXTS``) shuffled
    with ``seed``; the first ``n_pose`` for poses, the last ``n_motion`` for motions (disjoint when there
    are at least ``n_pose + n_motion`` texts). Without a seed-dependent shuffle the same text would always
    be a pose question."""
    texts = list(STUDY_TEXTS if texts is None else texts)
    for n, what in ((n_pose, "n_pose"), (n_motion, "n_motion")):
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise OohmgError(f"{what} must be a non-negative integer, got {n!r}")
    if n_pose + n_motion == 0:
        raise OohmgError("the study needs at least one question (n_pose + n_motion > 0)")
    if any(not isinstance(t, str) or not t.strip() for t in texts):
        raise OohmgError("study texts must be non-empty strings")
    if len(set(texts)) != len(texts):
        raise OohmgError("study texts must be distinct (a repeated text would be two identical questions)")
    if len(texts) < max(n_pose, n_motion):
        raise OohmgError(f"{len(texts)} texts are too few for {max(n_pose, n_motion)} questions of one kind")
    random.Random(seed).shuffle(texts)
    return texts[:n_pose], (texts[len(texts) - n_motion:] if n_motion else [])


def build_study(texts: Sequence[str] | None = None, seed: int = 0, n_pose: int = 25, n_motion: int = 25,
                T: int = 60, pose_methods: dict | None = None, motion_methods: dict | None = None) -> list[StudyQuestion]:
    """The paper's questionnaire (Sec. 2.7): ``n_pose`` pose questions (ids ``pose-00``...) and then
    ``n_motion`` motion questions (``motion-00``...), each a text with one result per method.

    texts / seed: see :func:`study_texts`. pose_methods: ``{name: generate(texts) -> (N, 24, 3)}``
    (default :func:`default_pose_methods`: OOHMG, Matching, VPoserOptimize); motion_methods:
    ``{name: generate(texts, T) -> [motion]}`` (default :func:`default_motion_methods`: OOHMG, OOHMG
    without the initial pose, Interpolation, MatchingNearestWindow), T frames (60 = 3 s at 20 fps).

    Every default method is deterministic (the motion model's latent is 0), so building the study again
    gives the same questions under the same ids: a participant's saved answers still refer to them. The
    presentation order is not chosen here but per participant (:func:`presentation_order`).
    """
    pose_texts, motion_texts = study_texts(texts, n_pose, n_motion, seed)
    questions: list[StudyQuestion] = []
    if pose_texts:
        pm = default_pose_methods() if pose_methods is None else dict(pose_methods)
        if len(pm) < 2:
            raise OohmgError(f"the pose questions need at least 2 methods, got {sorted(pm)}")
        questions += make_questions(pose_texts, {m: g(list(pose_texts)) for m, g in pm.items()}, "pose")
    if motion_texts:
        mm = default_motion_methods() if motion_methods is None else dict(motion_methods)
        if len(mm) < 2:
            raise OohmgError(f"the motion questions need at least 2 methods, got {sorted(mm)}")
        results = {m: [_as_motion(x) for x in g(list(motion_texts), T)] for m, g in mm.items()}
        questions += make_questions(motion_texts, results, "motion")
    return questions


def _as_motion(x):
    """A ``(pose, trans)`` pair (the baselines' and metrics' interface) -> a ``text2motion.Motion``."""
    if isinstance(x, (tuple, list)) and len(x) == 2:
        from ..text2motion import Motion
        return Motion(torch.as_tensor(x[0], dtype=torch.float32), torch.as_tensor(x[1], dtype=torch.float32), 20.0)
    return x


def answers_path(folder, participant: str) -> Path:
    """``folder / "<participant>.jsonl"``, the participant's answer file, with every character other than
    letters, digits, ``-``, ``_`` and ``.`` replaced by ``_`` (a name is not trusted as a path)."""
    import re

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


# ------------------------------------------------------------------------------------------ pictures
def question_figure(question: StudyQuestion, participant: str = "preview", seed: int = 0, frames: int = 5,
                    mesh: bool = True):
    """A static picture of one question as ``participant`` sees it: the results under the neutral labels
    A, B, C... in their presentation order (a pose per panel, in 3D; a motion as a row of ``frames``
    evenly spaced frames, from the side). ``mesh``: the body (default) or the bare skeleton. For a printed
    questionnaire, or to check a study before a class takes it; the answer key is
    ``presentation_order(question, participant, seed)``."""
    from . import viz

    order = presentation_order(question, participant, seed)
    letters = [chr(65 + i) for i in range(len(order))]
    if question.kind == "pose":
        poses = torch.stack([_item_pose(question.items[m])[0] for m in order])
        return viz.pose_grid(poses=poses, titles=letters, ncols=len(order), mesh=mesh, view="3d", legend=False,
                             panel_size=2.2)
    poses, trans, titles = [], [], []
    for letter, m in zip(letters, order):
        pose, tr = _item_pose(question.items[m])
        tr = torch.zeros(len(pose), 3) if tr is None else torch.as_tensor(tr, dtype=torch.float32)
        idx = np.unique(np.linspace(0, len(pose) - 1, max(1, min(frames, len(pose)))).round().astype(int))
        poses += [pose[i] for i in idx]
        trans += [tr[i] for i in idx]
        titles += [f"{letter}  frame {i}" for i in idx]
    return viz.pose_grid(poses=torch.stack(poses), trans=torch.stack(trans), titles=titles,
                         ncols=len(poses) // len(order), view="side", mesh=mesh, legend=False, panel_size=1.6)


def score_table_figure(table: StudyTable, labels: dict | None = None):
    """Bar chart of a :class:`StudyTable`: one panel per kind, for each method its mean score on both
    criteria with the bootstrap interval as error bars; the dotted line is the score of a random ranking
    (``(n + 1) / 2``). labels: display names for methods (default: the names in the files)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from .viz import KitFigure

    kinds = [k for k in KINDS if any(r.kind == k for r in table.rows)]
    if not kinds:
        raise OohmgError("the table has no scores to plot (no answers were read)")
    labels = labels or {}
    fig = KitFigure(figsize=(5.2 * len(kinds), 3.4))
    FigureCanvasAgg(fig)
    colours = {"realness": "#4C72B0", "consistency": "#DD8452"}
    for a, kind in enumerate(kinds):
        ax = fig.add_subplot(1, len(kinds), a + 1)
        rows = [r for r in table.rows if r.kind == kind]
        methods = sorted({r.method for r in rows}, key=lambda m: -np.mean([r.mean for r in rows if r.method == m]))
        x = np.arange(len(methods))
        for k, c in enumerate(CRITERIA):
            rs = [table.get(kind, m, c) for m in methods]
            means = np.array([r.mean for r in rs])
            err = np.array([[r.mean - r.ci_low for r in rs], [r.ci_high - r.mean for r in rs]])
            ax.bar(x + (k - 0.5) * 0.38, means, 0.38, yerr=err, capsize=3, color=colours[c], label=c)
        n = len(methods)
        ax.axhline((n + 1) / 2, color="grey", ls=":", lw=1)
        ax.set_xticks(x, [labels.get(m, m) for m in methods], rotation=15, fontsize=8)
        ax.set_ylim(1, n)
        ax.set_ylabel(f"mean score (1..{n})")
        n_p = max(r.n_participants for r in rows)
        ax.set_title(f"{kind}s: {n_p} participants, {round(table.level * 100)}% CI", fontsize=9)
        ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig
