"""Tests for oohmg_lite.lexicon: every concept and code has words, clip names map to actions, verb forms."""
import pytest

from oohmg_lite import lexicon as L
from oohmg_lite.errors import OohmgError
from oohmg_lite.posecodes import CODES, CONCEPTS


def test_every_concept_and_posture_has_verb_with_and_noun_phrasings():
    for c in CONCEPTS + list(L.POSTURES):
        lex = L.LEX[L.SIDED.get(c, c)]
        assert lex["v"] and lex["w"] and lex["n"], c
    assert set(L.SIDED.values()) <= set(L.LEX)


def test_every_state_and_posture_is_a_posecode():
    sided = {f"{side} {suffix}" for suffix in L.STATES for side in ("left", "right")}
    assert sided | set(L.GLOBAL_STATES) | set(L.POSTURES) <= set(CODES)
    assert {part for part, *_ in L.STATES.values()} <= set(L.PARTS)


def test_action_names_are_mapped():
    assert L.action_phrases("walk")["name"] == "walking"
    assert L.action_phrases("getup_facedown")["name"] == "getting up"
    assert L.action_phrases("dance_a")["name"] == "dancing"
    assert L.action_phrases("backflip")["name"] == "backflip"
    assert L.action_phrases("cartwheel")["name"] == "cartwheel"
    assert L.action_phrases("Run_02")["name"] == "running"
    assert L.action_phrases("Yoga_tree2")["name"] == "yoga tree"   # no keyword: the words of the name
    with pytest.raises(OohmgError, match="clip name"):
        L.action_phrases(" ")


def test_grammar_of_verbs():
    assert L.v3("squat down") == "squats down" and L.v3("reach up") == "reaches up"
    assert L.v3("be seated") == "is seated" and L.v3("carry on") == "carries on"
    assert L.v3("be seated", plural=True) == "are seated" and L.v3("bend down & touch") == "bends down and touches"
    assert L.ving("sit down") == "sitting down" and L.ving("raise both arms") == "raising both arms"
    assert L.ving("lie down") == "lying down" and L.ving("bend down & touch") == "bending down and touching"
