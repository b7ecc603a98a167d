"""The text-to-pose generator and its *wordless* training (paper Sec. 3.2; supplementary Sec. 1, 2.3-2.5).

Supplementary Sec. 1: "The architecture of our text-to-pose generator is the ResNet-based network. It
takes the text features extracted by TPA/CLIP text encoder and predicts the latent pose of the VPoser
which is decoded by the VPoser decoder to obtain the 6D-rotation pose representation. During training,
the 6D-rotation representation is fed to the TPA pose encoder for the pose feature."

    text feature f (N, D), unit  --TextToPose-->  z (N, 32)  --prior.decode-->  (N, 21, 6)
        --TPA.encode_pose-->  pose feature (N, D)  --tpa_loss against f

Only the generator trains; the prior decoder and TPA are frozen (gradients pass *through* them to z).

**Wordless training.** The generator never needs a text: in the feature space the teacher shares between
texts and images, a random unit vector is a "text" too, and TPA says which pose matches it. The noise
features (``noise_features``, the paper's Eq. 5): "randomly sampled either from Normal distribution
N(0, 1) or from Uniform distribution U[-1, 1]. The proportions [...] are 50% and 50%. In addition, a
random bias sampled from U[-1, 1] is added to each of the noise features." -- then L2-normalised.
The fragment draws one bias scalar per sample and *subtracts* it; U[-1, 1] is symmetric, so adding and
subtracting give the same distribution (the kit subtracts, as the fragment, and says so here).

**Losses.** ``tpa_loss`` is the fragment's L_TPA, a symmetric InfoNCE at temperature 0.05 over the
batch's (pose feature, text feature) pairs; ``score_loss`` maximises the TPA score (cosine) directly,
the "Score" variant of the supplementary's Table 2 (less stable while TPA is unconverged, Sec. 2.5).
Both add ``lambda_l2 * mean(z**2)``, which keeps z where the prior has seen poses: the paper picks 0.1
(Table 1, the balance of CLIP score against In-distrib.); the fragment uses 0.15.

**Proposals** (``Text2PoseConfig.heads``; the kit's deviation, 1 in the ``paper()`` preset): TPA's score of
a decoded pose has several peaks for one text, and one network trained by gradient descent -- like
VPoserOptimize from z = 0 -- climbs the one nearest the prior's mean pose (a knee bend for "kneeling").
With K heads the network proposes K latents per feature and the answer is the proposal with the best
``proposal_objective`` (TPA's cosine minus the latent penalty); training moves each feature's winner, and
the others by ``wta_epsilon`` (multiple-choice learning). Still wordless: noise in, one forward pass and
K TPA evaluations out. Measured in the README ("Several proposals") and notebook 03, section 9.

**The Matching pull** (``Text2PoseConfig.matching_pull``; the kit's second deviation, 0 in ``paper()``): the
baseline Matching answers a feature with the bank pose whose original-pipeline feature is nearest, a rule
defined for noise too. ``t2p_loss`` pulls each feature's winning latent towards the prior's code of that pose
(``MatchingTargets``), so the generator learns the real pipeline's peaks that the bank holds, where L_TPA
alone climbs TPA's, which is fooled off the bank. Still wordless; measured in the README ("The Matching pull")
and notebook 03, section 10.

**Five steps of TPA from the answer** (``Text2PoseConfig.refine_steps``; the kit's third deviation, 0 in
``paper()``): at run time the answer's latent climbs ``proposal_objective`` for a few Adam steps
(``TextToPose.refine``), VPoserOptimize started at the generator's answer, as the supplementary's Sec. 2.8
suggests ("ours may provide a better initial solution to speed up the optimization"). Training is unchanged.
It lifts the real pipeline's score of the answer above Matching's for a few of the geometric judge's hits;
measured in the README ("Five steps of TPA") and notebook 03, section 11.

**Modes** (``train_text2pose(mode=...)``, the paper's Tab. 4 rows): ``"random"`` -- wordless noise
features (the default, "Ours(Random+L_TPA)"); ``"text"`` -- features of real texts (here: automatic
captions of bank poses); ``"random+text"`` -- half of each batch of each.
"""
from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .assets import REPO_ROOT, atomic_save
from .errors import OohmgError
from . import train
from .nets import ResNetMLP
from .skeleton import body_pose, full_pose

T2P_ASSET = "text2pose/t2p_wordless_lite.pt"
MADE_BY = "python -m oohmg_lite train text2pose --config lite"
LICENCE = "MIT (kit)"
CACHE_DIR = REPO_ROOT / "cache" / "text2pose"
TEXT_CAPTION_SEED_OFFSET = 500  # the text modes' captions: seeds apart from the teacher's (captions.caption_seeds)
MODES = ("random", "text", "random+text")
LOSSES = ("tpa", "score")

