"""What limits the 8-proposal wordless generator on the held-out paraphrases (issue 9, section 3)?

Two measurements, on the dev file (56 texts, ``texts/paraphrases.jsonl``) and the held-out one (104,
``paraphrases_heldout.jsonl``), judged geometrically (``heldout.judge``):

1. ``choice`` (about a minute): of each text's 8 proposals, does *any* show the concept (the oracle), and
   how many hits when TPA picks (``text2pose.proposal_objective`` at several latent penalties) or when the
   original pipeline (torch renderer) picks. If TPA's pick were the limit, the pipeline's would do better.
2. ``redistil`` (about 40 minutes on 2 cores; resumes): TPA distilled again with the lite preset, its
   "generated" poses now drawn from the shipped 8-proposal generator (the issue's "the poses the
   generator will actually make"), then both generators retrained on it; hits, pipeline score (pyrender)
   and TPA-pipeline cosine against the shipped chain, and the shipped generators with the new TPA
   choosing among their proposals. Weights go to ``runs/probe_redistil/`` (``--dir``); nothing is shipped.

    python scripts/probe_generator_limits.py choice
    python scripts/probe_generator_limits.py redistil [--dir runs/probe_redistil]
    python scripts/probe_generator_limits.py all --json assets/results/probe_generator_limits.json

Measured 2026-12-17 (``assets/results/probe_generator_limits.json``): some proposal shows the concept for
46/56 dev and 88/104 held-out texts (134/160, under Matching's 137); TPA's pick gets 45 and 82, the
pipeline's 43 and 80. The re-distilled TPA agrees with the pipeline better on the shipped generator's poses
(0.978 against 0.972) but the generator retrained on it hits fewer (42/56 and 76/104 against 45 and 82).
So neither TPA's choice nor TPA's agreement is what is left: the proposals themselves, and what the
teacher prefers (the pipeline's pick is no better by the geometric judge).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite.eval.heldout import judge, load_suite  # noqa: E402
from oohmg_lite.eval.methods import TEXT_MODE_WEIGHTS  # noqa: E402
from oohmg_lite.eval.retrieval import shown_concepts  # noqa: E402
from oohmg_lite.skeleton import full_pose  # noqa: E402
from oohmg_lite.teacher import load_teacher  # noqa: E402
from oohmg_lite.text2pose import Text2PoseConfig, load_text2pose, proposal_objective, train_text2pose  # noqa: E402
from oohmg_lite.tpa import load_tpa, train_tpa  # noqa: E402

SUITES = {"dev": "texts/paraphrases.jsonl", "heldout": "texts/paraphrases_heldout.jsonl"}
LAMBDAS = (0.0, 0.1, 0.3, 1.0)


@torch.no_grad()
def choice(teacher) -> dict:
    """The oracle and the hits of each way of choosing among the shipped generator's proposals."""
    g, out = load_text2pose(), {}
    for name, path in SUITES.items():
        texts, concepts = load_suite((path,))
        feats = g.features(texts)
        z = g(feats)                                                          # (B, K, L)
        B, K, L = z.shape
        poses = full_pose(g.prior.decode_axis_angle(z.reshape(B * K, L)).float())
        hit = torch.tensor([concepts[i // K] in s for i, s in enumerate(shown_concepts(poses))]).view(B, K)
        tf = F.normalize(teacher.encode_text(texts).float(), dim=-1)
        pipe = F.normalize(teacher.original_pipeline(poses, renderer="torch").float(), dim=-1).view(B, K, -1)
        rows = torch.arange(B)
        rec = {"n": B, "oracle": int(hit.any(1).sum()), "hits_per_text": round(float(hit.float().sum(1).mean()), 2),
               "pipeline_pick": int(hit[rows, (pipe * tf[:, None]).sum(-1).argmax(1)].sum())}
        for lam in LAMBDAS:
            obj = proposal_objective(z, feats, g.prior, g.tpa, lam)[0]
            rec[f"tpa_pick_lambda_{lam:g}"] = int(hit[rows, obj.argmax(1)].sum())
        out[name] = rec
        print("choice", name, json.dumps(rec), flush=True)
    return out


@torch.no_grad()
def suite_row(teacher, generator, tpas: dict) -> dict:
    """Hits, swaps, pyrender pipeline score and each TPA's cosine with the pipeline on ``generator``'s poses."""
    rec = {}
    for name, path in SUITES.items():
        texts, concepts = load_suite((path,))
        poses = generator.generate(texts)
        tf = F.normalize(teacher.encode_text(texts).float(), dim=-1)
        pipe = F.normalize(teacher.original_pipeline(poses).float(), dim=-1)
        j = judge(poses, concepts)
        rec[name] = {"hits": j["hits"], "n": j["n"], "swaps": j["lr_swaps"],
                     "pipeline_score": round(float((pipe * tf).sum(-1).mean()), 4),
                     **{f"cos_{k}": round(float((F.normalize(m.encode_pose(poses).float(), dim=-1) * pipe)
                                                .sum(-1).mean()), 4) for k, m in tpas.items()}}
    return rec


def redistil(teacher, where: Path) -> dict:
    """TPA re-distilled on the shipped generator's poses, the generators retrained on it, all compared."""
    where.mkdir(parents=True, exist_ok=True)
    if not (where / "tpa.pt").exists():
        train_tpa("lite", out=where / "tpa.pt", register=False, ckpt_path=where / "tpa.ckpt", progress=False)
    new = load_tpa(str(where / "tpa.pt"))
    for mode in ("random", "text"):
        if not (where / f"t2p_{mode}.pt").exists():
            train_text2pose(Text2PoseConfig.lite_without_pull(), mode=mode, tpa=new, out=where / f"t2p_{mode}.pt", register=False,
                            ckpt_path=where / f"t2p_{mode}.ckpt", progress=False)
    tpas = {"shipped_tpa": load_tpa(), "new_tpa": new}
    runs = {"wordless, shipped": load_text2pose(),
            "wordless, shipped, new TPA picks": load_text2pose(None, tpa=new),
            "wordless, retrained on the new TPA": load_text2pose(str(where / "t2p_random.pt"), tpa=new),
            "text, shipped": load_text2pose(TEXT_MODE_WEIGHTS),
            "text, shipped, new TPA picks": load_text2pose(TEXT_MODE_WEIGHTS, tpa=new),
            "text, retrained on the new TPA": load_text2pose(str(where / "t2p_text.pt"), tpa=new)}
    out = {"new_tpa_report": {k: v for k, v in new.report.items() if k.startswith("val_")}}
    for name, g in runs.items():
        out[name] = suite_row(teacher, g, tpas)
        print("redistil", name, json.dumps(out[name]), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("choice", "redistil", "all"))
    ap.add_argument("--dir", default="runs/probe_redistil", help="redistil: where its weights go (resumes)")
    ap.add_argument("--json", help="write the measurements here")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    teacher, out = load_teacher("mini"), {}
    if a.what in ("choice", "all"):
        out["choice"] = choice(teacher)
    if a.what in ("redistil", "all"):
        out["redistil"] = redistil(teacher, Path(a.dir))
    if a.json:
        from oohmg_lite.assets import atomic_write
        atomic_write(a.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=1) + "\n"))


if __name__ == "__main__":
    main()
