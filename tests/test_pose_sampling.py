"""Tests for oohmg_lite.pose_sampling: example poses, jittered concept poses, poses within joint limits."""
import random

import numpy as np
import pytest
import torch

from oohmg_lite import pose_sampling as S
from oohmg_lite import skeleton as sk
from oohmg_lite.errors import OohmgError
from oohmg_lite.posecodes import CONCEPTS, concept_matrix, posecodes


def test_example_poses_have_the_geometry_they_claim():
    J = {c: sk.forward_kinematics(S.example_pose(c)) for c in
         ("arms up", "squat", "stand on left leg", "left punch", "lean left", "left front kick")}
    m = posecodes(J["arms up"])
    assert m["l_hand_vs_head"] > 0.2 and m["r_hand_vs_head"] > 0.2          # hands well above the head
    m = posecodes(J["squat"])
    assert m["pelvis_ratio"] < 0.55 and m["l_knee_angle"] < 80              # hips low, knees deeply bent
    m = posecodes(J["stand on left leg"])
    assert m["r_foot_height"] > 0.2 and m["l_foot_height"] < 0.02           # the RIGHT foot is lifted
    m = posecodes(J["left punch"])
    assert m["l_hand_forward"] > 0.45 and m["l_elbow_angle"] > 160 and m["r_hand_forward"] < 0.25
    m = posecodes(J["lean left"])
    assert m["torso_side"] > 15                                            # towards +x, the body's left
    # the body faces +z: in the left front kick the left ankle is ahead of the pelvis (world z)
    j = J["left front kick"]
    assert j[sk.JOINT_INDEX["left_ankle"], 2] - j[0, 2] > 0.5


def test_jittered_concept_poses_still_fire_their_concept():
    poses, labels = S.concept_poses(40, rng=np.random.default_rng(3))
    assert poses.shape == (26 * 40, 24, 3) and len(labels) == len(poses)
    M = concept_matrix(sk.forward_kinematics(poses))
    labels = np.array(labels)
    for i, c in enumerate(CONCEPTS):
        rate = M[labels == c, i].mean()
        assert rate >= 0.8, (c, rate)
    assert M[labels == "neutral stand"][:, CONCEPTS.index("squat")].mean() == 0


def test_concept_poses_deterministic_and_varied():
    a, _ = S.concept_poses(3, rng=5)
    b, _ = S.concept_poses(3, rng=5)
    c, _ = S.concept_poses(3, rng=6)
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_random_poses_within_limits_cover_every_concept():
    P = S.random_pose_within_limits(np.random.default_rng(0), 2000)
    assert P.shape == (2000, 24, 3) and torch.isfinite(P).all()
    M = concept_matrix(sk.forward_kinematics(P))
    assert M.any(0).all(), [c for c, seen in zip(CONCEPTS, M.any(0)) if not seen]
    # the uniform part stays within the knee's range: no knee bends backwards (knee angle from FK)
    pure = S.random_pose_within_limits(1, 500, concept_frac=0.0)
    assert (pure[:, sk.JOINT_INDEX["left_knee"], 0] >= -1e-4).all()


def test_coerce_rng_keeps_the_streams_of_seeds_and_generators():
    g = np.random.default_rng(4)
    assert S.coerce_rng(g) is g
    r = random.Random(4)
    assert S.coerce_rng(r, random.Random) is r
    # an int seeds the generator asked for directly
    assert S.coerce_rng(7).random() == np.random.default_rng(7).random()
    assert S.coerce_rng(np.int64(7), random.Random).random() == random.Random(7).random()
    # a generator of the other type seeds the new one with one draw of its own stream
    r1, r2 = random.Random(5), random.Random(5)
    assert S.coerce_rng(r1).random() == np.random.default_rng(r2.getrandbits(64)).random()
    assert r1.random() == r2.random()
    g1, g2 = np.random.default_rng(5), np.random.default_rng(5)
    assert S.coerce_rng(g1, random.Random).random() == random.Random(int(g2.integers(0, 2 ** 63 - 1))).random()
    assert g1.random() == g2.random()
    # the same seed, as an int or a generator, gives the same poses
    assert torch.equal(S.random_pose_within_limits(3, 50), S.random_pose_within_limits(np.random.default_rng(3), 50))
    assert isinstance(S.coerce_rng(None), np.random.Generator)


def test_bad_input_raises_clear_error():
    with pytest.raises(OohmgError, match="example pose"):
        S.example_pose("moonwalk")
    with pytest.raises(OohmgError, match="rng"):
        S.random_pose_within_limits("seed", 3)
    with pytest.raises(OohmgError, match="rng"):
        S.coerce_rng(None, random.Random)
    with pytest.raises(OohmgError, match=">= 1"):
        S.concept_poses(0)