# One everyday phrasing per concept of ``captions.CONCEPTS``, none of them a caption template's wording:
# what the report's concept accuracy and the tests ask the generator for.
CONCEPT_PROMPTS = {
    "arms up": "a person with both arms raised above the head",
    "left arm up": "someone raising the left hand high",
    "right arm up": "someone raising the right hand high",
    "arms out": "arms stretched out sideways like a T",
    "arms forward": "reaching forward with both arms straight ahead",
    "hands on hips": "standing with hands on the hips",
    "hands on head": "both hands placed on top of the head",
    "arms crossed": "arms folded across the chest",
    "squat": "a person squatting down low",
    "kneel": "kneeling on the ground",
    "lunge": "doing a forward lunge",
    "stand on left leg": "balancing on the left leg",
    "stand on right leg": "balancing on the right leg",
    "left front kick": "kicking forward with the left leg",
    "right front kick": "kicking forward with the right leg",
    "bend forward": "bending forward at the waist",
    "touch toes": "bending down to touch the toes",
    "lean back": "leaning backwards",
    "lean left": "leaning to the left side",
    "lean right": "leaning to the right side",
    "stride": "walking, taking a step",
    "sit": "sitting on a chair",
    "neutral stand": "standing still with arms relaxed",
    "star": "a star jump with arms and legs spread",
    "left punch": "punching with the left fist",
    "right punch": "punching with the right fist",
}


def _is_step_count(n) -> bool:
    """A whole number >= 0 (``True`` is not a count): what ``refine_steps`` takes, in the config and per call."""
    return isinstance(n, int) and not isinstance(n, bool) and n >= 0


RUN_TIME_FIELDS = ("refine_steps", "refine_lr")  # settings of the answer, not of training: a resumed run may change them


