"""Wordless distillation of Matching into the generator (issue 9, section 3): does it close the gap?

Matching answers a text with the bank pose whose original-pipeline feature is nearest. That rule is defined
for *any* direction of the feature sphere, noise included: it cuts the sphere into one cone per bank pose.
So the generator can be taught it without a word of text: for each noise feature of the wordless batch,
the bank pose Matching would return for it (by the bank's pipeline features) is a target, and the latent the
prior's encoder gives that pose pulls one of the generator's proposals (``--head min``: the nearest of the
8; ``--head winner``: the one TPA's objective chose). The loss is the shipped one (L_TPA on the winners,
the latent penalty, relaxed winner-takes-all) plus ``beta`` times that pull (mean squared latent
distance). A real text then lies in the cone of its own Matching pose, among noise that taught that pose.

    python scripts/probe_retrieval_distil.py train --beta 1 --head min --seed 0   # ~20 min on one core
    python scripts/probe_retrieval_distil.py eval [--json FILE]                   # every *_seed*.pt in --dir
    python scripts/probe_retrieval_distil.py targets --json FILE    # what the pull's target decodes to
    python scripts/probe_retrieval_distil.py train-fitted --beta 3 --dir runs/pull  # pull to fitted latents

The kit now ships this pull (``Text2PoseConfig.matching_pull``, computed on the winners of the one forward pass
``t2p_loss`` makes; this probe ran a second one). Its weight was chosen on the dev file among the lite preset's
runs at 0 (the previous shipped generator), 1 and 3, kept in ``runs/pull/`` as ``pullW_seed0.pt``
(``train text2pose --config lite --set matching_pull=W --out runs/pull/pullW_seed0.pt``; a second seed of the
chosen weight: ``--set seed=1 --out runs/pull/pull3_seed1.pt``) and measured with
``eval --dir runs/pull --json assets/results/matching_pull_lite.json``. Pulling towards latents fitted to the
bank poses' joints (``train-fitted``; their decodings are 1.8 cm from the bank poses, the encoder mean's 7.3)
gave 133 of 160 and a pipeline score of 0.679, below the shipped 140 and 0.683.

Weights go to ``runs/probe_retrieval/`` (resumable checkpoints); nothing is shipped. ``eval`` measures each
generator's own answer (``refine_steps=0``): the pull alone, without the 5 steps of TPA the shipped generator now
takes from it (``scripts/probe_refinement.py``), so that runs trained with the lite preset since then compare with
the recorded ones.

Measured 2026-12-17 (``assets/results/probe_retrieval_distil.json``; lite preset, one thread, beside other
work: ``--head min`` about 24 minutes, ``--head winner`` about 32, for it runs TPA's objective twice a step):
at seed 0, ``winner`` shows the concept for 132 of the 160 paraphrases (the shipped generator 127, Matching
137), bending forward for all 6 bend texts where the shipped one bends for none; ``min`` 129. Against
Matching, text by text, ``winner`` is 5 texts behind (95 % interval -8.1 to +1.9 points; McNemar p = 0.36)
with a pipeline score of 0.702 (Matching 0.705). At seed 1, ``winner`` gives 132 again (5 of the 6 bend texts
bent; pipeline score 0.699), where the shipped preset's three seeds gave 116-127.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite import train  # noqa: E402
from oohmg_lite.eval.heldout import judge, load_suite  # noqa: E402
from oohmg_lite.prior import load_prior  # noqa: E402
from oohmg_lite.skeleton import body_pose  # noqa: E402
from oohmg_lite.teacher import load_bank, load_teacher  # noqa: E402
from oohmg_lite.text2pose import (MatchingTargets, Text2PoseConfig, TextToPose, load_text2pose,  # noqa: E402
                                   noise_features, proposal_objective, t2p_loss)
from oohmg_lite.tpa import load_tpa  # noqa: E402

SUITES = {"dev": "texts/paraphrases.jsonl", "heldout": "texts/paraphrases_heldout.jsonl"}


def run_name(beta: float, head: str, seed: int) -> str:
    return f"beta{beta:g}_{head}_seed{seed}"


def train_run(where: Path, beta: float, head: str, seed: int, steps: int | None = None) -> Path:
    out = where / f"{run_name(beta, head, seed)}.pt"
    if out.exists():
        return out
    where.mkdir(parents=True, exist_ok=True)
    config = dataclasses.replace(Text2PoseConfig.lite_without_pull(), seed=seed)  # its own pull below
    if steps:  # a smoke run
        config = dataclasses.replace(config, epochs=1, iters_per_epoch=steps)
    tpa, prior, bank = load_tpa(), load_prior(), load_bank()
    tpa.eval().requires_grad_(False)
    prior.eval().requires_grad_(False)
    dim = tpa.dim
    matching = MatchingTargets(bank, prior, dim)    # the prior's code of Matching's bank pose, per feature

    def batch_fn(step, bs, g):
        return noise_features(bs, dim, g)

    def loss_fn(net, feats):
        loss, logs = t2p_loss(net, feats, prior, tpa, config)
        z = net(feats)                 # (B, K, L): a second forward pass (its own dropout), cheap beside TPA's
        zt = matching.for_features(feats)                            # Matching's answer for each noise feature
        d = ((z - zt[:, None]) ** 2).mean(-1)                        # (B, K)
        if head == "min":
            pull = d.min(1).values.mean()
        else:
            with torch.no_grad():
                win = proposal_objective(z, feats, prior, tpa, config.lambda_l2)[0].argmax(1)
            pull = d[torch.arange(len(d)), win].mean()
        return loss + beta * pull, {**logs, "pull": pull.detach()}

    with train.torch_threads(config.threads):
        torch.manual_seed(config.seed)
        model = TextToPose(dim, config, prior=prior, tpa=tpa)
        train.fit(model, batch_fn, loss_fn, steps=config.steps, lr=config.lr, batch_size=config.batch_size,
                  weight_decay=config.weight_decay, grad_clip=1.0, ckpt_path=out.with_suffix(".ckpt"),
                  config=config, progress=False, seed=config.seed, desc=run_name(beta, head, seed),
                  log_every=train.log_interval(config.steps))
    model.eval()
    train.save_weights(model, out, {**dataclasses.asdict(config), "dim": dim}, beta=beta, head=head)
    return out


def fit_latents(poses: torch.Tensor, prior, steps: int = 300) -> torch.Tensor:
    """Latents whose decodings match ``poses``' joints (Adam from the encoder's mean, ``steps`` steps)."""
    from oohmg_lite.skeleton import forward_kinematics, full_pose
    target = forward_kinematics(poses)
    with torch.no_grad():
        z = prior.encode(body_pose(poses)).mean
    z.requires_grad_(True)
    opt = torch.optim.Adam([z], lr=0.05)
    for _ in range(steps):
        loss = (forward_kinematics(full_pose(prior.decode_axis_angle(z))) - target).norm(dim=-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return z.detach()


def train_fitted(where: Path, weight: float, seed: int) -> Path:
    """The kit's pull (``t2p_loss``, weight ``weight``) towards latents fitted to the bank poses' joints instead
    of the encoder's mean (``pull_targets`` measures both); the lite preset otherwise."""
    out = where / f"fitted{weight:g}_seed{seed}.pt"
    if out.exists():
        return out
    where.mkdir(parents=True, exist_ok=True)
    config = dataclasses.replace(Text2PoseConfig.lite(), matching_pull=weight, seed=seed, refine_steps=0)  # the pull alone
    tpa, prior, bank = load_tpa(), load_prior(), load_bank()
    tpa.eval().requires_grad_(False)
    prior.eval().requires_grad_(False)
    matching = MatchingTargets(bank, prior, tpa.dim)
    cache = where / "fitted_codes.pt"
    with train.torch_threads(config.threads):
        if cache.exists():
            matching.codes = torch.load(cache, weights_only=True)
        else:
            matching.codes = torch.cat([fit_latents(bank.poses[i:i + 1000], prior) for i in range(0, len(bank), 1000)])
            torch.save(matching.codes, cache)
        torch.manual_seed(config.seed)
        model = TextToPose(tpa.dim, config, prior=prior, tpa=tpa)
        train.fit(model, lambda step, bs, g: noise_features(bs, tpa.dim, g),
                  lambda net, feats: t2p_loss(net, feats, prior, tpa, config, matching), steps=config.steps,
                  lr=config.lr, batch_size=config.batch_size, weight_decay=config.weight_decay, grad_clip=1.0,
                  ckpt_path=out.with_suffix(".ckpt"), config=config, progress=False, seed=config.seed,
                  desc=out.stem, log_every=train.log_interval(config.steps))
    model.eval()
    train.save_weights(model, out, {**dataclasses.asdict(config), "dim": tpa.dim}, targets="fitted")
    return out


