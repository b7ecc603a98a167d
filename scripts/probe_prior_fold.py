"""Why does the wordless generator never bend forward at the waist (issue 9, section 3)? Partly the pose prior.

The prior models the 21 body joints of a root-identity pose. Its synthetic training poses (the concept
poses and the random poses within the joint limits) enter it with the root dropped, so a concept pose that
bends forward by tilting its pelvis arrives as an upright torso over legs swung back: the shipped prior's
pools hold almost no forward bend (none among the concept poses, ``tests/test_prior.py``; 9 of 20,000
random ones). The teacher's and TPA's poses instead have the
tilt folded into the spine and hips (``teacher_train.fold_root``), so the bank's forward bends are bends of
spine1, which the prior has not learnt to decode. This probe trains the prior with the fold
(``PriorConfig.fold_root``), both generators on it, and compares with the shipped chain:

1. ``prior``: of the bank's poses showing each concept, how many still show it after the prior's
   encode -> decode, and the mocap reconstruction error, for both priors;
2. ``suite``: the paraphrase suite (dev 56 / held-out 104 texts) for the four generators: hits, left/right
   swaps, pipeline score (pyrender), TPA score, TPA-pipeline cosine, and the per-concept hits that moved.

    python scripts/probe_prior_fold.py [--dir runs/probe_fold] [--json FILE]   # train what is missing, evaluate
    python scripts/probe_prior_fold.py seed --seed 1 --prior shipped|folded   # another training seed
    python scripts/probe_prior_fold.py ensemble [--json FILE]   # the shipped prior's seeds pooled (TPA picks)

The shipped results file: the first command (trains the folded prior and both generators), then ``seed`` for
seeds 1 and 2 with each prior, then the first command again with ``--json`` (it evaluates every seed found).

About 45 minutes on 2 cores (prior 3 min, then the two generators one after the other, about 20
minutes each: 17 and 23 measured side by side; evaluation under a minute), and 18 minutes for each pair of ``seed`` runs side by side; resumes
from the files in ``--dir``. Nothing is shipped. Measured 2026-12-17 (``assets/results/probe_prior_fold.json``):
the folded prior keeps 112 of the bank's 131 forward bends through encode -> decode (the shipped one 53),
with the same mocap error (0.022 m). The wordless generator trained on it shows the concept for 121 of the
160 texts against the shipped 127: it now bends forward for 2 of the 6 bend texts (0 before) but loses
arms-forward and hands-on-head texts (5 -> 2, 4 -> 1). The Text-mode one goes the other way, 114 -> 121 (one of
its 6 toe-touch texts touches the toes, which no shipped generator's pose does). One seed of each, moves of 6-7 texts in opposite
directions. So two more training seeds of the wordless generator on each prior (``seed``): on the shipped
prior 127 / 116 / 124 at seeds 0 / 1 / 2, on the folded one 121 / 125 / 121, the same mean (122.3) both
ways. The fold shows no gain (three seeds cannot show one of a few texts); the seed alone moved the count
by 11 texts across three seeds, and the shipped generator (seed 0, the one the dev-file choices were made
with) is the best of its three. The shipped chain was kept. The Text-mode generator bends for 5 of the 6
bend texts through the shipped prior, so the prior is not the whole cause.
Pooling the shipped prior's three seeds (``ensemble``: each text's 8 proposals from every member, TPA's
objective picks among them all) does not add up either: 122 (seeds 0+1), 126 (0+2), 118 (1+2) and 121 (all
three), below the best member alone, with a mean pipeline score a little higher (0.706 for all three,
against the shipped 0.699 and Matching's 0.705): TPA picks higher-scoring poses that the judge does not
count more often.
The generators in ``--dir`` were trained by ``train text2pose --config lite`` (and ``--mode text``) with
the folded prior in place of the shipped one, the same ``train_text2pose`` call as ``train()`` here.
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite.eval.heldout import judge, load_suite  # noqa: E402
from oohmg_lite.eval.methods import TEXT_MODE_WEIGHTS  # noqa: E402
from oohmg_lite.eval.retrieval import shown_concepts  # noqa: E402
from oohmg_lite.prior import PriorConfig, load_prior, train_prior  # noqa: E402
from oohmg_lite.skeleton import body_pose, full_pose  # noqa: E402
from oohmg_lite.teacher import load_bank, load_teacher  # noqa: E402
from oohmg_lite.text2pose import Text2PoseConfig, load_text2pose, train_text2pose  # noqa: E402
from oohmg_lite.tpa import load_tpa  # noqa: E402

SUITES = {"dev": "texts/paraphrases.jsonl", "heldout": "texts/paraphrases_heldout.jsonl"}
MODES = {"random": "wordless", "text": "text"}


def train(where: Path) -> None:
    """The folded prior, then both generators on it (lite presets, the shipped TPA), unless already there."""
    where.mkdir(parents=True, exist_ok=True)
    if not (where / "prior.pt").exists():
        train_prior(dataclasses.replace(PriorConfig.lite(), fold_root=True), out=where / "prior.pt",
                    ckpt_path=where / "prior.ckpt", progress=False)
    for mode in MODES:
        if not (where / f"t2p_{mode}.pt").exists():
            train_text2pose(Text2PoseConfig.lite_without_pull(), mode=mode, prior=load_prior(where / "prior.pt"), out=where / f"t2p_{mode}.pt",
                            register=False, ckpt_path=where / f"t2p_{mode}.ckpt", progress=False, evaluate=False)


@torch.no_grad()
def prior_row(prior, bank_poses, shown) -> dict:
    back = full_pose(prior.decode_axis_angle(prior.encode(body_pose(bank_poses)).mean).float())
    kept = collections.Counter()
    total = collections.Counter()
    for before, after in zip(shown, shown_concepts(back)):
        for c in before:
            total[c] += 1
            kept[c] += c in after
    from oohmg_lite import data
    mocap = data.mocap_poses()
    mocap = torch.as_tensor(mocap[:: max(1, len(mocap) // 2000)], dtype=torch.float32)
    return {"kept": {c: [kept[c], total[c]] for c in sorted(total)},
            "kept_all": round(sum(kept.values()) / sum(total.values()), 4),
            "mocap_recon_m": round(float(prior.reconstruction_error(body_pose(mocap)).mean()), 4)}


@torch.no_grad()
def suite_row(teacher, tpa, generator) -> dict:
    rec, hits_by_concept = {}, collections.Counter()
    for name, path in SUITES.items():
        texts, concepts = load_suite((path,))
        poses = generator.generate(texts)
        tf = F.normalize(teacher.encode_text(texts).float(), dim=-1)
        pipe = F.normalize(teacher.original_pipeline(poses).float(), dim=-1)
        by_tpa = F.normalize(tpa.encode_pose(poses).float(), dim=-1)
        j = judge(poses, concepts)
        for c, s in zip(concepts, shown_concepts(poses)):
            hits_by_concept[c] += c in s
        rec[name] = {"hits": j["hits"], "n": j["n"], "swaps": j["lr_swaps"],
                     "pipeline_score": round(float((pipe * tf).sum(-1).mean()), 4),
                     "tpa_score": round(float((by_tpa * tf).sum(-1).mean()), 4),
                     "tpa_pipeline_cos": round(float((by_tpa * pipe).sum(-1).mean()), 4)}
    rec["hits"] = sum(rec[s]["hits"] for s in SUITES)
    rec["hits_by_concept"] = dict(sorted(hits_by_concept.items()))
    return rec


def evaluate(where: Path) -> dict:
    teacher, tpa, bank = load_teacher("mini"), load_tpa(), load_bank()
    shown = shown_concepts(bank.poses)
    priors = {"shipped": load_prior(), "folded": load_prior(where / "prior.pt")}
    out = {"prior": {k: prior_row(p, bank.poses, shown) for k, p in priors.items()}}
    gens = {"wordless, shipped": load_text2pose(), "text, shipped": load_text2pose(TEXT_MODE_WEIGHTS)}
    for mode, name in MODES.items():
        gens[f"{name}, folded prior"] = load_text2pose(str(where / f"t2p_{mode}.pt"), prior=priors["folded"])
    # The bend texts: TPA's scores of Matching's pose (the bank's bend) and of the shipped generator's pose.
    texts, concepts = load_suite(tuple(SUITES.values()))
    bend = [t for t, c in zip(texts, concepts) if c == "bend forward"]
    with torch.no_grad():
        tf = F.normalize(teacher.encode_text(bend).float(), dim=-1)
        from oohmg_lite.eval.baselines import Matching
        score = lambda poses: [round(float(x), 3) for x in (F.normalize(tpa.encode_pose(poses).float(), dim=-1) * tf).sum(-1)]  # noqa: E731
        out["bend_texts_tpa_score"] = {"texts": bend, "matching": score(Matching().generate(bend)),
                                       "wordless, shipped": score(load_text2pose().generate(bend))}
    out["suite"] = {}
    for name, g in gens.items():
        out["suite"][name] = suite_row(teacher, tpa, g)
        print(name, json.dumps({k: v for k, v in out["suite"][name].items() if k != "hits_by_concept"}), flush=True)
    for name in MODES.values():
        a, b = out["suite"][f"{name}, shipped"]["hits_by_concept"], out["suite"][f"{name}, folded prior"]["hits_by_concept"]
        out["suite"][f"{name}: concepts that moved (shipped -> folded)"] = {c: [a[c], b[c]] for c in a if a[c] != b[c]}
    return out


def seed_file(where: Path, seed: int, prior: str) -> Path:
    return where / f"seed{seed}" / f"t2p_random_{prior}.pt"


def train_seed(where: Path, seed: int, prior: str) -> None:
    """The wordless generator at another training seed, on the shipped or the folded prior."""
    out = seed_file(where, seed, prior)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not out.exists():
        config = dataclasses.replace(Text2PoseConfig.lite_without_pull(), seed=seed)
        train_text2pose(config, prior=load_prior(None if prior == "shipped" else where / "prior.pt"), out=out,
                        register=False, ckpt_path=out.with_suffix(".ckpt"), progress=False, evaluate=False)


def seed_rows(where: Path) -> dict:
    """Hits of every wordless generator in ``where/seed*/`` (other training seeds), by prior."""
    teacher, tpa, rows = load_teacher("mini"), load_tpa(), {}
    for f in sorted(where.glob("seed*/t2p_random_*.pt")):
        prior = f.stem.rsplit("_", 1)[1]
        g = load_text2pose(str(f), prior=load_prior(None if prior == "shipped" else where / "prior.pt"))
        r = suite_row(teacher, tpa, g)
        rows[f"{f.parent.name}, {prior} prior"] = {k: v for k, v in r.items() if k != "hits_by_concept"}
        print(f, json.dumps(rows[f"{f.parent.name}, {prior} prior"]), flush=True)
    return rows


@torch.no_grad()
def ensemble_rows(where: Path) -> dict:
    """The wordless generators of the shipped prior at seeds 0 (shipped), 1 and 2 pooled: each text's 8
    proposals from every member, TPA's objective picks among all of them (``proposal_objective``)."""
    from itertools import combinations
    from oohmg_lite.skeleton import full_pose
    from oohmg_lite.text2pose import proposal_objective
    teacher = load_teacher("mini")
    gens = {0: load_text2pose()} | {s: load_text2pose(str(seed_file(where, s, "shipped"))) for s in (1, 2)
                                    if seed_file(where, s, "shipped").exists()}
    rows = {}
    for k in range(1, len(gens) + 1):
        for members in combinations(sorted(gens), k):
            rec = {}
            for name, path in SUITES.items():
                texts, concepts = load_suite((path,))
                zs, objs = [], []
                for m in members:
                    g = gens[m].eval()
                    f = g.features(texts)
                    z = g(f)
                    zs.append(z)
                    objs.append(proposal_objective(z, f, g.prior, g.tpa, g.config.lambda_l2)[0])
                z, obj = torch.cat(zs, 1), torch.cat(objs, 1)
                prior = gens[members[0]].prior
                poses = full_pose(prior.decode_axis_angle(z[torch.arange(len(z)), obj.argmax(1)]).float())
                tf = F.normalize(teacher.encode_text(texts).float(), dim=-1)
                pipe = F.normalize(teacher.original_pipeline(poses).float(), dim=-1)
                j = judge(poses, concepts)
                rec[name] = {"hits": j["hits"], "n": j["n"], "swaps": j["lr_swaps"],
                             "pipeline_score": round(float((pipe * tf).sum(-1).mean()), 4)}
            rec["hits"] = sum(rec[s]["hits"] for s in SUITES)
            rows["seeds " + "+".join(map(str, members))] = rec
            print("ensemble", members, json.dumps(rec), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", nargs="?", default="all", choices=("all", "seed", "ensemble"),
                    help="all: train what is missing and evaluate; seed: train one wordless generator at --seed; "
                         "ensemble: pool the shipped prior's seeds' proposals")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--prior", choices=("shipped", "folded"), default="shipped")
    ap.add_argument("--dir", default="runs/probe_fold", help="where the folded prior and generators go (resumes)")
    ap.add_argument("--json", help="write the measurements here")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    if a.what == "seed":                  # only what this seed needs: the folded prior, if asked for
        if a.prior == "folded" and not (Path(a.dir) / "prior.pt").exists():
            raise SystemExit(f"error: no folded prior in {a.dir}: run the script without 'seed' first")
        train_seed(Path(a.dir), a.seed, a.prior)
        return
    if a.what == "ensemble":             # with --json: only the file's seed_ensembles block is (re)written
        rows = ensemble_rows(Path(a.dir))
        if a.json:
            from oohmg_lite.assets import atomic_write
            out = json.loads(Path(a.json).read_text()) if Path(a.json).exists() else {}
            out["seed_ensembles"] = rows
            atomic_write(a.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=1) + "\n"))
        return
    train(Path(a.dir))
    out = evaluate(Path(a.dir))
    out["other_seeds"] = seed_rows(Path(a.dir))
    out["seed_ensembles"] = ensemble_rows(Path(a.dir))
    if a.json:
        from oohmg_lite.assets import atomic_write
        atomic_write(a.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=1) + "\n"))


if __name__ == "__main__":
    main()
