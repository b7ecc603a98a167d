"""The kit's study (``oohmg_lite.classroom.study``): its texts and questionnaire (supplementary Sec. 2.7), a
simulated class read back from a folder, and every name of the study still importable from here.

The pieces have their own tests: ``test_study_questions``, ``test_study_answers``, ``test_study_scores``,
``test_study_widget``."""
import importlib

import pytest
import torch

from oohmg_lite.classroom import study as S
from oohmg_lite.errors import OohmgError

PIECES = ("study_questions", "study_answers", "study_scores", "study_widget")


def test_every_name_of_the_study_is_importable_from_study():
    """Notebook 06 and users write ``study.aggregate``: each public name of a piece is re-exported as the
    same object, and the flat ``from oohmg_lite import study`` (PEP 562) is this module."""
    for piece in PIECES:
        mod = importlib.import_module(f"oohmg_lite.classroom.{piece}")
        public = [n for n, v in vars(mod).items()
                  if not n.startswith("_") and getattr(v, "__module__", None) == mod.__name__]
        assert public and all(getattr(S, n) is getattr(mod, n) for n in public), piece
        assert set(public) <= set(S.__all__), piece
    for n in ("KINDS", "CRITERIA", "QUERIES", "RECORD_VERSION"):
        assert getattr(S, n) is getattr(importlib.import_module("oohmg_lite.classroom.study_questions"), n)
    assert all(hasattr(S, n) for n in S.__all__)
    from oohmg_lite import study
    assert study is S


def test_study_method_names_and_their_old_aliases():
    """The study spells its methods its own way (they key the answer files; see the note in ``study``): the
    old names are the same tuples, and every method has a label."""
    from oohmg_lite.eval import methods
    assert S.POSE_METHODS is S.STUDY_POSE_METHODS and S.MOTION_METHODS is S.STUDY_MOTION_METHODS
    assert S.STUDY_POSE_METHODS == ("oohmg", "matching", "vposer_optimize")
    assert S.STUDY_POSE_METHODS != methods.POSE_METHODS
    assert set(S.STUDY_POSE_METHODS + S.STUDY_MOTION_METHODS) <= set(S.METHOD_LABELS)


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
    return {m: gen(0.1 * i) for i, m in enumerate(S.STUDY_MOTION_METHODS)}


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
    assert all(q.methods == sorted(S.STUDY_POSE_METHODS) for q in qs[:25])
    assert all(q.methods == sorted(S.STUDY_MOTION_METHODS) for q in qs[25:])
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
    assert abs(sum(table.get("pose", m, "consistency").mean for m in S.STUDY_POSE_METHODS) - 6) < 1e-9
    assert abs(sum(table.get("motion", m, "realness").mean for m in S.STUDY_MOTION_METHODS) - 10) < 1e-9
    with pytest.raises(OohmgError, match="positive integer"):
        S.simulate_class(qs, tmp_path, quality, n=0)