@dataclass
class Text2PoseConfig:
    """Generator sizes, loss and optimisation. The field defaults are the ``paper()`` preset (the
    supplementary's settings); ``lite()`` lists what it changes; ``quick()`` is a smoke run."""
    # network (nets.ResNetMLP: text feature D -> latent)
    hidden: int = 1024
    blocks: int = 6
    dropout: float = 0.1
    latent_dim: int = 32
    # proposals per text (the kit's option, not the paper's: 1 is the paper's generator). With K > 1 the
    # network proposes K latents per feature, the one TPA scores best is the answer, and training moves
    # that winner (plus wta_epsilon of the others): multiple-choice learning (see ``t2p_loss``).
    heads: int = 1
    wta_epsilon: float = 0.05
    # the pull towards Matching's answer (the kit's option, not the paper's: 0 is the paper's loss). Each noise
    # feature's winning latent is also pulled, with this weight, towards the prior's code of the bank pose
    # Matching returns for that feature (see ``t2p_loss``): still no text, the teacher's retrieval taught.
    # Wordless training only: the "text" modes train without it (the paper's Tab. 4 rows), whatever is set.
    matching_pull: float = 0.0
    # a few steps of TPA from the answer (the kit's option, not the paper's: 0 is the paper's generator). At run
    # time the answer's latent climbs the objective that chose it (``proposal_objective``) for this many Adam
    # steps at ``refine_lr``: VPoserOptimize started from the generator's answer instead of the mean pose (see
    # ``TextToPose.refine``). Nothing in training changes; the file records it, and callers may override it.
    refine_steps: int = 0
    refine_lr: float = 0.05
    # what it learns from
    mode: str = "random"            # "random" (wordless) | "text" | "random+text"
    loss: str = "tpa"               # "tpa" (L_TPA, symmetric InfoNCE) | "score" (maximise the TPA score)
    temperature: float = 0.05
    lambda_l2: float = 0.1          # paper Table 1; the fragment uses 0.15
    captions_per_pose: int = 4      # "text" modes: captions of each bank pose (different seeds)
    # optimisation (train.fit: AdamW + CosineAnnealingLR over epochs x iters_per_epoch steps)
    epochs: int = 1000
    iters_per_epoch: int = 1000
    batch_size: int = 1024
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0
    threads: int = 2                # torch threads while training (0: leave as is); restored afterwards
    device: str = "cpu"             # "cpu", "cuda" or "auto"

    @property
    def steps(self) -> int:
        return self.epochs * self.iters_per_epoch

    @classmethod
    def paper(cls) -> "Text2PoseConfig":
        return cls()

    @classmethod
    def lite(cls) -> "Text2PoseConfig":
        """~20 minutes on a CPU core (measured 1167 s, 6000 steps, beside another training); 2.4 MB of weights.
        The kit's three deviations: 8 proposals per text (``heads``: 79 % on the held-out paraphrases against 54 %
        with the paper's one, for ~3x the training time; README, "Several proposals"), the Matching pull at
        weight 3 (``matching_pull``: 88 %, against 79 % without it and Matching's 86 %; README, "The Matching
        pull") and 5 steps of TPA from the answer (``refine_steps``: the real pipeline's score from 0.683 to
        0.716, above Matching's 0.705, for 140 -> 135 hits of 160; README, "Five steps of TPA")."""
        # One thread, as the shipped weights were trained (two were ~10x slower on a shared two-core machine).
        return cls(hidden=256, blocks=4, heads=8, matching_pull=3.0, refine_steps=5, epochs=6, iters_per_epoch=1000,
                   batch_size=256, threads=1)

    @classmethod
    def lite_without_pull(cls) -> "Text2PoseConfig":
        """``lite()`` with the paper's loss, L_TPA alone (``matching_pull`` 0), and the paper's answer, unrefined
        (``refine_steps`` 0): the preset of the generator shipped before the Matching pull, and of the experiments
        and probes that ran it."""
        return dataclasses.replace(cls.lite(), matching_pull=0.0, refine_steps=0)

    @classmethod
    def quick(cls) -> "Text2PoseConfig":
        """Seconds: tests and smoke runs."""
        return dataclasses.replace(cls.lite(), hidden=64, blocks=1, heads=1, epochs=1, iters_per_epoch=120,
                                   batch_size=64, lr=3e-3, threads=1)  # tiny matrices gain nothing from two

    def check(self) -> "Text2PoseConfig":
        if self.mode not in MODES:
            raise OohmgError(f"unknown text2pose mode {self.mode!r}: use one of {MODES}")
        if self.loss not in LOSSES:
            raise OohmgError(f"unknown text2pose loss {self.loss!r}: use one of {LOSSES}")
        if self.heads < 1 or not 0 <= self.wta_epsilon <= 1:
            raise OohmgError(f"heads must be >= 1 and wta_epsilon in [0, 1]; got {self.heads}, {self.wta_epsilon}")
        if not isinstance(self.matching_pull, (int, float)) or not 0 <= self.matching_pull < float("inf"):
            raise OohmgError(f"matching_pull must be a finite number >= 0; got {self.matching_pull}")
        if (not _is_step_count(self.refine_steps)
                or not isinstance(self.refine_lr, (int, float)) or not 0 < self.refine_lr < float("inf")):
            raise OohmgError(f"refine_steps must be a whole number >= 0 and refine_lr a finite number > 0; got "
                             f"{self.refine_steps!r}, {self.refine_lr!r}")
        if self.lambda_l2 < 0 or self.temperature <= 0:
            raise OohmgError(f"lambda_l2 must be >= 0 and temperature > 0; got {self.lambda_l2}, "
                             f"{self.temperature}")
        return self


# ----------------------------------------------------------------------------------------------------
# Wordless training data and the losses

def noise_features(n: int, dim: int, generator: torch.Generator | None = None, return_raw: bool = False):
    """The paper's Eq. 5: ``(n, dim)`` unit "text features" made of noise.

    Half the rows from N(0, 1), half from U[-1, 1] (rows shuffled, so any slice of the batch -- a DDP
    rank's -- holds both kinds), minus a per-row bias from U[-1, 1] (the fragment's sign; the paper says
    "added": the same distribution), then L2-normalised.

    return_raw: also return ``(raw (n, dim) before the bias, bias (n, 1), is_normal (n,) bool)``.
    """
    if n < 1 or dim < 1:
        raise OohmgError(f"noise_features needs n >= 1 and dim >= 1, got n={n}, dim={dim}")
    half = n // 2
    normal = torch.randn(half, dim, generator=generator)
    uniform = torch.rand(n - half, dim, generator=generator) * 2 - 1
    is_normal = torch.arange(n) < half
    order = torch.randperm(n, generator=generator)
    raw, is_normal = torch.cat([normal, uniform])[order], is_normal[order]
    bias = torch.rand(n, 1, generator=generator) * 2 - 1
    feats = F.normalize(raw - bias, dim=-1)
    return (feats, raw, bias, is_normal) if return_raw else feats