@torch.no_grad()
def evaluate(where: Path) -> dict:
    """Hits, swaps and pyrender pipeline score on the dev / held-out files for the shipped generator and every
    run in ``where``, each also against Matching text by text (``heldout.paired`` on all 160 texts)."""
    from oohmg_lite.eval.baselines import Matching
    from oohmg_lite.eval.heldout import _judge, paired
    teacher, rows = load_teacher("mini"), {}
    gens = {"matching": Matching(teacher), "shipped": load_text2pose()}
    gens |= {f.stem: load_text2pose(str(f)) for f in sorted(where.glob("*_seed*.pt"))}
    ref = None
    for name, g in gens.items():
        rec, hits, scores = {}, [], []
        for suite, path in SUITES.items():
            texts, concepts = load_suite((path,))
            own = {} if name == "matching" else {"refine_steps": 0}   # each generator's own answer: the pull alone
            poses = g.generate(texts, **own)
            tf = F.normalize(teacher.encode_text(texts).float(), dim=-1)
            pipe = F.normalize(teacher.original_pipeline(poses).float(), dim=-1)
            j, per_text = _judge(poses, concepts)       # the verdicts and each text's hit
            hits += per_text
            scores.append((pipe * tf).sum(-1))
            rec[suite] = {"hits": j["hits"], "n": j["n"], "swaps": j["lr_swaps"],
                          "pipeline_score": round(float(scores[-1].mean()), 4),
                          "concepts_never_hit": j["concepts_never_hit"]}
        scores = torch.cat(scores)
        rec["hits"] = sum(hits)
        rec["pipeline_score"] = round(float(scores.mean()), 4)
        if ref is None:
            ref = (hits, scores)
        else:
            rec["vs_matching"] = paired(ref[0], hits, ref[1], scores)
        rows[name] = rec
        print(name, json.dumps({k: v for k, v in rec.items() if k not in ("dev", "heldout")}), flush=True)
    return rows


