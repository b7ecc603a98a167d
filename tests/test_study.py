"""The human-evaluation study (supplementary Sec. 2.7): simulated participants, safe appends, the score table."""
import fcntl
import json
import multiprocessing as mp
import time
import warnings

import numpy as np
import pytest
import torch
from scipy.stats import norm

from oohmg_lite.classroom import study as S
from oohmg_lite.errors import OohmgError

POSE_Q = {"ours": 1.0, "avatarclip": 0.4, "matching": 0.0}
MOTION_Q = {"ours": 1.0, "motionclip": 0.5, "avatarclip": 0.2, "interpolation": -0.4}


def questions(n_pose=10, n_motion=10, T=6):
    g = torch.Generator().manual_seed(0)
    qs = S.make_questions([f"pose text {i}" for i in range(n_pose)],
                          {m: 0.3 * torch.randn(n_pose, 24, 3, generator=g) for m in POSE_Q}, "pose")
    if n_motion:
        qs += S.make_questions([f"motion text {i}" for i in range(n_motion)],
                               {m: 0.3 * torch.randn(n_motion, T, 24, 3, generator=g) for m in MOTION_Q}, "motion")
    return qs


def expected_score(quality, method, noise):
    """Thurstone model: score = 1 + number of methods beaten; P(beat j) = Phi((q_i - q_j) / (noise sqrt 2))."""
    return 1 + sum(norm.cdf((quality[method] - quality[o]) / (noise * np.sqrt(2))) for o in quality if o != method)


def test_scores_and_ranks():
    assert S.rank_scores({"a": 1, "b": 2, "c": 3}) == {"a": 3, "b": 2, "c": 1}
    assert S.rank_scores({"a": 2, "b": 4, "c": 1, "d": 3}) == {"a": 3, "b": 1, "c": 4, "d": 2}
    with pytest.raises(OohmgError, match="each used once"):
        S.check_ranks({"a": 1, "b": 1, "c": 2}, ["a", "b", "c"])
    with pytest.raises(OohmgError, match="expected a rank"):
        S.check_ranks({"a": 1, "b": 2}, ["a", "b", "c"])


def test_presentation_order_is_shuffled_and_reproducible():
    qs = questions(25, 0)
    orders = [tuple(S.presentation_order(q, "p1")) for q in qs]
    assert len(set(orders)) > 3  # 6 possible orders of 3 methods: they vary across questions
    assert orders == [tuple(S.presentation_order(q, "p1")) for q in qs]  # the same after a restart
    assert orders != [tuple(S.presentation_order(q, "p2")) for q in qs]  # and differ between participants
    assert all(sorted(o) == sorted(POSE_Q) for o in orders)


def test_aggregate_recovers_true_ordering(tmp_path):
    qs = questions()
    path = tmp_path / "answers.jsonl"
    noise = 1.0
    for s in range(25):
        S.simulate_participant(qs, {**POSE_Q, **MOTION_Q}, noise=noise, seed=s, path=path)
    table = S.aggregate(path, n_boot=1000)
    assert table.n_participants == 25 and table.n_records == 25 * 20 and not table.corrupt
    for c in S.CRITERIA:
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
        S.simulate_participant(qs, {**POSE_Q, **MOTION_Q}, noise=0.0, seed=s, path=path)
    table = S.aggregate([path])
    for kind, q in (("pose", POSE_Q), ("motion", MOTION_Q)):
        best_first = sorted(q, key=lambda m: -q[m])
        for i, m in enumerate(best_first):
            r = table.get(kind, m, "consistency")
            assert r.ci_low <= len(q) - i <= r.ci_high and r.mean == len(q) - i
            assert r.rank_counts[i] == 25 * 5
    md = S.score_table_markdown(table)
    assert "| ours | 3.00 [3.00, 3.00] | 3.00 [3.00, 3.00] | 125 |" in md
    assert md.index("**pose**") < md.index("**motion**") and "| interpolation | 1.00" in md