def tpa_loss(pose_feat: torch.Tensor, text_feat: torch.Tensor, temperature: float = 0.05) -> torch.Tensor:
    """L_TPA: symmetric InfoNCE over ``(N, D)`` pose and text features (both normalised here).

    ``s_ij = cos(pose_i, text_j) / temperature``; ``loss = -(mean_i log softmax_j(s)_ii +
    mean_j log softmax_i(s)_jj) / 2``: each text must pick its own pose among the batch's, and each pose
    its own text. Chance level is ``log N``; under torchrun each rank contrasts within its own slice of
    the batch (no feature gathering), so the value depends on the per-rank batch size.
    """
    if pose_feat.shape != text_feat.shape or pose_feat.dim() != 2:
        raise OohmgError(f"tpa_loss needs two (N, D) tensors of one shape, got {tuple(pose_feat.shape)} "
                         f"and {tuple(text_feat.shape)}")
    s = F.normalize(pose_feat, dim=-1) @ F.normalize(text_feat, dim=-1).T / temperature
    return -0.5 * (F.log_softmax(s, dim=1).diagonal().mean() + F.log_softmax(s, dim=0).diagonal().mean())


def score_loss(pose_feat: torch.Tensor, text_feat: torch.Tensor) -> torch.Tensor:
    """The "Score" variant: ``-mean_i cos(pose_i, text_i)`` (maximise the TPA score directly)."""
    if pose_feat.shape != text_feat.shape:
        raise OohmgError(f"score_loss needs two tensors of one shape, got {tuple(pose_feat.shape)} and "
                         f"{tuple(text_feat.shape)}")
    return -F.cosine_similarity(pose_feat, text_feat, dim=-1).mean()


def latent_l2(z: torch.Tensor) -> torch.Tensor:
    """``mean(z**2)``: the latent penalty that ``lambda_l2`` weighs."""
    return (z ** 2).mean()


# ----------------------------------------------------------------------------------------------------
# The generator

class TextToPose(nn.Module):
    """The ResNet-based generator, text feature ``(N, D) -> (N, latent_dim)`` prior latent.

    ``forward(features)`` returns the latent (what DDP and the loss see); ``generate`` goes on through
    the frozen prior decoder to poses. ``prior`` and ``tpa`` are held but are not submodules: the
    state_dict is the generator's alone.
    """

    def __init__(self, dim: int, config: Text2PoseConfig | None = None, prior=None, tpa=None):
        super().__init__()
        self.config = config or Text2PoseConfig.lite()
        self.dim = dim
        self.net = ResNetMLP(dim, self.config.latent_dim * self.config.heads, hidden=self.config.hidden,
                             blocks=self.config.blocks, dropout=self.config.dropout)
        object.__setattr__(self, "prior", prior)
        object.__setattr__(self, "tpa", tpa)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """``(N, D)`` -> ``(N, latent_dim)``, or ``(N, heads, latent_dim)`` proposals when ``heads > 1``."""
        z = self.net(F.normalize(features, dim=-1))
        return z if self.config.heads == 1 else z.view(len(z), self.config.heads, self.config.latent_dim)

    def features(self, texts_or_features) -> torch.Tensor:
        """``list[str]`` (encoded by TPA's text encoder, i.e. the teacher's) or ``(N, D)`` -> unit ``(N, D)``."""
        if isinstance(texts_or_features, (list, tuple, str)):
            if self.tpa is None:
                raise OohmgError("this generator has no TPA / text encoder attached: pass features, or "
                                 "load it with load_text2pose()")
            f = self.tpa.encode_text(texts_or_features)  # a bare str is refused there with a clear message
        else:
            f = torch.as_tensor(texts_or_features, dtype=torch.float32)
        if f.dim() != 2 or f.shape[1] != self.dim:
            raise OohmgError(f"text features must have shape (N, {self.dim}), got {tuple(f.shape)}")
        if not torch.isfinite(f).all() or bool((f.norm(dim=-1) == 0).any()):
            raise OohmgError("text features must be finite and non-zero")
        return F.normalize(f.to(self.net.inp.weight), dim=-1)

    def latent(self, texts_or_features, refine_steps: int | None = None) -> torch.Tensor:
        """``(N, latent_dim)`` latents, eval mode (no dropout): deterministic. With ``heads > 1``, of each
        text's K proposals the one with the best objective (``proposal_objective``: TPA score minus the
        latent penalty, what training maximised); then ``refine`` (``refine_steps``, default the config's)."""
        was = self.training
        self.eval()
        try:
            with torch.no_grad():
                f = self.features(texts_or_features)
                z = self(f)
                if self.config.heads > 1:
                    self._needs_parts("several proposals need", "to choose")
                    obj = proposal_objective(z, f, self.prior, self.tpa, self.config.lambda_l2)[0]
                    z = z[torch.arange(len(z)), obj.argmax(1)]
            return self.refine(z, f, refine_steps)
        finally:
            self.train(was)

    def refine(self, z: torch.Tensor, features: torch.Tensor, steps: int | None = None) -> torch.Tensor:
        """The kit's third deviation: ``steps`` (default ``config.refine_steps``; 0 returns ``z`` as is) Adam
        steps at ``config.refine_lr`` on latents ``z (N, L)`` for unit features ``(N, D)``, climbing the
        objective that chose them (``proposal_objective``: TPA's score minus the latent penalty). Each text's
        step is its own (Adam scales per coordinate), so a text's answer does not depend on its batch. Only ``z``
        gets gradients (not TPA or the prior), and it works inside ``no_grad`` and ``inference_mode``."""
        steps = self.config.refine_steps if steps is None else steps
        if not _is_step_count(steps):
            raise OohmgError(f"refine_steps must be a whole number >= 0, got {steps!r}")
        if steps == 0:
            return z
        self._needs_parts("refining an answer needs", "to climb")
        like = z
        with torch.inference_mode(False), torch.enable_grad():   # on the prior's and TPA's devices and dtypes
            f = features.detach().to(self.tpa.pose_encoder.inp.weight, copy=True)
            z = z.detach().to(self.prior.mu.weight, copy=True).requires_grad_()
            opt = torch.optim.Adam([z], lr=self.config.refine_lr)
            for _ in range(steps):
                obj = proposal_objective(z[:, None], f, self.prior, self.tpa, self.config.lambda_l2)[0]
                z.grad, = torch.autograd.grad(-obj.sum(), z)
                opt.step()
        return z.detach().to(like)

    def _needs_parts(self, what: str, why: str) -> None:
        if self.prior is None or self.tpa is None:
            raise OohmgError(f"{what} the generator's prior and TPA {why}: load it with load_text2pose()")

    def generate(self, texts_or_features, refine_steps: int | None = None) -> torch.Tensor:
        """Texts or ``(N, D)`` features -> ``(N, 24, 3)`` axis-angle poses (root and hands at identity);
        ``refine_steps``: ``latent``'s (default the config's: 5 in the lite preset, 0 in the paper's)."""
        if self.prior is None:
            raise OohmgError("this generator has no prior decoder attached: load it with load_text2pose()")
        z = self.latent(texts_or_features, refine_steps)
        with torch.no_grad():
            return full_pose(self.prior.decode_axis_angle(z.to(self.prior.mu.weight)).float().cpu())


