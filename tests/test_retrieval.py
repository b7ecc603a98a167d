"""Retrieval measurements of the foundation model: recall on paired features, geometric top-1 checks.

The logic is tested on tiny hand-made banks whose answers are known; the quality numbers on the shipped
mini teacher and pose bank (skipped when they are not shipped).
"""
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from oohmg_lite.eval import retrieval as R
from oohmg_lite import teacher as T
from oohmg_lite.assets import read_manifest
from oohmg_lite.captions import CONCEPTS, example_pose
from oohmg_lite.errors import OohmgError

SHIPPED = T.CHECKPOINT in read_manifest()["files"] and T.BANK in read_manifest()["files"]
needs_shipped = pytest.mark.skipif(not SHIPPED, reason="assets/teacher/mini.pt and bank not shipped yet")


@pytest.fixture(scope="module")
def teacher():
    if not SHIPPED:
        pytest.skip("needs the shipped mini teacher")
    return T.load_teacher("mini")


@pytest.fixture(scope="module")
def bank():
    return T.load_bank()


def _unit(n, d=16, seed=0):
    return F.normalize(torch.randn(n, d, generator=torch.Generator().manual_seed(seed)), dim=-1)


# ---------------------------------------------------------------------------------------------
# recall on paired features
# ---------------------------------------------------------------------------------------------

def test_recall_at_k_known_cases():
    p = _unit(10)
    assert R.recall_at_k(p, p, ks=(1, 5)) == {"R@1": 1.0, "R@5": 1.0}
    # texts 0..4 point at their own pose, texts 5..9 at the pose after theirs (their own is then far)
    t = p.clone()
    t[5:] = p[[6, 7, 8, 9, 0]]
    r = R.recall_at_k(t, p, ks=(1, 10))
    assert r["R@1"] == 0.5 and r["R@10"] == 1.0
    # scaling a feature changes nothing: inputs are normalised
    assert R.recall_at_k(3 * t, p, ks=(1,)) == {"R@1": 0.5}


def test_recall_at_k_bad_input():
    with pytest.raises(OohmgError, match="pair row by row"):
        R.recall_at_k(_unit(4), _unit(5))
    with pytest.raises(OohmgError, match="ks"):
        R.recall_at_k(_unit(4), _unit(4), ks=(0,))
    with pytest.raises(OohmgError, match="NaN"):
        R.recall_at_k(torch.full((2, 3), float("nan")), _unit(2, 3))
    with pytest.raises(OohmgError, match=r"\(N, D\)"):
        R.recall_at_k(torch.zeros(3), _unit(3))


# ---------------------------------------------------------------------------------------------
# geometric top-1 checks on a bank whose retrieval is known
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny(teacher):
    """A bank of three example poses whose 'features' are the text features of three made-up words, so
    word i retrieves pose i exactly."""
    words = ["zorblat", "quindle", "mafferow"]
    poses = torch.stack([example_pose("squat"), example_pose("arms up"), example_pose("kneel")])
    bank = T.Bank(poses, teacher.encode_text(words), np.array(["concept:squat", "concept:arms up",
                                                               "concept:kneel"]), teacher=teacher.name)
    return words, bank


def test_concept_hits_judges_the_retrieved_pose(teacher, tiny):
    words, bank = tiny
    hits = R.concept_hits(teacher, bank, words, ["squat", "squat", "kneel"])
    assert [h["index"] for h in hits] == [0, 1, 2]
    assert [h["hit"] for h in hits] == [True, False, True]
    assert "arms up" in hits[1]["shown"] and "squat" not in hits[1]["shown"]
    assert all(abs(h["score"] - 1.0) < 1e-4 for h in hits)
    per = R.per_concept(hits)
    assert per == {"squat": {"hits": 1, "n": 2, "accuracy": 0.5}, "kneel": {"hits": 1, "n": 1, "accuracy": 1.0}}
    assert R.concept_accuracy(teacher, bank, {"squat": words[:2], "arms up": words[1:]}) == \
        {"squat": 0.5, "arms up": 0.5}


def test_retrieve_topk_order_and_errors(teacher, tiny):
    words, bank = tiny
    scores, idx = R.retrieve(teacher, bank, [words[2]], k=3)
    assert idx[0, 0] == 2 and (scores[0, :-1] >= scores[0, 1:]).all()
    with pytest.raises(OohmgError, match="k must be"):
        R.retrieve(teacher, bank, words, k=4)
    other = T.Bank(bank.poses, bank.features, bank.labels, teacher="openclip:ViT-B-32/openai")
    with pytest.raises(OohmgError, match="re-encode"):
        R.retrieve(teacher, other, words)
    with pytest.raises(OohmgError, match="unknown concepts"):
        R.concept_hits(teacher, bank, words[:1], ["moonwalk"])
    with pytest.raises(OohmgError, match="expected"):
        R.concept_hits(teacher, bank, words, ["squat"])


