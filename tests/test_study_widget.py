"""What a participant sees (``oohmg_lite.classroom.study_widget``): the questionnaire widget driven by
clicks, its 3D view, the static picture of a question."""
import json

from oohmg_lite.classroom.study_answers import read_answers
from oohmg_lite.classroom.study_widget import StudyWidget, question_figure
from test_study_questions import POSE_Q, questions  # helpers, not tests: nothing is collected twice


def test_widget_clicks_write_unshuffled_answers(tmp_path):
    qs = questions(2, 1, T=4)
    path = tmp_path / "w.jsonl"
    w = StudyWidget(qs, "alice", path, dpi=30)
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
    w2 = StudyWidget(qs, "alice", path, dpi=30)
    assert w2.progress.value == "question 2 of 3" and w2.current.id == "pose-01"
    assert StudyWidget(qs, "bob", path, dpi=30).current.id == "pose-00"
    for q_left in range(2):
        n = len(w2.order)
        for i in range(n):
            w2.selectors[i]["realness"].value = i + 1
            w2.selectors[i]["consistency"].value = n - i
        w2.next_button.click()
    assert w2.finished and w2.next_button.disabled and "Thank you" in w2.progress.value
    recs = read_answers(path).records
    assert [r["question"] for r in recs] == ["pose-00", "pose-01", "motion-00"]
    assert recs[2]["kind"] == "motion" and len(recs[2]["realness"]) == 4


def test_widget_3d_view_builds_viewers(tmp_path):
    from oohmg_lite.classroom import widgets
    qs = questions(1, 1, T=3)
    w = StudyWidget(qs, "carol", tmp_path / "w.jsonl", view="3d")
    views = [card.children[1] for card in w.items_box.children]
    assert len(views) == 3 and all(isinstance(v, widgets.PoseViewer) for v in views)
    for i in range(3):
        w.selectors[i]["realness"].value = w.selectors[i]["consistency"].value = i + 1
    w.next_button.click()
    views = [card.children[1] for card in w.items_box.children]
    assert len(views) == 4 and all(isinstance(v, widgets.MotionPlayer) for v in views)
    assert all(v.fps == 20 and v.browser_playback for v in views)  # the motions' own 20 fps, not the player's 30


def test_question_figure_shows_the_participants_order():
    qs = questions(2, 2, T=10)
    fig = question_figure(qs[0], "p1", mesh=False)
    assert len(fig.axes) == 3 and [a.get_title() for a in fig.axes] == ["A", "B", "C"]
    assert [a.get_title() for a in question_figure(qs[0], "p1").axes] == ["A", "B", "C"]  # the body, in 3D
    fig = question_figure(qs[2], "p1", frames=4, mesh=False)
    titles = [a.get_title() for a in fig.axes]
    assert len(titles) == 16 and titles[:4] == ["A  frame 0", "A  frame 3", "A  frame 6", "A  frame 9"]
    assert titles[-1] == "D  frame 9"