# ----------------------------------------------------------------------------------------------------
# Texts for the "text" modes

def caption_texts(bank_poses: torch.Tensor, per_pose: int, seed: int = 0) -> list[str]:
    """Distinct automatic captions of bank poses (``captions.captions``), ``per_pose`` seeds each."""
    from .captions import caption_seeds, captions
    from .skeleton import forward_kinematics

    joints = forward_kinematics(bank_poses)
    out: list[str] = []
    for s in caption_seeds(seed, per_pose, offset=TEXT_CAPTION_SEED_OFFSET):
        out += list(captions(joints, seed=s))
    return sorted(set(out))


def text_features_cached(tpa, texts: list[str], cache_dir: Path = CACHE_DIR) -> torch.Tensor:
    """``(N, D)`` features of ``texts`` by TPA's (the teacher's) text encoder, encoded once and cached."""
    from .tpa import _teacher_key

    h = hashlib.sha256("\n".join(texts).encode())
    h.update(_teacher_key(tpa.teacher).encode())
    path = Path(cache_dir) / f"texts_{h.hexdigest()[:16]}.pt"
    if path.exists():
        got = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(got, torch.Tensor) and got.shape[0] == len(texts):
            return got
    feats = tpa.encode_text(texts).float().cpu()
    atomic_save(feats, path)
    return feats


# ----------------------------------------------------------------------------------------------------
# Training

def proposal_objective(z: torch.Tensor, feats: torch.Tensor, prior, tpa, lambda_l2: float):
    """``z (B, K, L)`` proposals for features ``(B, D)`` -> ``(objective (B, K), pose features (B, K, D))``:
    ``cos(TPA(decode(z)), f) - lambda_l2 * mean(z**2)`` per proposal (the per-text loss, negated)."""
    B, K, L = z.shape
    pf = tpa.encode_pose(prior.decode_matrot(z.reshape(B * K, L))).view(B, K, -1)
    return F.cosine_similarity(pf, feats[:, None], dim=-1) - lambda_l2 * (z ** 2).mean(-1), pf


