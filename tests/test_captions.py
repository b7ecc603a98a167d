"""Tests for oohmg_lite.captions: posecodes, concepts, example poses, captions."""
import math
import random
import re

import numpy as np
import pytest
import torch

from oohmg_lite import captions as C
from oohmg_lite import skeleton as sk
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_matrix, matrix_to_axis_angle

# For each concept: a pose that lacks it (besides the neutral pose), the closest confusable one.
NEGATIVE = {
    "arms up": "arms out", "left arm up": "right arm up", "right arm up": "left arm up",
    "arms out": "arms up", "arms forward": "left punch", "hands on hips": "arms crossed",
    "hands on head": "arms up", "arms crossed": "hands on hips", "squat": "sit", "kneel": "squat",
    "lunge": "stride", "stand on left leg": "stand on right leg", "stand on right leg": "stand on left leg",
    "left front kick": "right front kick", "right front kick": "left front kick",
    "bend forward": "lean back", "touch toes": "bend forward", "lean back": "bend forward",
    "lean left": "lean right", "lean right": "lean left", "stride": "lunge", "sit": "squat",
    "neutral stand": "arms out", "star": "arms up", "left punch": "right punch", "right punch": "left punch",
}


def joints_of(concept):
    return sk.forward_kinematics(C.example_pose(concept))


def yawed(pose, deg):
    R = axis_angle_to_matrix(torch.tensor([0.0, math.radians(deg), 0.0])) @ axis_angle_to_matrix(pose[0])
    out = pose.clone()
    out[0] = matrix_to_axis_angle(R)
    return out


@pytest.fixture(scope="module")
def all_joints():
    return {c: joints_of(c) for c in C.CONCEPTS}


def test_concept_names_match_the_shared_list():
    assert len(C.CONCEPTS) == 26 and len(set(C.CONCEPTS)) == 26
    assert set(NEGATIVE) == set(C.CONCEPTS)


@pytest.mark.parametrize("concept", C.CONCEPTS)
def test_concept_fires_on_its_pose_not_on_neutral_or_a_confusable_one(concept, all_joints):
    assert concept in C.concepts(all_joints[concept])
    if concept != "neutral stand":
        assert concept not in C.concepts(all_joints["neutral stand"])
    assert concept not in C.concepts(all_joints[NEGATIVE[concept]])


def test_neutral_pose_shows_only_neutral_stand(all_joints):
    assert C.concepts(all_joints["neutral stand"]) == {"neutral stand"}


def test_example_poses_have_the_geometry_they_claim(all_joints):
    m = C.posecodes(all_joints["arms up"])
    assert m["l_hand_vs_head"] > 0.2 and m["r_hand_vs_head"] > 0.2          # hands well above the head
    m = C.posecodes(all_joints["squat"])
    assert m["pelvis_ratio"] < 0.55 and m["l_knee_angle"] < 80              # hips low, knees deeply bent
    m = C.posecodes(all_joints["stand on left leg"])
    assert m["r_foot_height"] > 0.2 and m["l_foot_height"] < 0.02           # the RIGHT foot is lifted
    m = C.posecodes(all_joints["left punch"])
    assert m["l_hand_forward"] > 0.45 and m["l_elbow_angle"] > 160 and m["r_hand_forward"] < 0.25
    m = C.posecodes(all_joints["lean left"])
    assert m["torso_side"] > 15                                            # towards +x, the body's left
    # the body faces +z: in the left front kick the left ankle is ahead of the pelvis (world z)
    j = all_joints["left front kick"]
    assert j[sk.JOINT_INDEX["left_ankle"], 2] - j[0, 2] > 0.5


def test_posecodes_measures_on_rest_pose():
    m = C.posecodes(sk.rest_joints())
    assert abs(float(m["l_elbow_angle"]) - 180) < 12 and abs(float(m["l_knee_angle"]) - 180) < 12  # rest limbs: near straight
    assert abs(float(m["pelvis_ratio"]) - 1.0) < 1e-6
    assert abs(float(m["torso_tilt"])) < 5 and abs(float(m["head_yaw"])) < 1e-3


