"""Why the lite generator makes 8 proposals per text: the runs that chose it, on the held-out paraphrases.

Usage: python scripts/probe_proposals.py [--out DIR]   (about an hour on one CPU thread: it trains four
generators against the shipped TPA and prior, then judges them; prints one line per run)

Each run is judged on the dev file (``paraphrases.jsonl``, 56 texts: what chose) and the held-out file
(``paraphrases_heldout.jsonl``, 104 texts: never used to choose), geometrically (``heldout.judge``).
Measured 2026-12-17 (dev hits / swaps, held-out hits / swaps):

    VPoserOptimize, 1 start (from z = 0)       32 / 4   57 / 10
    VPoserOptimize, 8 starts                   43 / 0   82 / 1     TPA's optimum, found: the ceiling
    generator, 1 head, 6000 steps (paper)      33 / 5   54 / 8     the generator shipped before
    generator, 1 head, 18000 steps             32 / 5   60 / 8     longer training barely helps
    generator, 8 heads, 6000 steps             45 / 0   82 / 1     chosen (best on dev); 748 s
    generator, 16 heads, 6000 steps            43 / 0   80 / 1     1281 s
    generator, 8 heads, 12000 steps            43 / 0   77 / 3

(VPoserOptimize with a larger latent penalty does worse, lambda_l2 0.3 / 1 / 3: dev 34 / 30 / 27; through
the pipeline instead of TPA, 300 steps: dev 18 / 56, the renderer's gradient finds poses that fool it.)
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite.eval.baselines import VPoserOptimize  # noqa: E402
from oohmg_lite.eval.heldout import FILES, judge, load_suite  # noqa: E402
from oohmg_lite.text2pose import Text2PoseConfig, train_text2pose  # noqa: E402

RUNS = {"generator, 1 head, 6000 steps (paper)": {"heads": 1},
        "generator, 1 head, 18000 steps": {"heads": 1, "epochs": 18},
        "generator, 8 heads, 6000 steps": {},
        "generator, 16 heads, 6000 steps": {"heads": 16},
        "generator, 8 heads, 12000 steps": {"epochs": 12}}


def report(name: str, gen) -> None:
    cells = []
    for f in FILES:
        texts, concepts = load_suite((f,))
        j = judge(gen.generate(texts), concepts)
        cells.append(f"{j['hits']:3d} / {j['lr_swaps']:<3d}")
    print(f"{name:42s} {'  '.join(cells)}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/probe_proposals", help="where the trained generators go (resumable)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"{'run':42s} dev hits / swaps, held-out hits / swaps")
    for starts in (1, 8):
        report(f"VPoserOptimize, {starts} start{'s' * (starts > 1)}", VPoserOptimize(starts=starts))
    for i, (name, over) in enumerate(RUNS.items()):
        cfg = dataclasses.replace(Text2PoseConfig.lite_without_pull(), **over)
        report(name, train_text2pose(cfg, out=out / f"run{i}.pt", ckpt_path=out / f"run{i}.ckpt", progress=False,
                                     evaluate=False))


if __name__ == "__main__":
    main()
