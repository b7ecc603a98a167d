"""Experiments behind notebook 03's tables: row shapes, determinism, the paper's numbers, checks (tiny runs)."""
import json

import pytest
import torch

from oohmg_lite.eval import experiments as ex
from oohmg_lite.errors import OohmgError

Q = ex.ExperimentConfig.quick()


def test_unseen_texts_are_the_paraphrases_spread_over_concepts():
    texts, cons = ex.unseen_texts()
    assert len(texts) == len(cons) == 56
    few, few_cons = ex.unseen_texts(6)
    assert len(few) == 6 and few[0] == texts[0] and few[-1] == texts[-1]
    assert len(set(few_cons)) == 6                        # evenly spaced: six different concepts


def test_seen_texts_are_training_captions_and_seeded():
    train = set(ex.training_captions(Q))
    seen = ex.seen_texts(Q)
    assert len(seen) == Q.n_texts and set(seen) <= train
    assert ex.seen_texts(Q) == seen


def test_generator_config_takes_the_experiment_sizes():
    cfg = ex.generator_config(Q, mode="text", loss="score", lambda_l2=0.05, steps=7)
    assert (cfg.hidden, cfg.blocks, cfg.batch_size, cfg.steps) == (Q.hidden, Q.blocks, Q.batch_size, 7)
    assert (cfg.mode, cfg.loss, cfg.lambda_l2) == ("text", "score", 0.05)
    with pytest.raises(OohmgError):
        ex.generator_config(Q, mode="words")
    with pytest.raises(OohmgError):
        ex.generator_config(Q, steps=0)
    with pytest.raises(OohmgError):
        ex.lambda_l2_table(config="huge")


def test_lambda_table_rows_are_plain_and_deterministic():
    ex.clear_cache()
    rows = ex.lambda_l2_table((0.0, 0.1), config=Q)
    assert [r["lambda_l2"] for r in rows] == [0.0, 0.1]
    for r in rows:
        assert all(isinstance(v, (int, float, str)) for v in r.values())
        assert -1 <= r["teacher_score"] <= 1 and r["in_distrib"] >= 0
        assert {"top1", "top5", "top10"} <= set(r)
    assert rows[1]["paper_clip_score"] == 0.2694 and rows[0]["paper_top50"] == 0.7224
    json.dumps(rows)
    ex.clear_cache()                                     # retrain from scratch: the same numbers
    again = ex.lambda_l2_table((0.0, 0.1), config=Q)
    timeless = lambda rs: [{k: v for k, v in r.items() if k != "train_s"} for r in rs]  # noqa: E731
    assert timeless(again) == timeless(rows)
    # the L2 penalty is felt even in 4 steps: the latent is smaller with it
    assert rows[1]["train_l2"] < rows[0]["train_l2"]


def test_runs_are_memoised_and_shared_between_tables():
    ex.clear_cache()
    a = ex.train_generator(Q, "random", "tpa", 0.1)
    assert ex.train_generator(Q, "random", "tpa", 0.1) is a
    assert ex.train_generator(Q, "random", "tpa", 0.15) is not a


def test_text_vs_random_has_a_row_per_mode_and_both_sets():
    rows = ex.text_vs_random(config=Q, modes=("random", "text"))
    assert [r["mode"] for r in rows] == ["random", "text"]
    assert rows[0]["train_texts"] == 0 and rows[1]["train_texts"] == len(set(ex.training_captions(Q)))
    for r in rows:
        for s in ("seen", "unseen"):
            assert -1 <= r[f"{s}_teacher_score"] <= 1 and f"{s}_top5" in r
        assert 0 <= r["unseen_concept_acc"] <= 1 and "seen_concept_acc" not in r


def test_score_vs_tpa_rows_and_paper_alignment():
    rows = ex.score_vs_tpa(tpa_checkpoints=[3, "shipped"], config=Q)
    assert [r["tpa"] for r in rows] == ["3 steps", "shipped"]
    assert rows[0]["tpa_steps"] == 3 and rows[1]["tpa_steps"] > 1000
    # a 3-step TPA is far from the pipeline; the shipped one is close (its held-out cosine)
    assert rows[0]["tpa_val_cos"] < rows[1]["tpa_val_cos"] - 0.2
    assert rows[1]["paper_iterations"] == "1e6" and rows[1]["paper_text_l_tpa"] == 0.2601
    assert all(-1 <= r[k] <= 1 for r in rows for k in ("text_score", "text_l_tpa"))
    with pytest.raises(OohmgError):
        ex.score_vs_tpa(tpa_checkpoints=[1.5], config=Q)


