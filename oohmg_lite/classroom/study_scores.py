"""The study's score table: the answer files aggregated into a mean score per kind, method and criterion,
with a 95% interval by bootstrap over participants (and a t-interval), shown as Markdown or as a figure.

Paper, supplementary Sec. 2.7: "For the pose generation method with ranks 1st, 2nd, and 3rd, we assign
scores 3, 2 and 1 [...] for the motion generation method with ranks 1st, 2nd, 3rd, and 4th, we assign
scores 4, 3, 2 and 1." (``study_questions.rank_scores``). The bootstrap resamples participants, not
answers, because the answers of one participant are not independent.
"""
from __future__ import annotations

import hashlib
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OohmgError
from .study_answers import read_answers
from .study_questions import CRITERIA, KINDS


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
