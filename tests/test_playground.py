"""The playground of notebook 07, driven from Python through the same callbacks its buttons call.

Most tests use stand-in methods (known poses per text, the FakeTeacher's scores) so that every number is
known; the motion tests use the shipped motion model; one test loads the shipped models and measures the
response time the issue asks for (poses within a second on two cores).
"""
import base64
import re
import time

import numpy as np
import pytest
import torch

from oohmg_lite.classroom import playground as P
from oohmg_lite.captions import example_pose
from oohmg_lite.errors import OohmgError
from oohmg_lite.export import read_bvh, read_glb
from oohmg_lite.classroom.widgets import MotionPlayer
from stand_ins import FakeTeacher

CONCEPT_OF = {"arms": "arms up", "squat": "squat", "kneel": "kneel", "star": "star"}


def concept_pose(text: str) -> torch.Tensor:
    """A text's stand-in pose: the example pose of the first concept word it contains (else the rest pose)."""
    for word, concept in CONCEPT_OF.items():
        if word in text:
            return example_pose(concept)
    return torch.zeros(24, 3)


class StandIn:
    """A pose method: ``generate(texts) -> (N, 24, 3)``; ``twist`` rotates the root so methods differ."""

    def __init__(self, twist: float = 0.0, on_call=None):
        self.twist, self.on_call, self.calls = twist, on_call, []

    def __call__(self, texts):
        self.calls.append(list(texts))
        if self.on_call:
            self.on_call()
        out = torch.stack([concept_pose(t) for t in texts]).clone()
        out[:, 1, 0] += self.twist   # the left hip: a visibly different pose per method
        return out


@pytest.fixture(scope="module")
def motion_model():
    from oohmg_lite.motion import load_motion_model
    return load_motion_model()


def make_playground(motion_model=None, slow_hook=None, text="raising both arms", keys=P.DEFAULT_KEYS):
    wordless = StandIn(0.0)
    methods = {"wordless": wordless, "text": StandIn(0.2), "matching": StandIn(-0.2),
               "vposer-optimize": StandIn(0.4, on_call=slow_hook)}
    gen = type("Gen", (), {"generate": staticmethod(wordless)})()
    models = P.Models(teacher=FakeTeacher(), methods=methods, motion_model=motion_model, wordless=gen)
    return P.Playground(models, text=text, keys=keys, viewer_size=120)


def caption_score(pg, m) -> float:
    return float(re.search(r"teacher score (-?[\d.]+)", pg.captions[m].value).group(1))


def test_a_text_poses_every_viewer_with_its_teacher_score():
    pg = make_playground()
    want = P.teacher_scores(pg.models.teacher, "raising both arms",
                            torch.stack([pg.models.methods[m](["raising both arms"])[0] for m in P.METHODS]))
    for m, w in zip(P.METHODS, want.tolist()):
        np.testing.assert_allclose(pg.viewers[m].pose, pg.poses[m].numpy(), atol=1e-6)
        assert pg.scores[m] == pytest.approx(w, abs=1e-6)
        assert caption_score(pg, m) == pytest.approx(w, abs=5e-4)
    assert len({round(v, 4) for v in pg.scores.values()}) == 4, "four different poses, four scores"
    assert "best teacher score" in pg.status.value


def test_typing_a_text_changes_the_poses_and_the_viewers():
    pg = make_playground()
    before = {m: v.vertices.copy() for m, v in pg.viewers.items()}
    old_scores = dict(pg.scores)
    pg.text_box.value = "a deep squat"           # what pressing Enter in the box does
    assert pg.last_text == "a deep squat"
    for m, v in pg.viewers.items():
        assert np.abs(v.vertices - before[m]).max() > 0.1, f"{m}'s viewer did not change"
        assert pg.scores[m] != old_scores[m]
    pg.text_box.value = "kneeling down"
    pg.pose_button.click()                       # the button poses the box's text again: same result
    assert pg.last_text == "kneeling down" and all(len(m.calls) == 4 for m in pg.models.methods.values())


def test_the_slow_method_runs_after_the_fast_ones_are_shown_and_the_status_says_so():
    seen = {}
    holder = {}

    def at_slow_call():
        pg = holder.get("pg")
        if pg is not None and pg.last_text == "a deep squat":
            seen["status"] = pg.status.value
            seen["fast shown"] = all(np.allclose(pg.viewers[m].pose, pg.poses[m].numpy())
                                     for m in ("wordless", "text", "matching"))
            seen["slow pose yet"] = "vposer-optimize" in pg.poses

    pg = make_playground(slow_hook=at_slow_call)
    holder["pg"] = pg
    pg.pose_for_text("a deep squat")
    assert seen == {"status": seen["status"], "fast shown": True, "slow pose yet": False}
    assert "⏳" in seen["status"] and "VPoserOptimize" in seen["status"]
    assert "⏳" not in pg.status.value, "the progress note must go once the slow method is done"
    assert pg.timings_ms["first poses shown"] <= pg.timings_ms["total"]


def test_an_empty_text_is_a_message_not_an_exception():
    pg = make_playground()
    scores = dict(pg.scores)
    pg.text_box.value = "   "
    assert "empty" in pg.status.value and pg.scores == scores and pg.last_text == "raising both arms"


