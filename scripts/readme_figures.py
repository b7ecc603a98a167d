"""Make ``assets/results/readme_lite.json``: every figure of the README's "What the shipped lite models
measure" table, with where it comes from, so the README and the notebooks cannot drift apart.

Usage: python scripts/readme_figures.py [BENCH_JSON]

Sources: the manifest's records of the shipped weights (teacher, TPA, generator), the paraphrase test
(computed here with the shipped teacher and bank: seconds), and ``assets/results/bench_lite.json``, one
``python -m oohmg_lite bench --threads 1 --json`` run (copied from BENCH_JSON when given). Each row keeps
format strings and the values they are filled with; ``tests/test_readme_figures.py`` fills them and
compares with the README, and checks the values against their sources.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from oohmg_lite.assets import assets_dir, read_manifest, register_asset  # noqa: E402

OUT = "results/readme_lite.json"
BENCH = "results/bench_lite.json"
BENCH_CMD = "python -m oohmg_lite bench --threads 1 --repeats 7"


def paraphrase_figures() -> dict:
    import numpy as np
    from oohmg_lite.eval import retrieval
    from oohmg_lite.teacher import load_bank, load_teacher
    teacher, bank = load_teacher("mini"), load_bank()
    hits = retrieval.paraphrase_accuracy(teacher, bank, retrieval.PARAPHRASES)
    chance = retrieval.concept_chance(bank)
    return {"hits": sum(h["hit"] for h in hits), "n": len(hits),
            "chance": round(float(np.mean([chance[h["concept"]] for h in hits])), 4),
            "concept_chance_mean": round(float(np.mean(list(chance.values()))), 4)}


def rows(man: dict, bench: dict, para: dict) -> list[dict]:
    f = man["files"]
    val, tpa, t2p = f["teacher/mini.pt"]["val"], f["tpa/tpa_lite.pt"], f["text2pose/t2p_wordless_lite.pt"]
    res, ratio = bench["results"], bench["ratios"]
    n_concepts = round(len(t2p["concept_hits"]) / t2p["concept_acc"])
    return [
        {"what": "teacher, held-out captions, text -> pose R@1 / R@5 ({n} poses; chance {c1:.4f} / {c5:.4f})",
         "figure": "{r1:.3f} / {r5:.3f}",
         "reproduce": "`notebooks/01_foundation_model.ipynb` (`retrieval.heldout_retrieval`)",
         "values": {"n": val["n"], "c1": val["chance R@1"], "c5": val["chance R@5"],
                    "r1": val["text->pose R@1"], "r5": val["text->pose R@5"]},
         "source": "manifest: teacher/mini.pt val"},
        {"what": "teacher, {n} hand-written paraphrases, top-1 pose shows the concept (chance {chance:.3f})",
         "figure": "{hits} / {n} = {acc:.2f}",
         "reproduce": "`tests/test_teacher.py`, notebook 01",
         "values": {"hits": para["hits"], "n": para["n"], "chance": para["chance"],
                    "acc": round(para["hits"] / para["n"], 4)},
         "source": "retrieval.paraphrase_accuracy(load_teacher('mini'), load_bank())"},
        {"what": "TPA vs the original pipeline, cosine on {n} held-out bank poses",
         "figure": "{cos:.3f}", "reproduce": "`notebooks/02_tpa_distillation.ipynb`",
         "values": {"n": tpa["data"]["bank_val"], "cos": tpa["val_bank_cos"]},
         "source": "manifest: tpa/tpa_lite.pt val_bank_cos"},
        {"what": "wordless generator, the {n} concept prompts: generated pose shows the concept "
                 "(random bank pose: {chance:.3f})",
         "figure": "{hits} / {n} = {acc:.2f}",
         "reproduce": "`text2pose.evaluate_generator(load_text2pose())`",
         "values": {"hits": len(t2p["concept_hits"]), "n": n_concepts, "acc": t2p["concept_acc"],
                    "chance": para["concept_chance_mean"]},
         "source": "manifest: text2pose/t2p_wordless_lite.pt concept_hits; chance: retrieval.concept_chance"},
        {"what": "TPA speed-up over the original pipeline through pyrender / through the torch renderer "
                 "(batches of {tb} / {n} / {b} poses, 1 thread)",
         "figure": "~{x:.0f}x / ~{xt:.0f}x ({tpa:,.0f} vs {pipe:.0f} / {pipet:.0f} poses/s)", "reproduce": f"`{BENCH_CMD}`",
         "values": {"tb": bench["settings"]["tpa_batch"], "n": bench["settings"]["n_poses"],
                    "b": bench["settings"]["torch_batch"], "x": ratio["tpa_speedup_over_original_pipeline"],
                    "xt": res["tpa_poses_per_s"] / res["original_pipeline_torch_poses_per_s"],
                    "tpa": res["tpa_poses_per_s"], "pipe": res["original_pipeline_poses_per_s"],
                    "pipet": res["original_pipeline_torch_poses_per_s"]},
         "source": BENCH},
        {"what": "generator speed-up over VPoserOptimize (one text, encoding included)",
         "figure": "~{x:.0f}x ({gen:.1f} ms vs {opt:.0f} ms)", "reproduce": f"`{BENCH_CMD}`",
         "values": {"x": ratio["generator_speedup_over_vposer_optimize"], "gen": res["text_to_pose_ms"],
                    "opt": res["vposer_optimize_ms"]},
         "source": BENCH},
        {"what": "generator speed-up over VPoserOptimize through the original pipeline (torch renderer + image "
                 "tower, run to convergence: {steps} steps; one text)",
         "figure": "~{x:.0f}x ({gen:.1f} ms vs {opt:.1f} s)", "reproduce": f"`{BENCH_CMD}`",
         "values": {"x": ratio["generator_speedup_over_vposer_optimize_pipeline"], "gen": res["text_to_pose_ms"],
                    "opt": res["vposer_optimize_pipeline_ms"] / 1000, "steps": res["vposer_optimize_pipeline_steps"]},
         "source": BENCH},
        {"what": "text -> {frames}-frame motion / Interpolation baseline",
         "figure": "{motion:.1f} ms / {interp:.1f} ms", "reproduce": f"`{BENCH_CMD}`",
         "values": {"frames": bench["settings"]["frames"], "motion": res["text_to_motion_ms"],
                    "interp": res["interpolation_ms"]},
         "source": BENCH},
        {"what": "torch renderer over pyrender, 5 views at 64 px (batches of {batch} / {n} poses, 1 thread): "
                 "render / whole original pipeline",
         "figure": "{render:.1f}x / {pipe:.1f}x ({tr:.0f} vs {gr:.0f} poses/s rendered)", "reproduce": f"`{BENCH_CMD}`",
         "values": {"batch": bench["settings"]["torch_batch"], "n": bench["settings"]["n_poses"],
                    "render": ratio["torch_render_speedup_over_pyrender"],
                    "pipe": ratio["torch_pipeline_speedup_over_pyrender"],
                    "tr": res["render_5views_64px_torch_poses_per_s"], "gr": res["render_5views_64px_poses_per_s"]},
         "source": BENCH},
        {"what": "one 5-view render, 224 px / 64 px (Mesa llvmpipe)",
         "figure": "{r224:.0f} ms / {r64:.0f} ms per pose", "reproduce": f"`{BENCH_CMD}`",
         "values": {"r224": 1000 / res["render_5views_224px_poses_per_s"],
                    "r64": 1000 / res["render_5views_64px_poses_per_s"]},
         "source": BENCH},
    ]


def render_row(row: dict) -> str:
    v = row["values"]
    return f"| {row['what'].format(**v)} | {row['figure'].format(**v)} | {row['reproduce']} |"


def main(argv: list[str]) -> int:
    if argv:
        shutil.copy(argv[0], assets_dir() / BENCH)
        register_asset(BENCH, made_by=f"{BENCH_CMD} --json", licence="MIT (kit)",
                       contents="one bench run on the kit's development machine (2 shared CPU cores, no GPU)")
    bench = json.loads((assets_dir() / BENCH).read_text())
    out = {"made_by": "python scripts/readme_figures.py", "bench": BENCH,
           "rows": rows(read_manifest(), bench, paraphrase_figures())}
    (assets_dir() / OUT).write_text(json.dumps(out, indent=1) + "\n")
    register_asset(OUT, made_by="python scripts/readme_figures.py", licence="MIT (kit)",
                   contents="the README's table of measured figures: format strings, values and their sources")
    print("\n".join(render_row(r) for r in out["rows"]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
