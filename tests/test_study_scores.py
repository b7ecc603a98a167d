"""The study's score table (``oohmg_lite.classroom.study_scores``): simulated participants with known
qualities, recovered by the means and covered by the bootstrap intervals; Markdown and figure."""
import numpy as np
import pytest
from scipy.stats import norm

from oohmg_lite.classroom.study_answers import simulate_class, simulate_participant
from oohmg_lite.classroom.study_questions import CRITERIA
from oohmg_lite.classroom.study_scores import StudyTable, aggregate, score_table_figure, score_table_markdown
from oohmg_lite.errors import OohmgError
from test_study_questions import MOTION_Q, POSE_Q, questions  # helpers, not tests: nothing is collected twice


def expected_score(quality, method, noise):
    """Thurstone model: score = 1 + number of methods beaten; P(beat j) = Phi((q_i - q_j) / (noise sqrt 2))."""
    return 1 + sum(norm.cdf((quality[method] - quality[o]) / (noise * np.sqrt(2))) for o in quality if o != method)


def test_aggregate_recovers_true_ordering(tmp_path):
    qs = questions()
    path = tmp_path / "answers.jsonl"
    noise = 1.0
    for s in range(25):
        simulate_participant(qs, {**POSE_Q, **MOTION_Q}, noise=noise, seed=s, path=path)
    table = aggregate(path, n_boot=1000)
    assert table.n_participants == 25 and table.n_records == 25 * 20 and not table.corrupt
    for c in CRITERIA:
        assert table.ordering("pose", c) == ["ours", "avatarclip", "matching"]
        assert table.ordering("motion", c) == ["ours", "motionclip", "avatarclip", "interpolation"]
    # scores of a question sum to 1 + 2 + ... + n, so the means do too
    assert abs(sum(table.get("pose", m, "realness").mean for m in POSE_Q) - 6) < 1e-9
    assert abs(sum(table.get("motion", m, "consistency").mean for m in MOTION_Q) - 10) < 1e-9
    # the intervals are near the model's expected scores: within 3 half-widths everywhere, and inside for
    # most rows (8 of 14 with these seeds; rows of one kind are negatively correlated, their sum is fixed)
    inside, rows = 0, table.rows
    for r in rows:
        q = POSE_Q if r.kind == "pose" else MOTION_Q
        e = expected_score(q, r.method, noise)
        half = (r.ci_high - r.ci_low) / 2
        assert 0.02 < half < 0.3 and abs(r.mean - e) < 3 * half
        assert abs((r.t_high - r.t_low) / 2 - half) < 0.5 * half  # bootstrap and t agree in width
        inside += r.ci_low <= e <= r.ci_high
        assert r.n_answers == 250 and sum(r.rank_counts) == 250
    assert inside >= 0.5 * len(rows)


def test_noiseless_ci_contains_exact_score(tmp_path):
    qs = questions(5, 5)
    path = tmp_path / "a.jsonl"
    for s in range(25):
        simulate_participant(qs, {**POSE_Q, **MOTION_Q}, noise=0.0, seed=s, path=path)
    table = aggregate([path])
    for kind, q in (("pose", POSE_Q), ("motion", MOTION_Q)):
        best_first = sorted(q, key=lambda m: -q[m])
        for i, m in enumerate(best_first):
            r = table.get(kind, m, "consistency")
            assert r.ci_low <= len(q) - i <= r.ci_high and r.mean == len(q) - i
            assert r.rank_counts[i] == 25 * 5
    md = score_table_markdown(table)
    assert "| ours | 3.00 [3.00, 3.00] | 3.00 [3.00, 3.00] | 125 |" in md
    assert md.index("**pose**") < md.index("**motion**") and "| interpolation | 1.00" in md


def test_score_table_figure(tmp_path):
    qs = questions(2, 2, T=4)
    table = aggregate(simulate_class(qs, tmp_path, {**POSE_Q, **MOTION_Q}, n=5, noise=0.0), n_boot=200)
    fig = score_table_figure(table)
    pose_ax, motion_ax = fig.axes
    heights = sorted(round(p.get_height(), 6) for p in pose_ax.patches)
    assert heights == [1, 1, 2, 2, 3, 3]  # noiseless: each criterion scores 3 / 2 / 1 exactly
    assert len(motion_ax.patches) == 8 and max(p.get_height() for p in motion_ax.patches) == 4
    assert score_table_figure(table).axes[0].get_xticklabels()[0].get_text() == "ours"  # best first
    empty = StudyTable([], 0, 0, [], 0)
    with pytest.raises(OohmgError, match="no scores"):
        score_table_figure(empty)