class MatchingTargets:
    """What the Matching pull needs of a bank: its unit pipeline features ``(N, D)`` and, for each bank pose,
    the prior's code of it (the encoder's mean, ``(N, latent)``). ``for_features(f)`` gives, for each feature
    of ``f (B, D)``, the code of the bank pose Matching (``eval.baselines.Matching``) would return for it."""

    def __init__(self, bank, prior, dim: int):
        if bank.features.shape[1] != dim:
            raise OohmgError(f"the Matching pull needs a bank encoded by TPA's teacher: the bank's features are "
                             f"{bank.features.shape[1]}-d, TPA's {dim}-d (pass bank=, or set matching_pull=0)")
        device = prior.mu.weight.device
        self.features = F.normalize(bank.features.float(), dim=-1).to(device)
        with torch.no_grad():
            self.codes = prior.encode(body_pose(bank.poses).to(device)).mean

    def to(self, device) -> "MatchingTargets":
        self.features, self.codes = self.features.to(device), self.codes.to(device)
        return self

    def for_features(self, feats: torch.Tensor) -> torch.Tensor:
        return self.codes[(feats @ self.features.T).argmax(1)]


def t2p_loss(net: nn.Module, feats: torch.Tensor, prior, tpa, config: Text2PoseConfig,
             matching: MatchingTargets | None = None):
    """One step's loss: features ``(B, D)`` -> z -> prior decoder -> TPA -> ``tpa_loss`` / ``score_loss``
    ``+ lambda_l2 * mean(z**2)``. ``net`` may be the DDP wrapper of the generator.

    With ``config.heads = K > 1`` (multiple-choice learning: Guzman-Rivera et al., NeurIPS 2012, with the
    relaxed winner-takes-all of Rupprecht et al., ICCV 2017): of each feature's K proposals, the one with
    the best ``proposal_objective`` is the winner; the loss above is taken on the winners, plus
    ``wta_epsilon`` times the mean per-proposal loss of all K (so that no proposal stops learning).
    Gradient descent from one start finds the optimum nearest the mean pose; K starts find better ones
    (measured: README, "Several proposals").

    With ``config.matching_pull > 0`` and ``matching`` (the kit's deviation): ``+ matching_pull *
    mean((z_win - z_match)**2)``, where ``z_match`` is the prior's code of the bank pose Matching returns for
    the feature. Matching's rule is defined for any direction of the feature sphere, noise included, so this
    stays wordless; it teaches the generator the peak of the real pipeline's score that the bank holds, where
    L_TPA alone climbs TPA's score, which is fooled off the bank (README, "On a user's words").
    """
    z = net(feats)
    # Through the rotation matrices (Gram-Schmidt of the decoder's 6D), not the raw 6D: TPA was distilled on
    # true rotations, and the raw numbers would let the generator move off them unseen by the pipeline.
    if config.heads == 1:
        pose_feat = tpa.encode_pose(prior.decode_matrot(z))
        others = 0.0
    else:
        obj, pf = proposal_objective(z, feats, prior, tpa, config.lambda_l2)
        win = obj.detach().argmax(1)
        rows = torch.arange(len(z), device=z.device)
        pose_feat, z = pf[rows, win], z[rows, win]
        others = config.wta_epsilon * (1 - obj).mean()
    align = (tpa_loss(pose_feat, feats, config.temperature) if config.loss == "tpa"
             else score_loss(pose_feat, feats))
    l2 = latent_l2(z)
    loss = align + config.lambda_l2 * l2 + others
    with torch.no_grad():
        logs = {"align": align.detach(), "l2": l2.detach(),
                "score": F.cosine_similarity(pose_feat, feats, dim=-1).mean()}
    if config.matching_pull > 0 and matching is not None:
        pull = ((z - matching.for_features(feats.detach())) ** 2).mean()
        loss = loss + config.matching_pull * pull
        logs["pull"] = pull.detach()
    return loss, logs