def test_methods_table_has_every_method_and_metric():
    rows = ex.methods_table(config=Q, steps=4)
    assert [r["method"] for r in rows] == ["Ours (Random+L_TPA)", "Matching", "Optimize", "VPoserOptimize"]
    for r in rows:
        assert {"teacher_score", "in_distrib", "cycle_loss", "cycle_floor", "top1", "ms_per_pose"} <= set(r)
        assert r["ms_per_pose"] > 0
    # Matching retrieves by the very pipeline features the score uses: it cannot be beaten at it by much
    assert rows[1]["teacher_score"] >= max(r["teacher_score"] for r in rows) - 0.05


def test_markdown_table():
    md = ex.markdown_table([{"a": 1, "b": 0.123456}, {"a": 2, "c": "x"}], digits=2)
    assert md.splitlines() == ["| a | b | c |", "|---|---|---|", "| 1 | 0.12 |  |", "| 2 |  | x |"]
    with pytest.raises(OohmgError):
        ex.markdown_table([])
    md = ex.markdown_table([{"m": "a", "top1": 13 / 16}], counts={"top1": 16})
    assert md.splitlines()[-1] == "| a | 13/16 [0.57, 0.93] |"


def test_count_cell_gives_the_count_and_its_wilson_interval():
    assert ex.count_cell(13 / 16, 16) == "13/16 [0.57, 0.93]"   # heldout.wilson(13, 16)
    assert ex.count_cell(0.0, 32) == "0/32 [0.00, 0.11]"
    assert ex.count_cell(0.8438, 32).startswith("27/32 [")     # 27/32 as a row rounds it (4 decimals)
    assert ex.count_cell(2.9 / 32, 32).startswith("2.9/32 [")  # an expected count from ties keeps a decimal


def test_run_experiment_writes_json(tmp_path):
    out = tmp_path / "lambda.json"
    res = ex.run_experiment("lambda", ex.ExperimentConfig.quick(), out=out, progress=False)
    saved = json.loads(out.read_text())
    assert saved["rows"] == res["rows"] and len(saved["rows"]) == 4
    assert saved["command"].startswith("python -m oohmg_lite experiment lambda")
    with pytest.raises(OohmgError):
        ex.run_experiment("table9", "quick")


# ---------------------------------------------------------------------------------- motion completion
def test_realism_stats_on_known_motions():
    """A rigid body gliding at 1 m/s with its feet on the floor: no acceleration, no jitter, skating 1 m/s;
    the same lifted 0.5 m: never in contact."""
    from oohmg_lite.skeleton import forward_kinematics
    T = 20
    trans = torch.zeros(T, 3)
    trans[:, 0] = torch.arange(T) / 20.0
    j = forward_kinematics(torch.zeros(T, 24, 3), trans)
    j[..., 1] -= j[..., 1].min()                           # the lowest joint on the floor
    s = ex.realism_stats([j], fps=20.0)
    assert s["accel_max_m_s2"] < 1e-3 and s["jitter_m_s3"] < 0.1   # float32 rounding only
    assert abs(s["foot_skating_m_s"] - 1.0) < 1e-4 and s["foot_contact_fraction"] == 1.0
    up = j.clone()
    up[..., 1] += 0.5
    assert ex.realism_stats([up])["foot_contact_fraction"] == 0.0


def test_completion_report_on_the_held_out_clips(tmp_path):
    """Measured with the shipped lite motion model (metres, gaps 5/10/20/30): model 0.035/0.082/0.117/0.135,
    interpolation 0.037/0.074/0.116/0.142 -- the model wins by 5 % at 5 and 30 frames, loses by 11 % at 10
    and is level at 20, not the 15 % lead issue 10 asks (notebook 04 says why); its keys are exact (the gated
    residual). On the clips it was trained on it is 10-22 % better than interpolation at every gap
    (measured 0.90/0.88/0.78/0.82): what it learns does not carry to the clips it never saw."""
    rep = ex.run_experiment("completion", out=tmp_path / "c.json", progress=False)
    rows = {r["gap"]: r for r in rep["rows"]}
    assert sorted(rows) == [5, 10, 20, 30]
    assert len(rep["clips"]) == 6 and {"dance_b", "getup_faceup", "spinkick"} <= set(rep["clips"])
    interp = [rows[g]["interpolation_m"] for g in (5, 10, 20, 30)]
    assert interp == sorted(interp) and 0.02 < interp[0] < 0.06 and 0.1 < interp[-1] < 0.2
    for r in rows.values():
        assert abs(r["model_over_interpolation"] - r["model_m"] / r["interpolation_m"]) < 1e-9
        assert 0 < r["model_m"] < 0.2 and r["frames"] > 200
    mocap = rep["realism"]["mocap"]
    assert 8 < mocap["accel_mean_m_s2"] < 14 and 0.2 < mocap["foot_skating_m_s"] < 0.6
    for g in (5, 10, 20, 30):
        assert set(rep["realism"][f"gap{g}"]) == {"model", "interpolation", "cubic"}
    # Catmull-Rom through the same keys: measured 0.90/1.00/1.03/0.99 of linear at gaps 5/10/20/30
    for g, r in rows.items():
        assert 0.85 < r["cubic_m"] / r["interpolation_m"] < 1.1 and 0 <= r["model_key_m"] < 0.05
    assert rows[5]["cubic_m"] < 0.95 * rows[5]["interpolation_m"]
    seen = rep["trained_clips"]
    assert len(seen["clips"]) == 24 and not {"dance_b", "getup_faceup", "spinkick"} & set(seen["clips"])
    for r in seen["rows"]:  # what the model learnt: better than the line on its own clips, at every gap
        assert r["model_over_interpolation"] < 0.95, r
    saved = json.loads((tmp_path / "c.json").read_text())
    assert saved["rows"] == rep["rows"] and saved["realism"]["mocap"] == mocap
    assert saved["command"].startswith("python -m oohmg_lite experiment completion")


