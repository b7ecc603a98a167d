"""Would LAFITE's language-free pseudo-text features teach the wordless generator more than noise (issue 9)?

The paper's noise features (``text2pose.noise_features``) never come near a real text's feature: over 4096
draws, each of the 160 paraphrases' nearest one is at cosine 0.22 on average, where the TPA feature of the
best prior pose is at 0.68. LAFITE (Zhou et al., CVPR 2022) trains text-to-image models without text on
*pseudo-text* features, an image feature plus noise. Here: half of each batch stays the paper's noise, half is
``normalize(u + xi * e)`` with ``u`` the unit TPA feature of a pose, ``e`` a random unit vector and ``xi`` in
U[0.7, 1.3] (cosine 0.6-0.8 to ``u``, about where texts sit from their poses); still no text. The poses come
from the prior (z ~ N(0, I)) or half from the teacher's bank. Lite preset otherwise; the generator is
evaluated like ``probe_prior_fold.py``'s (dev 56 / held-out 104 paraphrases).

    python scripts/probe_pseudo_text.py prior [--dir runs/probe_pseudo/prior]
    python scripts/probe_pseudo_text.py bank+prior [--dir runs/probe_pseudo/bank_prior]

About 25 minutes each on one core (two side by side on 2 cores); resumes. Measured 2026-12-17: prior poses
43 / 78 (121 of 160), bank and prior poses 42 / 82 (124), against the shipped generator's 45 / 82 (127);
pipeline scores 0.670 / 0.687 and 0.696 / 0.689 against 0.695 / 0.701. Not shipped.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import oohmg_lite.text2pose as t2p  # noqa: E402
from oohmg_lite.prior import load_prior  # noqa: E402
from oohmg_lite.teacher import load_bank, load_teacher  # noqa: E402
from oohmg_lite.tpa import load_tpa  # noqa: E402
from probe_prior_fold import suite_row  # noqa: E402


def pseudo_text_features(tpa, prior, bank_poses, xi=(0.7, 1.3)):
    """``features(n, dim, generator)``: LAFITE-style pseudo-text features of prior (and bank) poses."""
    @torch.no_grad()
    def features(n, dim, g):
        n_bank = 0 if bank_poses is None else n // 2
        poses = [prior.decode_matrot(torch.randn(n - n_bank, prior.config.latent_dim, generator=g))]
        if n_bank:
            poses.append(bank_poses[torch.randint(len(bank_poses), (n_bank,), generator=g)])
        u = F.normalize(torch.cat([tpa.encode_pose(p) for p in poses]).float(), dim=-1)
        e = F.normalize(torch.randn(n, dim, generator=g), dim=-1)
        scale = xi[0] + (xi[1] - xi[0]) * torch.rand(n, 1, generator=g)
        return F.normalize(u + scale * e, dim=-1)
    return features


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("poses", choices=("prior", "bank+prior"))
    ap.add_argument("--dir")
    a = ap.parse_args()
    where = Path(a.dir or f"runs/probe_pseudo/{a.poses.replace('+', '_')}")
    where.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    tpa, prior = load_tpa(), load_prior()
    pseudo = pseudo_text_features(tpa, prior, load_bank().poses if a.poses == "bank+prior" else None)
    paper_noise = t2p.noise_features

    def mixed(n, dim, generator=None, return_raw=False):   # half the paper's noise, half pseudo-text
        k = n // 2
        f = torch.cat([paper_noise(n - k, dim, generator), pseudo(k, dim, generator)])
        return f[torch.randperm(n, generator=generator)]

    if not (where / "t2p.pt").exists():
        t2p.noise_features = mixed          # what train_text2pose's batches draw ("random" mode)
        try:
            t2p.train_text2pose(t2p.Text2PoseConfig.lite_without_pull(), out=where / "t2p.pt", register=False, ckpt_path=where / "t2p.ckpt",
                                progress=False, evaluate=False, tpa=tpa, prior=prior)
        finally:
            t2p.noise_features = paper_noise
    from oohmg_lite.eval.heldout import FILES, load_suite
    with torch.no_grad():                   # how near the paper's noise comes to real texts, and prior poses
        tf = F.normalize(tpa.encode_text(load_suite(FILES)[0]).float(), dim=-1)
        noise = paper_noise(4096, tpa.dim, torch.Generator().manual_seed(0))
        poses = F.normalize(tpa.encode_pose(prior.decode_matrot(torch.randn(4096, prior.config.latent_dim))).float(), dim=-1)
        print(json.dumps({"nearest_noise_cos": round(float((tf @ noise.T).max(1).values.mean()), 3),
                          "best_prior_pose_cos": round(float((tf @ poses.T).max(1).values.mean()), 3)}))
    row = suite_row(load_teacher("mini"), tpa, t2p.load_text2pose(str(where / "t2p.pt")))
    print(json.dumps(row))


if __name__ == "__main__":
    main()
