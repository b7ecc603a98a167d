"""Why the lite generator takes 5 steps of TPA from its answer (issue 9, section 3: "the generator's mean pipeline
score is at least Matching's"): the curve that chose them, on the held-out paraphrases.

Usage: python scripts/probe_refinement.py [--steps 8] [--json assets/results/refinement_lite.json]
(about two minutes on one CPU thread: it renders 17 x 160 poses through the pyrender pipeline)

The shipped generator (8 proposals, the Matching pull) answers each text with the proposal TPA's objective
scores best. Its poses show the concept more often than Matching's (140 of 160 against 137) but score lower
through the real pipeline (0.683 against 0.705). Two ways to raise that score without leaving the wordless
method:

- choose among the 8 proposals by the pipeline itself (the row "pipeline chooses among the 8": an oracle,
  for it renders every proposal): 0.695, still below Matching; the proposals hold no better pose;
- climb TPA's objective from the answer for a few Adam steps (``TextToPose.refine``): VPoserOptimize started
  at the generator's answer instead of the mean pose. Each step raises the pipeline's score and, past a
  few, costs hits: TPA is fooled further from the bank (VPoserOptimize's own optimum, 8 starts, scores
  0.740 and shows the concept for 121).

The step count is chosen on the dev file (``paraphrases.jsonl``, 56 texts) by the rule written in ``RULE``;
the held-out file (104 texts) is reported beside it. Every step count was printed for both files in one run,
so the held-out numbers were in view when the rule was written; the rule uses the dev file alone.
Measured 2026-12-17 (``assets/results/refinement_lite.json``): the rule picks 5 steps (dev pipeline score
+0.012 over Matching's, interval +0.001 to +0.024); on all 160 texts, 135 hits (Matching 137, -1.2 points,
interval -5.6 to +3.1) and a pipeline score of 0.716 (Matching's 0.705; +0.011, interval +0.005 to +0.017).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite.eval.baselines import Matching  # noqa: E402
from oohmg_lite.eval.heldout import FILES, _judge, load_suite, paired, score_poses  # noqa: E402
from oohmg_lite.skeleton import full_pose  # noqa: E402
from oohmg_lite.teacher import load_teacher  # noqa: E402
from oohmg_lite.text2pose import Text2PoseConfig, load_text2pose  # noqa: E402

RULE = ("the fewest refinement steps whose dev-file pipeline score is above Matching's with the paired bootstrap "
        "95 % interval of the difference above 0")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8, help="largest step count on the curve (default 8)")
    ap.add_argument("--json", help="write the curve here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    texts, expected = load_suite()
    n_dev = len(load_suite(FILES[:1])[0])
    gen = load_text2pose()
    teacher, tpa, prior = load_teacher("mini"), gen.tpa, gen.prior
    with torch.no_grad():
        text_feats = F.normalize(teacher.encode_text(texts).float(), dim=-1)
    parts = {"dev": slice(0, n_dev), "heldout": slice(n_dev, len(texts)), "all": slice(0, len(texts))}

    def measure(poses, ref=None):
        hits, scores = score_poses(poses, expected, text_feats, teacher, tpa)[1:]
        out = {}
        for name, sl in parts.items():
            v = _judge(poses[sl], expected[sl])[0]
            sc = scores[sl]
            v.update(pipeline_score=round(float(sc.mean()), 4))
            if ref is not None:
                v["vs_matching"] = paired(ref[0][sl], hits[sl], ref[1][sl], sc)
            out[name] = v
        return out, (hits, scores)

    matching, ref = measure(Matching().generate(texts))
    f = gen.features(texts)
    z0 = gen.latent(f, refine_steps=0)
    curve = []
    for k in range(args.steps + 1):
        z = gen.refine(z0, f, k)
        with torch.no_grad():
            poses = full_pose(prior.decode_axis_angle(z).float())
        row, _ = measure(poses, ref)
        curve.append({"steps": k, **row})
        d, a = row["dev"], row["all"]
        print(f"{k} steps: dev {d['hits']}/{d['n']} pipeline {d['pipeline_score']:.4f} "
              f"(vs Matching {d['vs_matching']['pipeline_score_diff']:+.4f} {d['vs_matching']['pipeline_score_diff_ci95']})"
              f" | all {a['hits']}/{a['n']} swaps {a['lr_swaps']} pipeline {a['pipeline_score']:.4f}", flush=True)
    with torch.no_grad():   # the oracle: all 8 proposals through the pipeline, the best-scoring one kept
        props = gen(f)
        n, k, d = props.shape
        every = full_pose(prior.decode_axis_angle(props.reshape(n * k, d)).float())
        pipe = F.normalize(teacher.original_pipeline(every).float(), dim=-1).view(n, k, -1)
        best = (pipe * text_feats[:, None]).sum(-1).argmax(1)
    oracle, _ = measure(every.view(n, k, 24, 3)[torch.arange(n), best], ref)
    a = oracle["all"]
    print(f"pipeline chooses among the 8: all {a['hits']}/{a['n']} pipeline {a['pipeline_score']:.4f}")
    chosen = next((r["steps"] for r in curve if r["dev"]["vs_matching"]["pipeline_score_diff_ci95"][0] > 0), None)
    shipped = Text2PoseConfig.lite().refine_steps
    print(f"rule: {RULE} -> {chosen} steps (the lite preset ships {shipped})")
    rep = {"rule": RULE, "chosen_steps": chosen, "lite_refine_steps": shipped, "refine_lr": gen.config.refine_lr,
           "n_dev": n_dev, "n": len(texts), "matching": matching, "curve": curve,
           "pipeline_chooses_among_proposals": oracle}
    if args.json:
        Path(args.json).write_text(json.dumps(rep, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
