"""Probe for issue 9 section 2: is TPA fooled by the generator's poses, and does distilling it on them help?

TPA distilled (lite sizes, 12,000 steps) on the bank plus ~42k new poses whose features come from the torch
renderer's pipeline (render_torch.py): prior samples, perturbed bank poses, jittered concept poses, and the
shipped generators' own outputs for noise features and for caption features; then the wordless generator
retrained on that TPA. Judged on the held-out paraphrase suite (heldout.py: 160 texts, geometric check),
against the shipped TPA and generator, with pyrender's pipeline as the reference. Nothing here is shipped.

    python scripts/probe_tpa_on_generated.py data    # ~7 min at 1 thread (torch pipeline, ~100 poses/s)
    python scripts/probe_tpa_on_generated.py tpa     # ~6.5 min
    python scripts/probe_tpa_on_generated.py t2p     # ~5 min
    python scripts/probe_tpa_on_generated.py eval    # ~1 min; writes runs/probe_tpa/eval.json
Every stage resumes (cached features, train.fit checkpoints)."""
import json, sys, time
from pathlib import Path
import numpy as np, torch, torch.nn.functional as F
torch.set_num_threads(1)
from oohmg_lite import tpa as TP, text2pose as T2P, train
from oohmg_lite.eval import retrieval as R
from oohmg_lite.teacher import load_teacher, load_bank
from oohmg_lite.prior import load_prior
from oohmg_lite.pose_sampling import concept_poses
from oohmg_lite.text2pose import full_pose
OUT = Path("runs/probe_tpa"); OUT.mkdir(parents=True, exist_ok=True); stage = sys.argv[1]
teacher, bank, prior = load_teacher("mini"), load_bank(), load_prior()
g = torch.Generator().manual_seed(123)
def log(*a): print(time.strftime("%H:%M:%S"), *a, flush=True)

if stage == "data":
    G = T2P.load_text2pose()                     # shipped wordless
    Gt = T2P.load_text2pose("assets/text2pose/t2p_text_lite.pt")
    parts = {}
    z = torch.randn(10000, prior.config.latent_dim, generator=g)
    with torch.no_grad(): parts["prior"] = full_pose(prior.decode_axis_angle(z).float())
    base = bank.poses[torch.randint(len(bank), (10000,), generator=g)].clone()
    base[:, 1:22] += 0.25 * torch.randn(10000, 21, 3, generator=g); parts["perturbed"] = base
    cp, _ = concept_poses(150, rng=7); cp[:, 0] = 0; parts["concept"] = cp.float()
    parts["gen_noise"] = G.generate(T2P.noise_features(12000, G.dim, torch.Generator().manual_seed(5)))
    texts = T2P.caption_texts(bank.poses[torch.randperm(len(bank), generator=g)[:1500]], 2, seed=99)
    feats = F.normalize(teacher.encode_text(texts), dim=-1)
    parts["gen_caption"] = torch.cat([G.generate(feats), Gt.generate(feats)])
    for k, v in parts.items():
        f = OUT / f"feat_{k}.pt"
        if f.exists(): continue
        t0 = time.time(); log("render", k, len(v))
        out = teacher.original_pipeline(v, renderer="torch")
        torch.save({"poses": v, "feats": out}, f); log(k, "done", round(len(v) / (time.time() - t0), 1), "poses/s")

if stage == "tpa":
    data = {k: torch.load(OUT / f"feat_{k}.pt") for k in ["prior", "perturbed", "concept", "gen_noise", "gen_caption"]}
    b_train, b_val = TP._split(len(bank), 0.05, 0)
    poses = torch.cat([bank.poses[b_train]] + [d["poses"] for d in data.values()])
    feats = F.normalize(torch.cat([bank.features[b_train].float()] + [d["feats"].float() for d in data.values()]), dim=-1)
    d6 = TP.as_body_6d(poses); log("train on", len(d6))
    cfg = TP.TPAConfig.lite(); steps = int(sys.argv[2]) if len(sys.argv) > 2 else 12000
    torch.manual_seed(0); model = TP.TPA(bank.features.shape[1], cfg, teacher=teacher)
    def batch_fn(step, bs, gg):
        i = torch.randint(len(d6), (bs,), generator=gg); return d6[i], feats[i]
    def loss_fn(net, b):
        pred = net(b[0]); return TP.distill_loss(pred, b[1]), {}
    t0 = time.time()
    train.fit(model, batch_fn, loss_fn, steps=steps, lr=cfg.lr, batch_size=cfg.batch_size, weight_decay=cfg.weight_decay,
              grad_clip=1.0, ckpt_path=OUT / "tpa.ckpt", config=cfg, progress=False, seed=0, log_every=500)
    log("tpa train s", round(time.time() - t0))
    model.eval(); torch.save(model.state_dict(), OUT / "tpa_new.pt")