def test_corrupt_lines_are_skipped_and_counted(tmp_path):
    qs = questions(4, 0)
    path = tmp_path / "a.jsonl"
    S.simulate_participant(qs[:2], POSE_Q, noise=0.3, seed=0, path=path)
    good = json.loads(path.read_text().splitlines()[0])
    bad_rank = {**good, "question": "pose-03", "realness": {"ours": 1, "avatarclip": 1, "matching": 2}}
    with open(path, "a") as f:
        f.write("{not json\n")
        f.write(json.dumps({"participant": "x"}) + "\n")
        f.write(json.dumps(bad_rank) + "\n")
        f.write('{"participant": "sim-000", "question": "pose-')  # a crash mid-line, no newline
    # the next append still lands on a line of its own
    S.simulate_participant(qs[2:3], POSE_Q, noise=0.3, seed=0, path=path)
    read = S.read_answers(path)
    assert len(read.records) == 3 and [c[1] for c in read.corrupt] == [3, 4, 5, 6]
    assert "missing" in read.corrupt[1][2] and "realness" in read.corrupt[2][2]
    with pytest.warns(UserWarning, match="skipped 4 corrupt"):
        table = S.aggregate(path)
    assert len(table.corrupt) == 4 and table.n_records == 3
    assert "4 corrupt line(s)" in S.score_table_markdown(table)
    assert S.answered_questions(path, "sim-000") == {"pose-00", "pose-01", "pose-02"}


def test_deeply_nested_line_is_skipped_like_other_corrupt_lines(tmp_path):
    qs = questions(3, 0)
    path = tmp_path / "a.jsonl"
    S.simulate_participant(qs[:1], POSE_Q, noise=0.3, seed=0, path=path)
    good = json.loads(path.read_text().splitlines()[0])
    with open(path, "a") as f:
        f.write("[" * 100_000 + "]" * 100_000 + "\n")              # json.loads: RecursionError
        f.write(json.dumps({**good, "question": "pose-01", "realness": [[[1]]]}) + "\n")
    S.simulate_participant(qs[2:3], POSE_Q, noise=0.3, seed=0, path=path)
    read = S.read_answers(path)
    assert len(read.records) == 2 and [c[1] for c in read.corrupt] == [2, 3]
    assert "nested too deeply" in read.corrupt[0][2]
    with pytest.warns(UserWarning, match="skipped 2 corrupt"):
        table = S.aggregate(path)
    assert table.n_records == 2 and len(table.corrupt) == 2


def test_duplicates_and_bad_paths(tmp_path):
    qs = questions(3, 0)
    path = tmp_path / "a.jsonl"
    S.simulate_participant(qs, POSE_Q, noise=0.5, seed=1, path=path)
    S.simulate_participant(qs, POSE_Q, noise=0.5, seed=1, path=path)  # the same session twice
    table = S.aggregate(path)
    assert table.duplicates == 3 and table.n_records == 3
    with pytest.raises(OohmgError, match="does not exist"):
        S.aggregate(tmp_path / "missing.jsonl")
    blocker = tmp_path / "f"
    blocker.write_text("")
    with pytest.raises(OohmgError, match="cannot append"):
        S.append_answer(blocker / "a.jsonl", {"x": 1})


RECORD = {"participant": "p", "question": "q", "kind": "pose", "realness": {"a": 1, "b": 2},
          "consistency": {"a": 2, "b": 1}, "pad": "x" * 20000}  # ~20 kB lines: several 4 kB pieces


def _naive_append(path, record):
    """A writer without the lock that writes a line in pieces: what append_answer must not be."""
    line = json.dumps(record) + "\n"
    with open(path, "a") as f:
        for i in range(0, len(line), 4096):
            f.write(line[i:i + 4096])
            f.flush()
            time.sleep(0.0005)


def _writer(path, who, n, barrier, naive=False):
    barrier.wait()  # both processes write at the same moment
    for i in range(n):
        (_naive_append if naive else S.append_answer)(path, {**RECORD, "participant": who, "question": f"q{i}"})