def train_text2pose(config: Text2PoseConfig | str | None = None, mode: str | None = None,
                    loss: str | None = None, lambda_l2: float | None = None, quick: bool = False,
                    out: str | Path | None = None, tpa=None, prior=None, texts: list[str] | None = None,
                    bank=None, progress: bool = True, register: bool | None = None, evaluate: bool | str = True,
                    cache_dir: str | Path = CACHE_DIR, ckpt_path: str | Path | None = None) -> TextToPose:
    """Train the generator; return it (eval mode, prior and TPA attached) with ``.report`` and ``.history``.

    config: a ``Text2PoseConfig`` or ``"lite"`` / ``"paper"``; ``mode`` / ``loss`` / ``lambda_l2``
    override the config's (defaults ``"random"``, ``"tpa"``, 0.1); quick: ``Text2PoseConfig.quick()``.
    tpa / prior: frozen, default the shipped ones. texts: the real texts of the "text" modes (default:
    automatic captions of the teacher's bank poses). bank: the teacher's pose bank (default the shipped one):
    those captions' poses, and Matching's answers for ``config.matching_pull``. out / register: as
    ``tpa.train_tpa``. evaluate: ``evaluate_generator`` into the report (``"pipeline"``: with the rendered CLIP
    score too). Runs under ``torchrun``.
    """
    config = train.preset(Text2PoseConfig, config, "text2pose")
    config = Text2PoseConfig.quick() if quick else (config or Text2PoseConfig.lite())
    over = {k: v for k, v in {"mode": mode, "loss": loss, "lambda_l2": lambda_l2}.items() if v is not None}
    config = dataclasses.replace(config, **over).check()
    if config.mode != "random" and config.matching_pull:  # the pull is the wordless mode's: recorded as not run
        config = dataclasses.replace(config, matching_pull=0.0)
    with train.torch_threads(config.threads):
        return _train(config, out, tpa, prior, texts, bank, progress, register, evaluate, Path(cache_dir),
                      ckpt_path)


def _train(config, out, tpa, prior, texts, bank, progress, register, evaluate, cache_dir, ckpt_path):
    clock = time.time()
    if tpa is None:
        from .tpa import load_tpa
        tpa = load_tpa()
    if prior is None:
        from .prior import load_prior
        prior = load_prior()
    if prior.config.latent_dim != config.latent_dim:
        config = dataclasses.replace(config, latent_dim=prior.config.latent_dim)
    tpa.eval().requires_grad_(False)
    prior.eval().requires_grad_(False)
    dim = tpa.dim

    matching = None
    if config.matching_pull > 0:
        if bank is None:
            from .teacher import load_bank
            bank = load_bank()
        matching = MatchingTargets(bank, prior, dim)

    text_feats = None
    if config.mode != "random":
        if texts is None:
            if bank is None:
                from .teacher import load_bank
                bank = load_bank()
            texts = caption_texts(bank.poses, config.captions_per_pose, config.seed)
        if not texts:
            raise OohmgError("the text modes need at least one text")
        train.init_distributed(train.resolve_device(config.device))
        if train.is_main():  # under torchrun rank 0 encodes and caches; the others read the cache
            text_features_cached(tpa, list(texts), cache_dir)
        train.barrier()
        text_feats = F.normalize(text_features_cached(tpa, list(texts), cache_dir), dim=-1)

    def batch_fn(step, bs, g):
        n_noise = {"random": bs, "text": 0, "random+text": bs // 2}[config.mode]
        parts = [noise_features(n_noise, dim, g)] if n_noise else []
        if n_noise < bs:
            parts.append(text_feats[torch.randint(len(text_feats), (bs - n_noise,), generator=g)])
        f = torch.cat(parts)
        return f[torch.randperm(bs, generator=g)] if len(parts) > 1 else f

    frozen = {"device": torch.device("cpu")}

    def loss_fn(net, feats):
        if feats.device != frozen["device"]:  # under torchrun on GPUs: follow the batch once
            tpa.to(feats.device)
            prior.to(feats.device)
            if matching is not None:
                matching.to(feats.device)
            frozen["device"] = feats.device
        return t2p_loss(net, feats, prior, tpa, config, matching)

    torch.manual_seed(config.seed)
    model = TextToPose(dim, config, prior=prior, tpa=tpa)
    trained = {k: v for k, v in dataclasses.asdict(config).items() if k not in RUN_TIME_FIELDS}  # what resuming checks
    hist = train.fit(model, batch_fn, loss_fn, steps=config.steps, lr=config.lr, batch_size=config.batch_size,
                     weight_decay=config.weight_decay, grad_clip=1.0, ckpt_path=ckpt_path, config=trained,
                     progress=progress, seed=config.seed, desc=f"text2pose ({config.mode}, {config.loss})",
                     device=train.resolve_device(config.device), log_every=train.log_interval(config.steps))
    model.eval().requires_grad_(False)
    model.cpu()
    tpa.cpu()
    prior.cpu()
    report = {"steps": config.steps, "mode": config.mode, "loss": config.loss, "lambda_l2": config.lambda_l2,
              "final_loss": hist["loss"][-1], "final_score": hist["score"][-1], "final_l2": hist["l2"][-1],
              "texts": 0 if text_feats is None else len(text_feats),
              "train_s": round(time.time() - clock, 1)}
    if evaluate and train.is_main():
        report.update(evaluate_generator(model, pipeline=evaluate == "pipeline"))
    model.report, model.history = report, hist

    if out is not None and train.is_main():
        train.save_weights(model, out, {**dataclasses.asdict(config), "dim": dim}, **report)
        name = train.asset_name(out, register)
        if name is not None:
            from .assets import read_manifest, register_asset
            from .tpa import TPA_ASSET, _upstream_hashes
            made_by = MADE_BY + ("" if config.mode == "random" else f" --mode {config.mode}")
            if config.mode == "random" and config.matching_pull != Text2PoseConfig.lite().matching_pull:  # --set: where
                made_by += f" --set matching_pull={config.matching_pull:g} --out {_shown(out)}"
            up = _upstream_hashes(tpa.config.teacher)
            if getattr(tpa, "source", None) == TPA_ASSET:  # trained against the shipped TPA: record which
                up["tpa_sha256"] = read_manifest()["files"][TPA_ASSET]["sha256"]
            register_asset(name, made_by=made_by, licence=LICENCE, config=train.as_plain(config), **up, **report)
    return model


def _shown(path) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(REPO_ROOT)) if p.is_relative_to(REPO_ROOT) else str(p)