def load_new_tpa():
    m = TP.TPA(bank.features.shape[1], TP.TPAConfig.lite(), teacher=teacher)
    m.load_state_dict(torch.load(OUT / "tpa_new.pt", weights_only=True)); return m.eval().requires_grad_(False)

if stage == "t2p":
    tpa = load_new_tpa(); t0 = time.time()
    G = T2P.train_text2pose(T2P.Text2PoseConfig.lite_without_pull(), tpa=tpa, prior=prior, progress=False, register=False, evaluate=False,
                            ckpt_path=OUT / "t2p.ckpt")
    torch.save(G.state_dict(), OUT / "t2p_new.pt"); log("t2p train s", round(time.time() - t0))

if stage == "eval":
    from oohmg_lite.eval.heldout import load_suite, judge, wilson
    texts, want = load_suite()
    tf = F.normalize(teacher.encode_text(texts), dim=-1)
    old_tpa = TP.load_tpa(); new_tpa = load_new_tpa() if (OUT / "tpa_new.pt").exists() else None
    G_old = T2P.load_text2pose()
    gens = {"wordless_shipped": G_old}
    if (OUT / "t2p_new.pt").exists():
        G_new = T2P.TextToPose(G_old.dim, G_old.config, prior=prior, tpa=new_tpa)
        G_new.load_state_dict(torch.load(OUT / "t2p_new.pt", weights_only=True)); G_new.eval()
        gens["wordless_newtpa"] = G_new
    res = {"n_texts": len(texts)}
    # Matching: the teacher's retrieval
    hits = [h for f in ("texts/paraphrases.jsonl", "texts/paraphrases_heldout.jsonl") for h in R.paraphrase_accuracy(teacher, bank, f)]
    k = sum(h["hit"] for h in hits)
    res["matching"] = {"hits": k, "accuracy": round(k / len(hits), 3), "ci95": [round(x, 3) for x in wilson(k, len(hits))],
                       "pipeline_score": round(float(np.mean([h["score"] for h in hits])), 4)}
    Gt = T2P.load_text2pose("assets/text2pose/t2p_text_lite.pt")
    gens["text_shipped"] = Gt
    # chance: a random prior pose per text
    zc = torch.randn(len(texts), prior.config.latent_dim, generator=torch.Generator().manual_seed(11))
    with torch.no_grad(): rnd = full_pose(prior.decode_axis_angle(zc).float())
    res["chance_random_prior_pose"] = judge(rnd, want)
    for name, G in gens.items():
        poses = G.generate(tf)
        pf = F.normalize(teacher.original_pipeline(poses).float(), dim=-1)  # pyrender: the reference
        out = {**judge(poses, want), "pipeline_score": round(float((pf * tf).sum(-1).mean()), 4)}
        for tn, tp in {"old_tpa": old_tpa, "new_tpa": new_tpa}.items():
            if tp is None: continue
            pr = F.normalize(tp.encode_pose(poses).float(), dim=-1)
            out[f"cos_{tn}_vs_pipeline"] = round(float((pr * pf).sum(-1).mean()), 4)
            out[f"score_by_{tn}"] = round(float((pr * tf).sum(-1).mean()), 4)
        res[name] = out
    # bank poses held out
    _, b_val = TP._split(len(bank), 0.05, 0)
    bf = F.normalize(bank.features[b_val].float(), dim=-1)
    for tn, tp in {"old_tpa": old_tpa, "new_tpa": new_tpa}.items():
        if tp is None: continue
        res[f"bank_val_cos_{tn}"] = round(float((F.normalize(tp.encode_pose(bank.poses[b_val]).float(), dim=-1) * bf).sum(-1).mean()), 4)
    print(json.dumps(res, indent=1)); (OUT / "eval.json").write_text(json.dumps(res, indent=1))