def test_posecodes_batched_numpy_and_torch_agree(all_joints):
    J = torch.stack([all_joints[c] for c in C.CONCEPTS])
    mt, mn = C.posecodes(J), C.posecodes(J.numpy())
    assert mt["l_knee_angle"].shape == (26,)
    np.testing.assert_allclose(mt["torso_forward"], mn["torso_forward"])
    M = C.concept_matrix(J.reshape(2, 13, 24, 3))
    assert M.shape == (2, 13, 26)
    assert C.concepts(J) == [C.concepts(j) for j in J]


@pytest.mark.parametrize("deg", [37.0, 90.0, 180.0, -125.0])
def test_root_yaw_leaves_concepts_and_codes_unchanged(deg):
    poses = torch.stack([C.example_pose(c) for c in C.CONCEPTS])
    turned = torch.stack([yawed(p, deg) for p in poses])
    J0, J1 = sk.forward_kinematics(poses), sk.forward_kinematics(turned)
    assert not torch.allclose(J0, J1, atol=1e-3)
    assert C.concepts(J0) == C.concepts(J1)
    m0, m1 = C.posecodes(J0), C.posecodes(J1)
    for k in ("l_hand_out", "feet_front", "torso_side", "head_yaw", "l_hand_forward"):
        np.testing.assert_allclose(m0[k], m1[k], atol=1e-4)


def test_translation_does_not_change_codes(all_joints):
    j = all_joints["lunge"]
    assert C.concepts(j + torch.tensor([3.0, 0.7, -2.0])) == C.concepts(j)


SWAP = {"left": "right", "right": "left"}


def mirrored_name(c):
    return re.sub(r"left|right", lambda mo: SWAP[mo.group()], c)


@pytest.mark.parametrize("concept", C.CONCEPTS)
def test_mirror_swaps_left_and_right_concepts(concept):
    pose = C.example_pose(concept)
    got = C.concepts(sk.forward_kinematics(sk.mirror_pose(pose)))
    want = {mirrored_name(c) for c in C.concepts(sk.forward_kinematics(pose))}
    assert got == want


def test_head_turn_and_look_codes():
    p = C.example_pose("neutral stand")
    for axis, deg, code in ((1, 50, "head turned left"), (1, -50, "head turned right"),
                            (0, 40, "looking down"), (0, -40, "looking up")):
        q = p.clone()
        q[sk.JOINT_INDEX["neck"], axis] = math.radians(deg)
        m = C.posecodes(sk.forward_kinematics(q))
        assert bool(m[code]), code
        assert not bool(C.posecodes(sk.forward_kinematics(p))[code])


def test_jittered_concept_poses_still_fire_their_concept():
    poses, labels = C.concept_poses(40, rng=np.random.default_rng(3))
    assert poses.shape == (26 * 40, 24, 3) and len(labels) == len(poses)
    M = C.concept_matrix(sk.forward_kinematics(poses))
    labels = np.array(labels)
    for i, c in enumerate(C.CONCEPTS):
        rate = M[labels == c, i].mean()
        assert rate >= 0.8, (c, rate)
    assert M[labels == "neutral stand"][:, C.CONCEPTS.index("squat")].mean() == 0


def test_concept_poses_deterministic_and_varied():
    a, _ = C.concept_poses(3, rng=5)
    b, _ = C.concept_poses(3, rng=5)
    c, _ = C.concept_poses(3, rng=6)
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_random_poses_within_limits_cover_every_concept():
    P = C.random_pose_within_limits(np.random.default_rng(0), 2000)
    assert P.shape == (2000, 24, 3) and torch.isfinite(P).all()
    M = C.concept_matrix(sk.forward_kinematics(P))
    assert M.any(0).all(), [c for c, seen in zip(C.CONCEPTS, M.any(0)) if not seen]
    # the uniform part stays within the knee's range: no knee bends backwards (knee angle from FK)
    pure = C.random_pose_within_limits(1, 500, concept_frac=0.0)
    assert (pure[:, sk.JOINT_INDEX["left_knee"], 0] >= -1e-4).all()