# ----------------------------------------------------------------------------------------------------
# What the generator gets right

@torch.no_grad()
def evaluate_generator(model: TextToPose, prompts: dict[str, str] | None = None, pipeline: bool = False) -> dict:
    """Concept accuracy and scores on ``prompts`` (concept -> text; default ``CONCEPT_PROMPTS``).

    - ``concept_acc``: the fraction of prompts whose generated pose shows its concept by the captioner's
      geometric rules (``captions.concepts``); ``concept_hits`` lists which.
    - ``tpa_score``: mean cos(TPA(pose), text) of matched pairs; ``tpa_score_shuffled``: of mismatched.
    - ``in_distrib``: the prior's reconstruction error of the generated poses (metres).
    - with ``pipeline``: ``teacher_score`` / ``teacher_score_shuffled``, the same through the original pipeline
      (renders; ~25 poses/s).
    """
    from .captions import concepts
    from .skeleton import forward_kinematics

    prompts = prompts or CONCEPT_PROMPTS
    names, texts = list(prompts), list(prompts.values())
    f = model.features(texts)
    poses = model.generate(f)
    found = concepts(forward_kinematics(poses))
    hits = [c for c, got in zip(names, found) if c in got]
    pf = model.tpa.encode_pose(poses)
    roll = torch.roll(torch.arange(len(texts)), 1)
    out = {"concept_acc": round(len(hits) / len(names), 4), "concept_hits": hits,
           "tpa_score": round(float((pf * f).sum(-1).mean()), 4),
           "tpa_score_shuffled": round(float((pf * f[roll]).sum(-1).mean()), 4),
           "in_distrib": round(float(model.prior.reconstruction_error(body_pose(poses)).mean()), 4)}
    if pipeline:
        cf = model.tpa.teacher.original_pipeline(poses)
        out["teacher_score"] = round(float((cf * f).sum(-1).mean()), 4)
        out["teacher_score_shuffled"] = round(float((cf * f[roll]).sum(-1).mean()), 4)
    return out


_CACHE: dict = {}


def load_text2pose(path: str | Path | None = None, tpa=None, prior=None) -> TextToPose:
    """The shipped wordless generator (hash-checked), or one saved by ``train_text2pose(out=...)``, with
    the shipped TPA and prior attached (or those given); eval mode, frozen."""
    from .train import read_weights
    key = str(path or T2P_ASSET)
    shipped_parts = tpa is None and prior is None
    if key in _CACHE and shipped_parts:
        return _CACHE[key]
    w = read_weights(key)
    cfg = dict(w["config"] or {})
    dim = cfg.pop("dim", None)
    if dim is None:
        raise OohmgError(f"{key} has no feature size in its config: not a text-to-pose weights file")
    if tpa is None:
        from .tpa import load_tpa
        tpa = load_tpa()
    if prior is None:
        from .prior import load_prior
        prior = load_prior()
    config = Text2PoseConfig(**{k: v for k, v in cfg.items() if k in Text2PoseConfig.__dataclass_fields__})
    try:
        config.check()
    except OohmgError as e:
        raise OohmgError(f"{key}: its config is invalid ({e})") from None
    model = TextToPose(int(dim), config, prior=prior, tpa=tpa)
    train.load_state(model, w["model"], f"weights {key}")
    model.eval().requires_grad_(False)
    model.report = w["meta"]
    if shipped_parts:
        _CACHE[key] = model
    return model