def test_concept_chance_is_the_share_of_bank_poses(tiny):
    _, bank = tiny
    ch = R.concept_chance(bank, ["squat", "arms up", "lunge"])
    assert ch["squat"] == pytest.approx(1 / 3) and ch["arms up"] == pytest.approx(1 / 3) and ch["lunge"] == 0.0


def test_load_paraphrases_validates(tmp_path):
    rows = R.load_paraphrases()
    assert len(rows) >= 26 and {r["concept"] for r in rows} <= set(CONCEPTS)
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"text": "a", "concept": "squat"}) + "\n\n{\"text\": 3}\n")
    with pytest.raises(OohmgError, match="bad.jsonl:3"):
        R.load_paraphrases(bad)
    with pytest.raises(OohmgError, match="does not exist"):
        R.load_paraphrases(tmp_path / "none.jsonl")


def test_caption_texts_by_concept_are_deterministic_and_name_one_concept():
    a = R.caption_texts_by_concept(3, seed=7)
    assert a == R.caption_texts_by_concept(3, seed=7)
    assert set(a) <= set(CONCEPTS) and len(a) >= 20
    assert all(1 <= len(ts) <= 3 and all(isinstance(t, str) and t.strip() for t in ts) for ts in a.values())


# ---------------------------------------------------------------------------------------------
# how the teacher sees one pose; cost
# ---------------------------------------------------------------------------------------------

def test_view_features_average_to_the_pose_feature(teacher):
    from oohmg_lite.render import Renderer

    images = Renderer(teacher.image_size).render(example_pose("left arm up"), progress=False)
    per = R.view_features(teacher, images)
    assert per.shape == (5, teacher.dim)
    assert torch.allclose(per.norm(dim=-1), torch.ones(5), atol=1e-5)
    pose = teacher.encode_images(images[None])[0]
    assert torch.allclose(F.normalize(per.mean(0), dim=0), pose, atol=1e-4)
    # the views differ (it is a 3D pose seen from five sides) but agree more with the mean than not
    sims = per @ per.T
    assert sims.min() < 0.999 and (per @ pose).min() > 0.3
    with pytest.raises(OohmgError, match="V, H, W, 3"):
        R.view_features(teacher, images[None])


def test_pipeline_rate(teacher):
    rate = R.pipeline_rate(teacher, torch.stack([example_pose("squat"), example_pose("sit")]), repeats=1)
    assert 0.5 < rate < 10_000
    with pytest.raises(OohmgError, match="repeats"):
        R.pipeline_rate(teacher, torch.zeros(1, 24, 3), repeats=0)


# ---------------------------------------------------------------------------------------------
# the shipped teacher's numbers
# ---------------------------------------------------------------------------------------------

@needs_shipped
def test_heldout_retrieval_subset(teacher):
    """The training run's own held-out poses and captions, an even subset of 60: far above chance."""
    r = R.heldout_retrieval(teacher, "lite", max_poses=60)
    assert r["n"] == 60 and r["chance R@5"] == pytest.approx(5 / 60)
    assert r["text->pose R@5"] >= r["text->pose R@1"]
    print({k: round(v, 3) for k, v in r.items()})
    # measured 0.467 / 0.85 (chance 0.017 / 0.083)
    assert r["text->pose R@1"] > 0.25 and r["text->pose R@5"] > 0.55
    with pytest.raises(OohmgError, match="unknown teacher config"):
        R.heldout_retrieval(teacher, "huge")


@needs_shipped
def test_paraphrase_accuracy_rows_are_consistent(teacher, bank):
    hits = R.paraphrase_accuracy(teacher, bank)
    rows = R.load_paraphrases()
    assert [h["text"] for h in hits] == [r["text"] for r in rows]
    shown = R.shown_concepts(bank.poses[[h["index"] for h in hits]])
    assert all(h["hit"] == (h["concept"] in s) and h["shown"] == sorted(s) for h, s in zip(hits, shown))
    acc = np.mean([h["hit"] for h in hits])
    chance = np.mean([R.concept_chance(bank)[h["concept"]] for h in hits])
    assert acc > max(0.45, 8 * chance), (acc, chance)