def pull_targets(fit_steps: int = 300) -> dict:
    """What the pull's target decodes to, on the 160 texts: Matching's bank pose, the prior's decoding of the
    encoder's mean for it (the pull's target), and of a latent fitted to its joints (Adam, ``fit_steps``)."""
    from oohmg_lite.eval.baselines import Matching
    from oohmg_lite.skeleton import forward_kinematics, full_pose
    teacher, prior = load_teacher("mini"), load_prior()
    texts, concepts = load_suite(tuple(SUITES.values()))
    poses = Matching(teacher).generate(texts)
    tf = F.normalize(teacher.encode_text(texts).float(), dim=-1)
    target = forward_kinematics(poses)
    with torch.no_grad():
        z0 = prior.encode(body_pose(poses)).mean
    z = fit_latents(poses, prior, fit_steps)
    out = {}
    with torch.no_grad():
        for name, p, zz in (("matching", poses, None), ("encoder mean (the pull's target)", None, z0),
                            (f"latent fitted to the joints ({fit_steps} Adam steps)", None, z.detach())):
            p = p if zz is None else full_pose(prior.decode_axis_angle(zz).float())
            pipe = F.normalize(teacher.original_pipeline(p).float(), dim=-1)
            out[name] = {"hits": judge(p, concepts)["hits"], "n": len(texts),
                         "pipeline_score": round(float((pipe * tf).sum(-1).mean()), 4),
                         "joint_error_m": round(float((forward_kinematics(p) - target).norm(dim=-1).mean()), 4),
                         "mean_z2": None if zz is None else round(float((zz ** 2).mean()), 3)}
            print(name, json.dumps(out[name]), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("train", "train-fitted", "eval", "targets"))
    ap.add_argument("--beta", type=float, default=1.0)
    ap.add_argument("--head", choices=("min", "winner"), default="min")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dir", default="runs/probe_retrieval")
    ap.add_argument("--json", help="eval: write the measurements here")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, help="train: a short smoke run of this many steps")
    a = ap.parse_args()
    if a.what == "train":
        print(train_run(Path(a.dir), a.beta, a.head, a.seed, a.steps))
        return
    if a.what == "train-fitted":  # --beta: the pull's weight
        print(train_fitted(Path(a.dir), a.beta, a.seed))
        return
    torch.set_num_threads(a.threads)
    if a.what == "targets":  # a block of its own in --json
        old = json.loads(Path(a.json).read_text()) if a.json and Path(a.json).exists() else {}
        out = {**old, "pull_targets": pull_targets()}
    else:
        out = evaluate(Path(a.dir))
        old = json.loads(Path(a.json).read_text()) if a.json and Path(a.json).exists() else {}
        if "pull_targets" in old:  # made by `targets`: kept
            out["pull_targets"] = old["pull_targets"]
    if a.json:
        from oohmg_lite.assets import atomic_write
        atomic_write(a.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=1) + "\n"))


if __name__ == "__main__":
    main()
