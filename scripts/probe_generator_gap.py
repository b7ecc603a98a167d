"""Where the wordless generator misses a paraphrase that Matching (the teacher's own retrieval) hits: are
its poses scored *higher* than Matching's by TPA and the pipeline (TPA fooled, or the judge stricter than
the teacher), or *lower* (the generator does not reach the pose the teacher prefers)?

Usage: python scripts/probe_generator_gap.py   (about a minute on 2 cores; shipped weights; prints only)

Measured 2026-12-17 on the one-proposal wordless generator shipped before the proposals (commit ff4be32;
the 8-proposal generator after it: 17 texts, TPA 0.693 against 0.684, the generator higher by TPA in 12
of the 17 but by the pipeline in 7, so what misses remain are now mostly TPA's errors): 52 of the 160 texts; TPA score 0.683 (Matching) against
0.590 (generator), pipeline (torch renderer) 0.701 against 0.569; the generator's pose scores higher by TPA
in 19 of the 52 and by the pipeline in 11. So most misses are poses the generator does not reach, not TPA
fooled: 22 of the 52 are front kicks, kneeling or bending forward, where its poses score 0.26-0.59 by the
pipeline against Matching's 0.65-0.80 (VPoserOptimize, through the same prior, hits each of those
concepts at least once). That led to the proposals: scripts/probe_proposals.py.
"""
from __future__ import annotations

import statistics
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite.eval.heldout import FILES, load_suite  # noqa: E402
from oohmg_lite.eval.retrieval import shown_concepts  # noqa: E402
from oohmg_lite.teacher import load_bank, load_teacher  # noqa: E402
from oohmg_lite.text2pose import load_text2pose  # noqa: E402
from oohmg_lite.tpa import load_tpa  # noqa: E402


def main() -> None:
    teacher, bank, tpa, generator = load_teacher("mini"), load_bank(), load_tpa(), load_text2pose()
    texts, concepts = load_suite(FILES)
    feats = teacher.encode_text(texts)
    matched = bank.poses[(feats @ F.normalize(bank.features.float(), dim=-1).T).argmax(1)]
    made = generator.generate(texts)
    shown_m, shown_g = shown_concepts(matched), shown_concepts(made)
    with torch.no_grad():
        tpa_m, tpa_g = ((tpa.encode_pose(p) * feats).sum(-1) for p in (matched, made))
    pipe_m, pipe_g = ((teacher.original_pipeline(p, renderer="torch") * feats).sum(-1) for p in (matched, made))
    rows = [i for i, c in enumerate(concepts) if c in shown_m[i] and c not in shown_g[i]]
    mean = lambda x: statistics.mean(x[rows].tolist())  # noqa: E731
    print(f"Matching hits, wordless generator misses: {len(rows)} of {len(texts)}")
    print(f"TPA score: Matching {mean(tpa_m):.3f}, generator {mean(tpa_g):.3f}; "
          f"generator higher in {sum(int(tpa_g[i] > tpa_m[i]) for i in rows)} of {len(rows)}")
    print(f"pipeline score: Matching {mean(pipe_m):.3f}, generator {mean(pipe_g):.3f}; "
          f"generator higher in {sum(int(pipe_g[i] > pipe_m[i]) for i in rows)} of {len(rows)}")
    for i in rows:
        print(f"  {concepts[i]:18s} TPA {tpa_m[i]:.2f} / {tpa_g[i]:.2f}  pipeline {pipe_m[i]:.2f} / {pipe_g[i]:.2f}"
              f"  generator shows {', '.join(sorted(shown_g[i])) or '-'}  | {texts[i]}")


if __name__ == "__main__":
    main()
