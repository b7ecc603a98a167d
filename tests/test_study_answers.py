"""The study's answer files (``oohmg_lite.classroom.study_answers``): corrupt lines skipped and counted,
two processes appending without interleaving, the lock, file names from participants."""
import fcntl
import json
import multiprocessing as mp
import time
import warnings

import pytest

from oohmg_lite.classroom.study_answers import (answer_files, answered_questions, answers_path, append_answer,
                                                read_answers, simulate_participant)
from oohmg_lite.classroom.study_scores import aggregate, score_table_markdown
from oohmg_lite.errors import OohmgError
from test_study_questions import POSE_Q, questions  # helpers, not tests: nothing is collected twice


def test_corrupt_lines_are_skipped_and_counted(tmp_path):
    qs = questions(4, 0)
    path = tmp_path / "a.jsonl"
    simulate_participant(qs[:2], POSE_Q, noise=0.3, seed=0, path=path)
    good = json.loads(path.read_text().splitlines()[0])
    bad_rank = {**good, "question": "pose-03", "realness": {"ours": 1, "avatarclip": 1, "matching": 2}}
    with open(path, "a") as f:
        f.write("{not json\n")
        f.write(json.dumps({"participant": "x"}) + "\n")
        f.write(json.dumps(bad_rank) + "\n")
        f.write('{"participant": "sim-000", "question": "pose-')  # a crash mid-line, no newline
    # the next append still lands on a line of its own
    simulate_participant(qs[2:3], POSE_Q, noise=0.3, seed=0, path=path)
    read = read_answers(path)
    assert len(read.records) == 3 and [c[1] for c in read.corrupt] == [3, 4, 5, 6]
    assert "missing" in read.corrupt[1][2] and "realness" in read.corrupt[2][2]
    with pytest.warns(UserWarning, match="skipped 4 corrupt"):
        table = aggregate(path)
    assert len(table.corrupt) == 4 and table.n_records == 3
    assert "4 corrupt line(s)" in score_table_markdown(table)
    assert answered_questions(path, "sim-000") == {"pose-00", "pose-01", "pose-02"}


def test_deeply_nested_line_is_skipped_like_other_corrupt_lines(tmp_path):
    qs = questions(3, 0)
    path = tmp_path / "a.jsonl"
    simulate_participant(qs[:1], POSE_Q, noise=0.3, seed=0, path=path)
    good = json.loads(path.read_text().splitlines()[0])
    with open(path, "a") as f:
        f.write("[" * 100_000 + "]" * 100_000 + "\n")              # json.loads: RecursionError
        f.write(json.dumps({**good, "question": "pose-01", "realness": [[[1]]]}) + "\n")
    simulate_participant(qs[2:3], POSE_Q, noise=0.3, seed=0, path=path)
    read = read_answers(path)
    assert len(read.records) == 2 and [c[1] for c in read.corrupt] == [2, 3]
    assert "nested too deeply" in read.corrupt[0][2]
    with pytest.warns(UserWarning, match="skipped 2 corrupt"):
        table = aggregate(path)
    assert table.n_records == 2 and len(table.corrupt) == 2


def test_duplicates_and_bad_paths(tmp_path):
    qs = questions(3, 0)
    path = tmp_path / "a.jsonl"
    simulate_participant(qs, POSE_Q, noise=0.5, seed=1, path=path)
    simulate_participant(qs, POSE_Q, noise=0.5, seed=1, path=path)  # the same session twice
    table = aggregate(path)
    assert table.duplicates == 3 and table.n_records == 3
    with pytest.raises(OohmgError, match="does not exist"):
        aggregate(tmp_path / "missing.jsonl")
    blocker = tmp_path / "f"
    blocker.write_text("")
    with pytest.raises(OohmgError, match="cannot append"):
        append_answer(blocker / "a.jsonl", {"x": 1})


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
        (_naive_append if naive else append_answer)(path, {**RECORD, "participant": who, "question": f"q{i}"})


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
    assert len(read_answers(tmp_path / "naive.jsonl").corrupt) > 0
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
        assert aggregate(path).n_records == 80


def test_append_waits_for_the_lock(tmp_path):
    path = tmp_path / "locked.jsonl"
    path.touch()
    ctx = mp.get_context("fork")
    with open(path, "ab") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)  # another participant's writer is mid-line
        child = ctx.Process(target=append_answer, args=(str(path), RECORD))
        child.start()
        time.sleep(0.5)
        assert path.read_bytes() == b"" and child.is_alive()  # it waits
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    child.join(10)
    assert child.exitcode == 0 and json.loads(path.read_text())["pad"] == RECORD["pad"]


def test_answers_path_and_files(tmp_path):
    assert answers_path(tmp_path, "alice").name == "alice.jsonl"
    p = answers_path(tmp_path, " Anna Müller/../x ")
    assert p.parent == tmp_path and "/" not in p.name and p.name == "Anna_M_ller_.._x.jsonl"
    with pytest.raises(OohmgError, match="non-empty"):
        answers_path(tmp_path, "  ")
    with pytest.raises(OohmgError, match="no usable file name"):
        answers_path(tmp_path, "..")
    assert answer_files(tmp_path / "none") == []
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(OohmgError, match="not a folder"):
        answer_files(tmp_path / "notes.txt")