def _race(path, naive):
    ctx = mp.get_context("fork")
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=_writer, args=(str(path), f"proc-{k}", 40, barrier, naive)) for k in (1, 2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0


def test_two_processes_append_without_interleaving(tmp_path):
    # control: the race does tear lines written in pieces without a lock, so the test below can fail
    _race(tmp_path / "naive.jsonl", naive=True)
    assert len(S.read_answers(tmp_path / "naive.jsonl").corrupt) > 0
    path = tmp_path / "shared.jsonl"
    _race(path, naive=False)
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) == 81
    recs = [json.loads(ln) for ln in lines[:-1]]  # every line is one whole record
    assert sorted(r["participant"] for r in recs) == ["proc-1"] * 40 + ["proc-2"] * 40
    for who in ("proc-1", "proc-2"):  # and each process's lines are in its own order
        assert [r["question"] for r in recs if r["participant"] == who] == [f"q{i}" for i in range(40)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert S.aggregate(path).n_records == 80


def test_append_waits_for_the_lock(tmp_path):
    path = tmp_path / "locked.jsonl"
    path.touch()
    ctx = mp.get_context("fork")
    with open(path, "ab") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)  # another participant's writer is mid-line
        child = ctx.Process(target=S.append_answer, args=(str(path), RECORD))
        child.start()
        time.sleep(0.5)
        assert path.read_bytes() == b"" and child.is_alive()  # it waits
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    child.join(10)
    assert child.exitcode == 0 and json.loads(path.read_text())["pad"] == RECORD["pad"]


def test_question_validation():
    with pytest.raises(OohmgError, match="at least 2 methods"):
        S.StudyQuestion("q", "pose", "t", {"a": torch.zeros(24, 3)})
    with pytest.raises(OohmgError, match=r"\(T, 24, 3\)"):
        S.StudyQuestion("q", "motion", "t", {"a": torch.zeros(24, 3), "b": torch.zeros(24, 3)})
    with pytest.raises(OohmgError, match="kind"):
        S.StudyQuestion("q", "video", "t", {"a": torch.zeros(24, 3), "b": torch.zeros(24, 3)})
    with pytest.raises(OohmgError, match="2 results for 3 texts"):
        S.make_questions(["a", "b", "c"], {"m": torch.zeros(2, 24, 3), "n": torch.zeros(3, 24, 3)}, "pose")


def test_widget_clicks_write_unshuffled_answers(tmp_path):
    qs = questions(2, 1, T=4)
    path = tmp_path / "w.jsonl"
    w = S.StudyWidget(qs, "alice", path, dpi=30)
    assert w.progress.value == "question 1 of 3" and "pose text 0" in w.prompt.value
    assert len(w.items_box.children) == 3 and len(w.selectors) == 3
    shown = list(w.order)
    # an invalid ranking (two firsts) is refused: nothing written, same question
    for i, sel in enumerate(w.selectors):
        sel["realness"].value = 1
        sel["consistency"].value = i + 1
    w.next_button.click()
    assert not path.exists() and "realness" in w.status.value and w.progress.value == "question 1 of 3"
    # rank the shown items C > A > B for realness and A > B > C for consistency
    for i, r in enumerate([2, 3, 1]):
        w.selectors[i]["realness"].value = r
    w.next_button.click()
    assert w.progress.value == "question 2 of 3"
    (rec,) = [json.loads(x) for x in path.read_text().splitlines()]
    assert rec["participant"] == "alice" and rec["question"] == "pose-00" and rec["order"] == shown
    assert rec["realness"] == {shown[0]: 2, shown[1]: 3, shown[2]: 1}
    assert rec["consistency"] == {shown[0]: 1, shown[1]: 2, shown[2]: 3}
    assert set(rec["realness"]) == set(POSE_Q)  # the file holds real method names, not A/B/C
    # a new session of the same participant resumes at question 2; another participant starts at 1
    w2 = S.StudyWidget(qs, "alice", path, dpi=30)
    assert w2.progress.value == "question 2 of 3" and w2.current.id == "pose-01"
    assert S.StudyWidget(qs, "bob", path, dpi=30).current.id == "pose-00"
    for q_left in range(2):
        n = len(w2.order)
        for i in range(n):
            w2.selectors[i]["realness"].value = i + 1
            w2.selectors[i]["consistency"].value = n - i
        w2.next_button.click()
    assert w2.finished and w2.next_button.disabled and "Thank you" in w2.progress.value
    recs = S.read_answers(path).records
    assert [r["question"] for r in recs] == ["pose-00", "pose-01", "motion-00"]
    assert recs[2]["kind"] == "motion" and len(recs[2]["realness"]) == 4


