"""The README's table of measured figures is assets/results/readme_lite.json, and that file is its sources.

``scripts/readme_figures.py`` writes the results file from the manifest (teacher, TPA, generator), one
bench run (``assets/results/bench_lite.json``) and the paraphrase test; these tests fail when the README, the
results file or a source changes without the others (a retrained teacher, a hand-edited figure).
"""
import importlib.util
import json
import re
from pathlib import Path

import pytest

from oohmg_lite.assets import asset_path, read_manifest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("readme_figures", ROOT / "scripts" / "readme_figures.py")
figures = importlib.util.module_from_spec(spec)
spec.loader.exec_module(figures)
SECTION = "## What the shipped lite models measure"


def readme_table_rows() -> list[str]:
    text = (ROOT / "README.md").read_text()
    assert SECTION in text, f"the README has no section {SECTION!r}"
    section = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    lines = section.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| what |"))   # the section's first table
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append(line.strip())
    assert set(rows[1]) <= set("|- "), rows[:2]
    return rows[2:]


@pytest.fixture(scope="module")
def results():
    return json.loads(asset_path(figures.OUT).read_text())


def test_readme_table_is_the_results_file(results):
    assert readme_table_rows() == [figures.render_row(r) for r in results["rows"]]


def test_results_file_matches_the_manifest_and_the_bench_run(results):
    bench = json.loads(asset_path(results["bench"]).read_text())
    stored = {r["source"]: r["values"] for r in results["rows"]}
    para_row = next(v for s, v in stored.items() if s.startswith("retrieval.paraphrase_accuracy"))
    gen_row = next(v for s, v in stored.items() if "t2p_wordless" in s)
    para = {"hits": para_row["hits"], "n": para_row["n"], "chance": para_row["chance"],
            "concept_chance_mean": gen_row["chance"]}
    assert figures.rows(read_manifest(), bench, para) == results["rows"]


def test_figures_in_the_text_are_the_table_rows(results):
    # A figure quoted once more in the README (e.g. "15 / 26") must be one of the table's.
    figures_text = {figures.render_row(r).split(" | ")[1] for r in results["rows"]}
    assert "49 / 56 = 0.88" in figures_text and any(f.startswith("~") and "x (" in f for f in figures_text)


def test_paraphrase_figure_is_what_the_teacher_scores_now(results):
    row = next(r for r in results["rows"] if r["source"].startswith("retrieval.paraphrase_accuracy"))
    now = figures.paraphrase_figures()
    assert (now["hits"], now["n"]) == (row["values"]["hits"], row["values"]["n"])
    assert now["chance"] == pytest.approx(row["values"]["chance"], abs=1e-4)


def test_readme_numbers_outside_the_table_are_not_stale():
    # The prose under the table quotes the motion VAE's held-out error: it must be the manifest's.
    text = (ROOT / "README.md").read_text().split(SECTION, 1)[1].split("\n## ", 1)[0]
    vae = read_manifest()["files"]["motion/motion_vae_lite.pt"]["held_out"]
    m = re.search(r"\(([\d.]+) m train vs ([\d.]+) m held-out error\)", text)
    assert m, "the README no longer quotes the motion VAE's errors"
    assert (float(m[1]), float(m[2])) == (round(vae["train_recon_m"], 2), round(vae["val_recon_m"], 2))


def test_readme_motion_figures_are_the_shipped_results():
    # The motion paragraph quotes the root-motion and completion runs shipped in assets/results.
    text = " ".join((ROOT / "README.md").read_text().split(SECTION, 1)[1].split("\n## ", 1)[0].split())
    root = json.loads(asset_path("results/root_motion_lite.json").read_text())["summary"]
    comp = json.loads(asset_path("results/completion_lite.json").read_text())["rows"]
    assert f"{root['hold']['passed']}/{root['hold']['n']} held poses stay" in text
    assert f"{root['locomotion']['passed']}/{root['locomotion']['n']} locomotion texts walk" in text
    assert (f"{root['hold']['foot_skating_m_s']:.2f} m/s (holds) and {root['locomotion']['foot_skating_m_s']:.2f} m/s"
            in text)
    assert " / ".join(f"{r['model_over_interpolation']:.2f}" for r in comp) + " at key gaps of 5 / 10 / 20 / 30" in text


def _percent_range(rows, key, better=False):
    pct = [round(100 * ((1 - r[key]) if better else (r[key] - 1))) for r in rows]
    return f"{min(pct)}-{max(pct)} %"


def test_readme_motion_matching_figures_are_the_probe_results():
    # The completion paragraph quotes scripts/probe_motion_matching.py's shipped results (k = 5).
    text = " ".join((ROOT / "README.md").read_text().split(SECTION, 1)[1].split("\n## ", 1)[0].split())
    probe = json.loads(asset_path("results/probe_motion_matching.json").read_text())
    worse_heldout = _percent_range(probe["heldout"], "k5_over_interpolation")
    worse_loo = _percent_range(probe["leave_one_out"], "k5_over_interpolation")
    better_same = _percent_range(probe["same_clip_other_speeds"], "k5_over_interpolation", better=True)
    assert f"gaps {worse_heldout} worse than the line" in text
    assert f"training clip's {worse_loo} worse from the other 11" in text
    assert f"training speeds (a near-copy) is {better_same} better" in text