def test_clip_root_speeds_say_the_data_never_holds_still():
    """Measured: no shipped clip is still (root slower than 0.2 m/s) for more than 53 % of its frames
    (getup_facedown), walk and run never; every clip's mean root speed is 0.22-3.5 m/s."""
    rows = {r["clip"]: r for r in ex.clip_root_speeds()}
    assert len(rows) == 15 and {"walk", "run", "getup_facedown"} <= set(rows)
    assert all(r["still_fraction"] < 0.6 and r["mean_speed_m_s"] > 0.2 for r in rows.values())
    assert rows["walk"]["still_fraction"] == 0.0 and rows["run"]["mean_speed_m_s"] > 3.0


def test_root_motion_report_holds_stay_and_steps_walk(tmp_path):
    """Issue 10 §2 on the 28 held-out motion texts with the shipped models, 15 s each. Measured: all 16
    held poses keep their pelvis in place (max drift 0.00 m) and 8 of the 12 locomotion texts walk
    (19-42 lead swaps, 12.2-14.4 m); 4 texts' generated poses are not steps, so they hold. With
    ``feet.clean_feet`` the mean foot skating is 0.03 m/s (holds) and 0.11 (locomotion) against the mocap
    clips' 0.03-0.73, and the lowest joint stands at 0.025 m (the mocap's mean 0.03; without the clean-up
    0.015 and 0.021 m; the earlier motion weights sank to -0.08 and -0.05 m)."""
    rep = ex.run_experiment("root-motion", out=tmp_path / "r.json", progress=False)
    s = rep["summary"]
    assert s["hold"]["n"] == 16 and s["locomotion"]["n"] == 12
    assert s["hold"]["passed"] >= 15 and s["locomotion"]["passed"] >= 7
    assert s["hold"]["ci95"][0] <= s["hold"]["passed"] / 16 <= s["hold"]["ci95"][1]
    mocap = s["mocap_foot_skating_m_s"]
    assert 0.0 < mocap["min"] < mocap["mean"] < mocap["max"] < 1.0
    assert s["hold"]["foot_skating_m_s"] < mocap["mean"] and s["locomotion"]["foot_skating_m_s"] < mocap["mean"]
    floor = s["mocap_floor_m"]
    assert -0.01 < floor["min"] < floor["mean"] < floor["max"] < 0.1
    assert all(0.02 < s[k]["floor_m"] < floor["max"] for k in ("hold", "locomotion"))   # on the floor, not in it
    for r in rep["rows"]:
        if r["kind"] == "hold":
            assert r["pass"] == (r["max_drift_m"] <= ex.HOLD_RADIUS_M)
        elif r["pass"]:
            assert r["lead_swaps"] >= ex.WALK_MIN_SWAPS and r["travel_m"] >= ex.WALK_MIN_TRAVEL_M
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved["summary"] == s and saved["command"].startswith("python -m oohmg_lite experiment root-motion")


def test_motion_prompts_file_is_checked(tmp_path):
    bad = tmp_path / "m.jsonl"
    bad.write_text('{"text": "a walk", "kind": "dance"}\n')
    with pytest.raises(OohmgError, match="kind must be 'hold' or 'locomotion'"):
        ex.load_motion_prompts(bad)
    bad.write_text('{"text": "a walk"}\n')
    with pytest.raises(OohmgError, match="is not a JSON object with 'text' and 'kind'"):
        ex.load_motion_prompts(bad)
    rows = ex.load_motion_prompts()
    assert len(rows) == 28 and {r["kind"] for r in rows} == {"hold", "locomotion"}
