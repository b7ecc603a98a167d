"""Tests for oohmg_lite.captions: the captioner (selection, sentences), its re-exports and the layering of
the captioning modules. Posecodes, the lexicon and pose sampling have their own test files."""
import ast
import random
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from oohmg_lite import captions as C
from oohmg_lite import lexicon, pose_sampling, posecodes
from oohmg_lite import skeleton as sk
from oohmg_lite.errors import OohmgError

SWAP = {"left": "right", "right": "left"}


@pytest.fixture(scope="module")
def all_joints():
    return {c: sk.forward_kinematics(C.example_pose(c)) for c in C.CONCEPTS}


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


def test_actions_are_used(all_joints):
    texts = [C.caption(all_joints["stride"], random.Random(s), action="walk").lower() for s in range(40)]
    walky = sum(any(w in t for w in ("walk", "stroll", "amble", "march")) for t in texts)
    assert walky >= 25
    caps = C.captions(torch.stack([all_joints["squat"]] * 30), seed=0, actions="dance_a")
    assert sum(any(w in t.lower() for w in ("danc", "groove", "move")) for t in caps) >= 18


def test_bad_input_raises_clear_error():
    with pytest.raises(OohmgError, match="one pose"):
        C.caption(torch.zeros(2, 24, 3), random.Random(0))
    with pytest.raises(OohmgError, match="rng"):
        C.caption(sk.rest_joints(), "seed")
    with pytest.raises(OohmgError, match="batch"):
        C.captions(sk.rest_joints())
    with pytest.raises(OohmgError, match="entries"):
        C.captions(sk.rest_joints()[None], actions=["walk", "run"])


def test_public_names_stay_importable_from_captions():
    """Notebooks and users import these from ``captions``: the same objects as in their new homes."""
    homes = {posecodes: ["CODES", "CONCEPTS", "MEASURES", "STAND_PELVIS_HEIGHT", "body_frame", "concept_matrix",
                         "concepts", "posecodes"],
             lexicon: ["action_phrases"],
             pose_sampling: ["JOINT_LIMITS", "concept_poses", "example_pose", "random_pose_within_limits"]}
    for module, names in homes.items():
        for name in names:
            assert getattr(C, name) is getattr(module, name), name
    assert set(C.__all__) == {n for names in homes.values() for n in names} | {"caption", "captions"}


def _sibling_imports(name):
    tree = ast.parse((Path(C.__file__).parent / f"{name}.py").read_text())
    return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 1} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 1 and n.module is None
         for a in n.names}


def test_captioning_modules_import_one_way():
    """posecodes <- pose_sampling <- captions -> lexicon: a lower module never imports a higher one."""
    assert _sibling_imports("posecodes") == {"errors", "skeleton"}
    assert _sibling_imports("lexicon") == {"errors"}
    assert _sibling_imports("pose_sampling") == {"errors", "posecodes", "rotations", "skeleton"}
    assert _sibling_imports("captions") == {"errors", "lexicon", "pose_sampling", "posecodes"}