def test_the_timeline_adds_moves_and_deletes_keys_through_its_buttons():
    pg = make_playground()
    assert pg.timeline.keys == list(P.DEFAULT_KEYS)
    pg.key_frame.value, pg.key_text.value = 20, "a person squatting"
    pg.add_button.click()
    assert [f for f, _ in pg.timeline.keys] == [0, 20, 40] and len(pg.key_list.options) == 3
    assert pg.timeline_view.value.count("oohmg-timeline") == 1 and pg.timeline_view.value.count('title="') == 3
    pg.add_button.click()                        # the same frame again: refused, said in the status
    assert "already has a key" in pg.status.value and len(pg.timeline.keys) == 3
    pg.key_list.index = 1
    pg.key_frame.value = 55
    pg.move_button.click()                       # the squat moves after "arms raised": the list re-sorts
    assert pg.timeline.keys == [(0, "standing still"), (40, "arms raised above the head"), (55, "a person squatting")]
    pg.key_list.index = 0
    pg.delete_button.click()
    assert [f for f, _ in pg.timeline.keys] == [40, 55]
    pg.key_list.index = None
    pg.delete_button.click()
    assert "select a key" in pg.status.value and len(pg.timeline.keys) == 2
    with pytest.raises(OohmgError, match="frame"):
        pg.timeline.add(60, "out of range")      # T = 60: frames 0..59


def test_make_motion_plays_the_keys_and_exports_bvh_and_glb(motion_model):
    pg = make_playground(motion_model, keys=[(0, "raising both arms"), (40, "kneeling down")])
    pg.key_frame.value, pg.key_text.value = 20, "a deep squat"
    pg.add_button.click()
    pg.motion_button.click()
    assert isinstance(pg.player, MotionPlayer) and pg.player.num_frames == 60 and len(pg.motion) == 60
    assert pg.progress.value == pg.progress.max and "press play" in pg.status.value
    from oohmg_lite.skeleton import forward_kinematics
    for f, text in pg.timeline.keys:             # the motion passes through each key's pose (the body joints)
        want, got = concept_pose(text).clone(), pg.motion.pose[f].clone()
        want[0] = got[0] = 0                     # the body pose: the motion turns and places the root
        want, got = forward_kinematics(want[None])[0], forward_kinematics(got[None])[0]
        err = float((got - got[:1] - (want - want[:1]))[1:22].norm(dim=-1).mean())
        # the shipped model keeps held-out keys to 0.037 m per joint (manifest: motion_lite held_out val_3keys)
        assert err < 0.08, f"frame {f} ({text!r}) is {err:.3f} m per joint from its key pose"
    first = pg.player
    pg.motion_button.click()                     # a new motion replaces the player (the old one is closed)
    assert pg.player is not first and pg.player_box.children == (pg.player,)

    bvh = pg.export("bvh")
    names, _, _, fps, pose, trans = read_bvh(bvh)
    assert pose.shape == (60, 24, 3) and fps == pytest.approx(20.0)
    torch.testing.assert_close(pose[30], pg.motion.pose[30], atol=1e-3, rtol=0)   # the file holds this motion
    link = re.search(r'href="data:application/octet-stream;base64,([^"]+)"', pg.downloads.value).group(1)
    assert base64.b64decode(link) == bvh.read_bytes()
    pg.glb_button.click()
    gltf, _ = read_glb(pg.export_dir / "playground_motion.glb")
    assert gltf["animations"] and "playground_motion.glb" in pg.downloads.value


def test_export_before_a_motion_is_a_message():
    pg = make_playground()
    pg.bvh_button.click()
    assert "make a motion first" in pg.status.value


def test_without_a_front_end_the_playground_shows_a_picture_and_a_sentence():
    pg = make_playground()
    bundle = pg._repr_mimebundle_()
    assert bundle["text/plain"].startswith("Playground(text='raising both arms'")
    assert base64.b64decode(bundle["image/png"])[:8] == b"\x89PNG\r\n\x1a\n"
    assert "application/vnd.jupyter.widget-view+json" in bundle


@pytest.mark.timeout(600)
def test_shipped_models_answer_a_text_within_a_second():
    """The issue's figure: a pose within a second on two CPU cores. The one-pass methods (and their rendered
    scores) must be shown within 1 s; VPoserOptimize follows, announced in the status line. Measured on the
    shared two-core development machine at load 3-7: 0.1-0.3 s for the first three, 1.0-3.0 s for all four
    (VPoserOptimize: 0.45 s in the quiet bench run); the bound on all four only catches a regression."""
    pg = P.Playground(P.Models.load(), text=None, viewer_size=120)
    pg.pose_for_text("a person kicking forward")          # warm-up: first calls allocate and render once
    times = []
    for text in ("raising both arms high", "a deep squat", "kneeling on one knee"):
        t0 = time.perf_counter()
        pg.pose_for_text(text)
        times.append((pg.timings_ms["first poses shown"], 1000 * (time.perf_counter() - t0)))
    first, total = np.median([t[0] for t in times]), np.median([t[1] for t in times])
    print(f"\n[playground] median over 3 texts: first poses {first:.0f} ms, all four {total:.0f} ms")
    assert first < 1000 and total < 8000
    assert all(0.2 < s < 1.0 for s in pg.scores.values()), pg.scores
