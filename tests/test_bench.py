"""The bench runs every stage side by side and reports ratios (no timing is asserted: that is its job)."""
import json
import subprocess
import sys

from oohmg_lite.eval import bench

EXPECTED = {"render_5views_64px_poses_per_s", "render_5views_224px_poses_per_s", "original_pipeline_poses_per_s",
            "render_5views_64px_torch_poses_per_s", "original_pipeline_torch_poses_per_s", "tpa_poses_per_s",
            "text_to_pose_ms", "vposer_optimize_ms", "vposer_optimize_pipeline_ms", "text_to_motion_ms",
            "interpolation_ms", "text_to_motion_30s_ms"}


def test_bench_measures_every_stage_with_the_shipped_weights():
    rep = bench.run(n_poses=4, repeats=1, threads=1, pipeline_steps=5)
    assert rep["skipped"] == {}
    assert EXPECTED <= set(rep["results"]) and all(v > 0 for v in rep["results"].values())
    r = rep["ratios"]
    assert abs(r["tpa_speedup_over_original_pipeline"]
               - rep["results"]["tpa_poses_per_s"] / rep["results"]["original_pipeline_poses_per_s"]) < 1e-9
    assert {"generator_speedup_over_vposer_optimize", "text_to_motion_over_interpolation_time"} <= set(r)
    assert rep["machine"]["torch_threads"] == 1 and rep["settings"]["n_poses"] == 4
    # The batched stages run at realistic batches (256 and 1,024 with the default 32 poses).
    assert rep["settings"]["torch_batch"] == 32 and rep["settings"]["tpa_batch"] == 128
    assert abs(r["torch_render_speedup_over_pyrender"] - rep["results"]["render_5views_64px_torch_poses_per_s"]
               / rep["results"]["render_5views_64px_poses_per_s"]) < 1e-9
    assert "torch_pipeline_speedup_over_pyrender" in r
    assert 1 <= rep["results"]["vposer_optimize_pipeline_steps"] <= 5
    assert "generator_speedup_over_vposer_optimize_pipeline" in r


def test_fresh_texts_never_repeat():
    gen = bench._fresh_texts()
    texts = [next(gen) for _ in range(50)]
    assert len(set(texts)) == 50


def test_bench_cli_json_and_bad_input():
    out = subprocess.run([sys.executable, "-m", "oohmg_lite", "bench", "--poses", "0"], capture_output=True, text=True)
    assert out.returncode == 2 and "at least 1" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run([sys.executable, "-m", "oohmg_lite", "bench", "--pipeline-steps", "0"], capture_output=True,
                         text=True)
    assert out.returncode == 2 and "--pipeline-steps must be at least 1" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run([sys.executable, "-m", "oohmg_lite", "bench", "--json", "--poses", "2", "--repeats", "1",
                          "--threads", "1", "--pipeline-steps", "3"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert EXPECTED <= set(json.loads(out.stdout)["results"])