def test_widget_3d_view_builds_viewers(tmp_path):
    from oohmg_lite.classroom import widgets
    qs = questions(1, 1, T=3)
    w = S.StudyWidget(qs, "carol", tmp_path / "w.jsonl", view="3d")
    views = [card.children[1] for card in w.items_box.children]
    assert len(views) == 3 and all(isinstance(v, widgets.PoseViewer) for v in views)
    for i in range(3):
        w.selectors[i]["realness"].value = w.selectors[i]["consistency"].value = i + 1
    w.next_button.click()
    views = [card.children[1] for card in w.items_box.children]
    assert len(views) == 4 and all(isinstance(v, widgets.MotionPlayer) for v in views)
    assert all(v.fps == 20 and v.browser_playback for v in views)  # the motions' own 20 fps, not the player's 30


# ---------------------------------------------------------------------------------- build_study & co.
def fake_pose_methods():
    """Deterministic stand-ins: each method's pose for a text is a function of (method, text)."""
    def gen(offset):
        def f(texts):
            return torch.stack([torch.full((24, 3), offset + 0.01 * len(t)) for t in texts])
        return f
    return {"oohmg": gen(0.0), "matching": gen(0.1), "vposer_optimize": gen(0.2)}


def fake_motion_methods():
    def gen(offset):
        def f(texts, T):
            return [(torch.full((T, 24, 3), offset + 0.01 * len(t)), torch.zeros(T, 3)) for t in texts]
        return f
    return {m: gen(0.1 * i) for i, m in enumerate(S.MOTION_METHODS)}


def test_study_texts_split_and_shuffle():
    p, m = S.study_texts()
    assert len(p) == len(m) == 25 and not set(p) & set(m) and set(p) | set(m) == set(S.STUDY_TEXTS)
    assert S.study_texts() == (p, m)  # the same study after a restart
    p1, _ = S.study_texts(seed=1)
    assert set(p1) != set(p)  # another seed puts other texts in the pose half
    few = [f"t{i}" for i in range(10)]
    p, m = S.study_texts(few, 6, 6)
    assert len(p) == len(m) == 6 and len(set(p) & set(m)) == 2  # 10 texts, 12 questions: 2 shared
    with pytest.raises(OohmgError, match="too few"):
        S.study_texts(few, 11, 0)
    with pytest.raises(OohmgError, match="distinct"):
        S.study_texts(["a", "a", "b"], 1, 1)
    with pytest.raises(OohmgError, match="at least one question"):
        S.study_texts(few, 0, 0)


def test_build_study_makes_the_papers_questionnaire():
    qs = S.build_study(pose_methods=fake_pose_methods(), motion_methods=fake_motion_methods(), T=8)
    assert [q.kind for q in qs] == ["pose"] * 25 + ["motion"] * 25
    assert [q.id for q in qs[:2]] == ["pose-00", "pose-01"] and qs[25].id == "motion-00"
    assert all(q.methods == sorted(S.POSE_METHODS) for q in qs[:25])
    assert all(q.methods == sorted(S.MOTION_METHODS) for q in qs[25:])
    pose_texts, motion_texts = S.study_texts()
    assert [q.text for q in qs[:25]] == pose_texts and [q.text for q in qs[25:]] == motion_texts
    # each result is the one its method made for that question's text
    q = qs[3]
    assert torch.allclose(q.items["matching"], torch.full((24, 3), 0.1 + 0.01 * len(q.text)))
    m = qs[30].items["interpolation"]
    assert m.pose.shape == (8, 24, 3) and m.trans.shape == (8, 3) and m.fps == 20.0
    # presentation orders over 4 motion methods vary (24 possible orders)
    assert len({tuple(S.presentation_order(q, "p1")) for q in qs[25:]}) > 5
    # rebuilt, the questions keep their ids and texts: saved answers still refer to them
    again = S.build_study(pose_methods=fake_pose_methods(), motion_methods=fake_motion_methods(), T=8)
    assert [(q.id, q.text) for q in again] == [(q.id, q.text) for q in qs]
    only_pose = S.build_study(n_motion=0, pose_methods=fake_pose_methods())
    assert len(only_pose) == 25 and {q.kind for q in only_pose} == {"pose"}


def test_build_study_refuses_bad_methods():
    with pytest.raises(OohmgError, match="at least 2 methods"):
        S.build_study(n_motion=0, pose_methods={"oohmg": fake_pose_methods()["oohmg"]})
    short = {**fake_pose_methods(), "broken": lambda texts: torch.zeros(len(texts) - 1, 24, 3)}
    with pytest.raises(OohmgError, match="24 results for 25 texts"):
        S.build_study(n_motion=0, pose_methods=short)
    with pytest.raises(OohmgError, match="unknown pose method"):
        S.default_pose_methods(["oohmg", "avatarclip"])
    with pytest.raises(OohmgError, match="unknown motion method"):
        S.default_motion_methods(["motionclip"])


