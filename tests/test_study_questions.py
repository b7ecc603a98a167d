"""The study's questions (``oohmg_lite.classroom.study_questions``): ranks -> scores, the seeded
presentation order, question checks. Its ``questions`` helper makes the questions the other study tests use."""
import pytest
import torch

from oohmg_lite.classroom.study_questions import (StudyQuestion, check_ranks, make_questions, presentation_order,
                                                  rank_scores)
from oohmg_lite.errors import OohmgError

POSE_Q = {"ours": 1.0, "avatarclip": 0.4, "matching": 0.0}
MOTION_Q = {"ours": 1.0, "motionclip": 0.5, "avatarclip": 0.2, "interpolation": -0.4}


def questions(n_pose=10, n_motion=10, T=6):
    g = torch.Generator().manual_seed(0)
    qs = make_questions([f"pose text {i}" for i in range(n_pose)],
                        {m: 0.3 * torch.randn(n_pose, 24, 3, generator=g) for m in POSE_Q}, "pose")
    if n_motion:
        qs += make_questions([f"motion text {i}" for i in range(n_motion)],
                             {m: 0.3 * torch.randn(n_motion, T, 24, 3, generator=g) for m in MOTION_Q}, "motion")
    return qs


def test_scores_and_ranks():
    assert rank_scores({"a": 1, "b": 2, "c": 3}) == {"a": 3, "b": 2, "c": 1}
    assert rank_scores({"a": 2, "b": 4, "c": 1, "d": 3}) == {"a": 3, "b": 1, "c": 4, "d": 2}
    with pytest.raises(OohmgError, match="each used once"):
        check_ranks({"a": 1, "b": 1, "c": 2}, ["a", "b", "c"])
    with pytest.raises(OohmgError, match="expected a rank"):
        check_ranks({"a": 1, "b": 2}, ["a", "b", "c"])


def test_presentation_order_is_shuffled_and_reproducible():
    qs = questions(25, 0)
    orders = [tuple(presentation_order(q, "p1")) for q in qs]
    assert len(set(orders)) > 3  # 6 possible orders of 3 methods: they vary across questions
    assert orders == [tuple(presentation_order(q, "p1")) for q in qs]  # the same after a restart
    assert orders != [tuple(presentation_order(q, "p2")) for q in qs]  # and differ between participants
    assert all(sorted(o) == sorted(POSE_Q) for o in orders)


def test_question_validation():
    with pytest.raises(OohmgError, match="at least 2 methods"):
        StudyQuestion("q", "pose", "t", {"a": torch.zeros(24, 3)})
    with pytest.raises(OohmgError, match=r"\(T, 24, 3\)"):
        StudyQuestion("q", "motion", "t", {"a": torch.zeros(24, 3), "b": torch.zeros(24, 3)})
    with pytest.raises(OohmgError, match="kind"):
        StudyQuestion("q", "video", "t", {"a": torch.zeros(24, 3), "b": torch.zeros(24, 3)})
    with pytest.raises(OohmgError, match="2 results for 3 texts"):
        make_questions(["a", "b", "c"], {"m": torch.zeros(2, 24, 3), "n": torch.zeros(3, 24, 3)}, "pose")