def test_caption_mentions_the_right_side(all_joints):
    for concept, side in (("left arm up", "left"), ("right punch", "right"), ("lean left", "left"),
                          ("stand on right leg", "right")):
        texts = [C.caption(all_joints[concept], random.Random(s), n_facts=1) for s in range(40)]
        with_side = [t for t in texts if side in t.lower()]
        assert len(with_side) >= 20, (concept, texts[:5])
        # n_facts=1 says only the concept, which never names the other side as the acting one
        other = SWAP[side]
        if concept in ("lean left", "right punch"):
            assert not any(f"{other} " in t.lower() and side not in t.lower() for t in texts)


def test_captions_deterministic_and_vary_with_seed(all_joints):
    j = all_joints["squat"]
    a = [C.caption(j, random.Random(7)) for _ in range(3)]
    assert len(set(a)) == 1
    assert C.caption(j, np.random.default_rng(1)) == C.caption(j, np.random.default_rng(1))
    many = {C.caption(j, random.Random(s)) for s in range(50)}
    assert len(many) >= 45
    assert all(isinstance(t, str) and len(t.split()) >= 1 for t in many)


def test_captions_of_concepts_use_concept_words(all_joints):
    keywords = {"squat": ("squat", "crouch", "hunker", "hips"), "kneel": ("kneel", "knee"),
                "star": ("star", "jumping jack", "spread", "an x", "x shape", "wide", "legs apart"),
                "arms crossed": ("cross", "fold"), "sit": ("sit", "seat", "chair", "stool", "thigh", "knees")}
    for concept, words in keywords.items():
        texts = [C.caption(all_joints[concept], random.Random(s), n_facts=1).lower() for s in range(30)]
        hits = sum(any(w in t for w in words) for t in texts)
        assert hits >= 27, (concept, [t for t in texts if not any(w in t for w in words)])


def test_batched_captions_match_and_cover_vocabulary():
    poses, _ = C.concept_poses(80, rng=0)
    J = sk.forward_kinematics(poses)
    caps = C.captions(J, seed=11)
    assert len(caps) == len(J) and all(caps)
    assert caps[:100] == C.captions(J[:100], seed=11)
    assert caps != C.captions(J, seed=12)
    sample = caps[::1][:2000]
    words = {w for t in sample for w in re.findall(r"[a-z\-]+", t.lower())}
    assert len(words) >= 300, len(words)
    assert len(set(sample)) / len(sample) > 0.95


def test_action_names_are_mapped_and_used(all_joints):
    assert C.action_phrases("walk")["name"] == "walking"
    assert C.action_phrases("getup_facedown")["name"] == "getting up"
    assert C.action_phrases("dance_a")["name"] == "dancing"
    assert C.action_phrases("backflip")["name"] == "backflip"
    assert C.action_phrases("cartwheel")["name"] == "cartwheel"
    assert C.action_phrases("Run_02")["name"] == "running"
    texts = [C.caption(all_joints["stride"], random.Random(s), action="walk").lower() for s in range(40)]
    walky = sum(any(w in t for w in ("walk", "stroll", "amble", "march")) for t in texts)
    assert walky >= 25
    caps = C.captions(torch.stack([all_joints["squat"]] * 30), seed=0, actions="dance_a")
    assert sum(any(w in t.lower() for w in ("danc", "groove", "move")) for t in caps) >= 18


def test_grammar_of_verbs():
    assert C._v3("squat down") == "squats down" and C._v3("reach up") == "reaches up"
    assert C._v3("be seated") == "is seated" and C._v3("carry on") == "carries on"
    assert C._ving("sit down") == "sitting down" and C._ving("raise both arms") == "raising both arms"
    assert C._ving("lie down") == "lying down" and C._ving("bend down & touch") == "bending down and touching"


def test_bad_input_raises_clear_error():
    with pytest.raises(OohmgError, match="24, 3"):
        C.posecodes(torch.zeros(21, 3))
    with pytest.raises(OohmgError, match="NaN"):
        C.concepts(torch.full((24, 3), float("nan")))
    with pytest.raises(OohmgError, match="example pose"):
        C.example_pose("moonwalk")
    with pytest.raises(OohmgError, match="one pose"):
        C.caption(torch.zeros(2, 24, 3), random.Random(0))
    with pytest.raises(OohmgError, match="rng"):
        C.caption(sk.rest_joints(), "seed")
