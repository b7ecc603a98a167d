"""Tests for oohmg_lite.posecodes: measures, codes and the concept rules, on the example poses."""
import math
import re

import numpy as np
import pytest
import torch

from oohmg_lite import posecodes as P
from oohmg_lite import skeleton as sk
from oohmg_lite.errors import OohmgError
from oohmg_lite.pose_sampling import example_pose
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


def yawed(pose, deg):
    R = axis_angle_to_matrix(torch.tensor([0.0, math.radians(deg), 0.0])) @ axis_angle_to_matrix(pose[0])
    out = pose.clone()
    out[0] = matrix_to_axis_angle(R)
    return out


@pytest.fixture(scope="module")
def all_joints():
    return {c: sk.forward_kinematics(example_pose(c)) for c in P.CONCEPTS}


def test_concept_names_match_the_shared_list():
    assert len(P.CONCEPTS) == 26 and len(set(P.CONCEPTS)) == 26
    assert set(NEGATIVE) == set(P.CONCEPTS)


@pytest.mark.parametrize("concept", P.CONCEPTS)
def test_concept_fires_on_its_pose_not_on_neutral_or_a_confusable_one(concept, all_joints):
    assert concept in P.concepts(all_joints[concept])
    if concept != "neutral stand":
        assert concept not in P.concepts(all_joints["neutral stand"])
    assert concept not in P.concepts(all_joints[NEGATIVE[concept]])


def test_neutral_pose_shows_only_neutral_stand(all_joints):
    assert P.concepts(all_joints["neutral stand"]) == {"neutral stand"}


def test_posecodes_measures_on_rest_pose():
    m = P.posecodes(sk.rest_joints())
    assert abs(float(m["l_elbow_angle"]) - 180) < 12 and abs(float(m["l_knee_angle"]) - 180) < 12  # rest limbs: near straight
    assert abs(float(m["pelvis_ratio"]) - 1.0) < 1e-6
    assert abs(float(m["torso_tilt"])) < 5 and abs(float(m["head_yaw"])) < 1e-3


def test_posecodes_batched_numpy_and_torch_agree(all_joints):
    J = torch.stack([all_joints[c] for c in P.CONCEPTS])
    mt, mn = P.posecodes(J), P.posecodes(J.numpy())
    assert mt["l_knee_angle"].shape == (26,)
    np.testing.assert_allclose(mt["torso_forward"], mn["torso_forward"])
    M = P.concept_matrix(J.reshape(2, 13, 24, 3))
    assert M.shape == (2, 13, 26)
    assert P.concepts(J) == [P.concepts(j) for j in J]


@pytest.mark.parametrize("deg", [37.0, 90.0, 180.0, -125.0])
def test_root_yaw_leaves_concepts_and_codes_unchanged(deg):
    poses = torch.stack([example_pose(c) for c in P.CONCEPTS])
    turned = torch.stack([yawed(p, deg) for p in poses])
    J0, J1 = sk.forward_kinematics(poses), sk.forward_kinematics(turned)
    assert not torch.allclose(J0, J1, atol=1e-3)
    assert P.concepts(J0) == P.concepts(J1)
    m0, m1 = P.posecodes(J0), P.posecodes(J1)
    for k in ("l_hand_out", "feet_front", "torso_side", "head_yaw", "l_hand_forward"):
        np.testing.assert_allclose(m0[k], m1[k], atol=1e-4)


def test_translation_does_not_change_codes(all_joints):
    j = all_joints["lunge"]
    assert P.concepts(j + torch.tensor([3.0, 0.7, -2.0])) == P.concepts(j)


SWAP = {"left": "right", "right": "left"}


def mirrored_name(c):
    return re.sub(r"left|right", lambda mo: SWAP[mo.group()], c)


@pytest.mark.parametrize("concept", P.CONCEPTS)
def test_mirror_swaps_left_and_right_concepts(concept):
    pose = example_pose(concept)
    got = P.concepts(sk.forward_kinematics(sk.mirror_pose(pose)))
    want = {mirrored_name(c) for c in P.concepts(sk.forward_kinematics(pose))}
    assert got == want


def test_head_turn_and_look_codes():
    p = example_pose("neutral stand")
    for axis, deg, code in ((1, 50, "head turned left"), (1, -50, "head turned right"),
                            (0, 40, "looking down"), (0, -40, "looking up")):
        q = p.clone()
        q[sk.JOINT_INDEX["neck"], axis] = math.radians(deg)
        m = P.posecodes(sk.forward_kinematics(q))
        assert bool(m[code]), code
        assert not bool(P.posecodes(sk.forward_kinematics(p))[code])


def test_measures_and_codes_list_every_posecode():
    m = P.posecodes(sk.rest_joints())
    assert set(P.MEASURES) | set(P.CODES) == set(m) and not set(P.MEASURES) & set(P.CODES)
    assert all(m[k].dtype == bool for k in P.CODES)


def test_bad_input_raises_clear_error():
    with pytest.raises(OohmgError, match="24, 3"):
        P.posecodes(torch.zeros(21, 3))
    with pytest.raises(OohmgError, match="NaN"):
        P.concepts(torch.full((24, 3), float("nan")))
