"""The held-out paraphrase suite (oohmg_lite/eval/heldout.py) and the method registry (oohmg_lite/eval/methods.py)."""
import json

import pytest
import torch

from oohmg_lite.eval import heldout as H
from oohmg_lite.assets import asset_path
from oohmg_lite.errors import OohmgError
from oohmg_lite.eval.methods import POSE_METHODS, pose_generator
from oohmg_lite.posecodes import CONCEPTS
from oohmg_lite.pose_sampling import example_pose


def test_wilson_known_values():
    lo, hi = H.wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = H.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = H.wilson(33, 56)   # notebook 01's count: "between about half and seven in ten"
    assert lo == pytest.approx(0.459, abs=1e-3) and hi == pytest.approx(0.708, abs=1e-3)
    for k, n in [(3, 2), (-1, 5), (0, 0)]:
        with pytest.raises(OohmgError, match="wilson"):
            H.wilson(k, n)


def test_mcnemar_known_values():
    # two-sided exact binomial test at 1/2 on the discordant texts
    assert H.mcnemar_p(17, 7) == pytest.approx(0.0639, abs=1e-4)
    assert H.mcnemar_p(7, 17) == H.mcnemar_p(17, 7)
    assert H.mcnemar_p(10, 0) == pytest.approx(2 / 2 ** 10)
    assert H.mcnemar_p(0, 0) == 1.0 and H.mcnemar_p(4, 4) == 1.0


def test_paired_against_a_reference():
    g = torch.Generator().manual_seed(0)
    ref = torch.rand(160, generator=g) < 0.8
    score = torch.rand(160, generator=g)
    same = H.paired(ref, ref, score, score)
    assert same["hits_diff"] == 0 and same["points_ci95"] == [0.0, 0.0] and same["mcnemar_p"] == 1.0
    assert same["pipeline_score_diff"] == 0.0 and same["pipeline_score_diff_ci95"] == [0.0, 0.0]
    worse = ref.clone()
    worse[ref.nonzero()[:20, 0]] = False                      # 20 of the reference's hits lost
    d = H.paired(ref, worse, score, score - 0.01)
    assert d["hits_diff"] == -20 and d["points"] == -12.5 and (d["reference_only"], d["method_only"]) == (20, 0)
    lo, hi = d["points_ci95"]
    assert -20 < lo < -12.5 < hi < -7 and d["mcnemar_p"] < 1e-5   # a paired loss: the interval excludes 0
    assert d["pipeline_score_diff"] == pytest.approx(-0.01) and d["pipeline_score_diff_ci95"] == pytest.approx([-0.01, -0.01])
    assert H.paired(ref, worse, score, score) == H.paired(ref, worse, score, score)   # seeded
    with pytest.raises(OohmgError, match="one length"):
        H.paired(ref, worse[:5], score, score)


def test_mirror_concept():
    assert H.mirror_concept("left arm up") == "right arm up"
    assert H.mirror_concept("stand on right leg") == "stand on left leg"
    assert H.mirror_concept("squat") == "squat"


def test_judge_on_known_poses():
    poses = torch.stack([example_pose(c) for c in CONCEPTS])
    v = H.judge(poses, list(CONCEPTS))
    assert v["hits"] == v["n"] == len(CONCEPTS) and v["lr_swaps"] == 0 and v["concepts_never_hit"] == []
    # the left arm raised, asked for the right: a miss and a left/right swap
    v = H.judge(example_pose("left arm up")[None], ["right arm up"])
    assert (v["hits"], v["lr_swaps"], v["concepts_never_hit"]) == (0, 1, ["right arm up"])
    assert v["ci95"][0] == 0.0 and v["ci95"][1] > 0.7


def test_the_suite_covers_every_concept_and_is_not_the_captioners():
    texts, expected = H.load_suite()
    assert len(texts) == 160 and len(set(texts)) == 160
    assert set(expected) == set(CONCEPTS)
    held = [json.loads(line) for line in asset_path(H.FILES[1]).read_text().splitlines() if line.strip()]
    assert len(held) == 104 and all(sum(r["concept"] == c for r in held) == 4 for c in CONCEPTS)
    from oohmg_lite.captions import captions
    from oohmg_lite.skeleton import forward_kinematics
    poses = torch.stack([example_pose(c) for c in CONCEPTS]).repeat(20, 1, 1)
    written = {c.lower().strip(". ") for c in captions(forward_kinematics(poses), seed=0)}
    assert not written & {t.lower().strip(". ") for t in texts}