def test_answers_path_and_files(tmp_path):
    assert S.answers_path(tmp_path, "alice").name == "alice.jsonl"
    p = S.answers_path(tmp_path, " Anna Müller/../x ")
    assert p.parent == tmp_path and "/" not in p.name and p.name == "Anna_M_ller_.._x.jsonl"
    with pytest.raises(OohmgError, match="non-empty"):
        S.answers_path(tmp_path, "  ")
    with pytest.raises(OohmgError, match="no usable file name"):
        S.answers_path(tmp_path, "..")
    assert S.answer_files(tmp_path / "none") == []
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(OohmgError, match="not a folder"):
        S.answer_files(tmp_path / "notes.txt")


def test_simulated_class_aggregates_from_a_folder(tmp_path):
    qs = S.build_study(pose_methods=fake_pose_methods(), motion_methods=fake_motion_methods(), T=4,
                       n_pose=6, n_motion=6)
    quality = {"oohmg": 1.0, "vposer_optimize": 0.5, "matching": 0.0,
               "oohmg_no_initial_pose": 0.8, "interpolation": -0.5, "matching_window": 0.2}
    paths = S.simulate_class(qs, tmp_path / "answers", quality, n=12, noise=0.7)
    assert len(paths) == 12 and S.answer_files(tmp_path / "answers") == sorted(paths)
    assert all(len(S.read_answers(p).records) == 12 for p in paths)
    table = S.aggregate(S.answer_files(tmp_path / "answers"), n_boot=500)
    assert table.n_participants == 12 and table.n_records == 144 and table.duplicates == 0
    assert table.ordering("pose", "realness") == ["oohmg", "vposer_optimize", "matching"]
    assert table.ordering("motion", "consistency") == ["oohmg", "oohmg_no_initial_pose", "matching_window",
                                                        "interpolation"]
    # 3 pose methods score 3/2/1, 4 motion methods 4/3/2/1: means sum to 6 and 10
    assert abs(sum(table.get("pose", m, "consistency").mean for m in S.POSE_METHODS) - 6) < 1e-9
    assert abs(sum(table.get("motion", m, "realness").mean for m in S.MOTION_METHODS) - 10) < 1e-9
    with pytest.raises(OohmgError, match="positive integer"):
        S.simulate_class(qs, tmp_path, quality, n=0)


def test_pictures_of_questions_and_scores(tmp_path):
    qs = S.build_study(pose_methods=fake_pose_methods(), motion_methods=fake_motion_methods(), T=10,
                       n_pose=2, n_motion=2)
    fig = S.question_figure(qs[0], "p1", mesh=False)
    assert len(fig.axes) == 3 and [a.get_title() for a in fig.axes] == ["A", "B", "C"]
    assert [a.get_title() for a in S.question_figure(qs[0], "p1").axes] == ["A", "B", "C"]  # the body, in 3D
    fig = S.question_figure(qs[2], "p1", frames=4, mesh=False)
    titles = [a.get_title() for a in fig.axes]
    assert len(titles) == 16 and titles[:4] == ["A  frame 0", "A  frame 3", "A  frame 6", "A  frame 9"]
    assert titles[-1] == "D  frame 9"
    quality = dict(zip(S.POSE_METHODS + S.MOTION_METHODS[1:], [1.0, 0.0, 0.5, 0.8, -0.5, 0.2]))
    table = S.aggregate(S.simulate_class(qs, tmp_path, quality, n=5, noise=0.0), n_boot=200)
    fig = S.score_table_figure(table)
    pose_ax, motion_ax = fig.axes
    heights = sorted(round(p.get_height(), 6) for p in pose_ax.patches)
    assert heights == [1, 1, 2, 2, 3, 3]  # noiseless: each criterion scores 3 / 2 / 1 exactly
    assert len(motion_ax.patches) == 8 and max(p.get_height() for p in motion_ax.patches) == 4
    assert S.score_table_figure(table).axes[0].get_xticklabels()[0].get_text() == "oohmg"
    empty = S.StudyTable([], 0, 0, [], 0)
    with pytest.raises(OohmgError, match="no scores"):
        S.score_table_figure(empty)