def test_methods_by_name():
    assert set(POSE_METHODS) >= {"wordless", "text", "matching", "vposer-optimize"}
    with pytest.raises(OohmgError, match="unknown pose method"):
        pose_generator("clip-magic")
    with pytest.raises(OohmgError, match="--objective"):
        pose_generator("matching", objective="pipeline")
    with pytest.raises(OohmgError, match="unknown methods"):
        H.paraphrase_report(methods=("nope",))


def test_matching_on_the_suite_beats_chance():
    """Measured on the shipped models (experiment paraphrases): Matching 137 / 160 = 0.856 [0.794, 0.902],
    a random prior pose 3 / 160 = 0.019 [0.006, 0.054]."""
    rep = H.paraphrase_report(methods=("matching",))
    rows = {r["method"]: r for r in rep["rows"]}
    m, chance = rows["matching"], rows["random prior pose"]
    assert rep["n"] == m["n"] == chance["n"] == 160
    assert m["accuracy"] >= 0.8 and chance["accuracy"] <= 0.08           # issue 9: retrieval >= 80 %
    assert m["lr_swaps"] <= 3
    assert m["ci95"][0] > chance["ci95"][1]                      # apart beyond their uncertainty
    assert m["ci95"][0] <= m["accuracy"] <= m["ci95"][1]
    assert 0.65 <= m["pipeline_score"] <= 0.85 and m["pipeline_score"] > chance["pipeline_score"] + 0.2


def test_wordless_generator_on_the_suite():
    """Measured on the shipped models (experiment paraphrases): the wordless generator with 8 proposals, the
    Matching pull and 5 steps of TPA from its answer 135 / 160 = 0.84 [0.78, 0.89], 3 left/right swaps,
    TPA-pipeline cosine 0.972, pipeline score 0.716 against Matching's 0.705 (137 / 160). Unrefined 140 / 160
    and 0.683; before the pull 127 / 160; the paper's one proposal gave 87 / 160."""
    rep = H.paraphrase_report(methods=("matching", "wordless"))
    m, g = ({r["method"]: r for r in rep["rows"]}[k] for k in ("matching", "wordless"))
    assert g["method"] == "wordless" and g["n"] == 160
    assert g["accuracy"] >= 0.8                                    # issue 9 asks >= 75 %; measured 0.844
    assert g["hits"] >= m["hits"] - 0.05 * g["n"]                  # and within 5 points of retrieval
    assert g["lr_swaps"] < 0.05 * g["n"]                           # and left/right swaps under 5 %
    assert g["tpa_pipeline_cos"] >= 0.97                           # TPA agrees with the pipeline on its poses
    assert g["pipeline_score"] >= m["pipeline_score"]              # and they score at least Matching's
    assert len(g["concepts_never_hit"]) <= 1


def test_refinement_curve_chose_the_shipped_steps_and_is_in_the_readme():
    """``scripts/probe_refinement.py``'s curve: its dev-file rule picks the lite preset's step count, the curve's
    row at that count is the shipped generator's paraphrase row, and the README shows the curve."""
    from pathlib import Path
    from oohmg_lite.text2pose import Text2PoseConfig
    rep = json.loads(asset_path("results/refinement_lite.json").read_text())
    steps = Text2PoseConfig.lite().refine_steps
    first = next(r["steps"] for r in rep["curve"] if r["dev"]["vs_matching"]["pipeline_score_diff_ci95"][0] > 0)
    assert rep["chosen_steps"] == rep["lite_refine_steps"] == first == steps == 5
    para = {r["method"]: r for r in json.loads(asset_path("results/paraphrases_lite.json").read_text())["rows"]}
    at = rep["curve"][steps]["all"]
    assert (at["hits"], at["pipeline_score"]) == (para["wordless"]["hits"], para["wordless"]["pipeline_score"])
    assert rep["curve"][0]["all"]["pipeline_score"] < rep["matching"]["all"]["pipeline_score"] < at["pipeline_score"]
    assert rep["pipeline_chooses_among_proposals"]["all"]["pipeline_score"] < rep["matching"]["all"]["pipeline_score"]
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for line in H.refinement_table(rep):
        assert line in readme, f"README lacks: {line}"


def test_readme_table_is_the_shipped_results_file():
    from pathlib import Path
    rep = json.loads(asset_path("results/paraphrases_lite.json").read_text())
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for line in H.readme_table(rep) + H.paired_table(rep):
        assert line in readme, f"README lacks: {line}"
    assert set(rep["vs_matching"]) == {r["method"] for r in rep["rows"]} - {"matching"}
    assert len(rep["rows"]) == 6 and rep["rows"][-1]["method"] == "random prior pose"
    assert [r["method"] for r in rep["rows"]][3:5] == ["vposer-optimize", f"vposer-optimize, {H.STARTS} starts"]
