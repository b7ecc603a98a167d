"""The pose prior: a VPoser-style VAE over the 21 body joints (VPoser, Pavlakos et al. CVPR 2019).

The paper uses VPoser three times:

- the text-to-pose generator "predicts the latent pose of the VPoser which is decoded by the VPoser
  decoder to obtain the 6D-rotation pose representation" (supplementary Sec. 1);
- "In-distrib. is the reconstruction loss of the VPoser" (supplementary Sec. 2.6): a pose like the training
  poses reconstructs well;
- the motion prompt adds "an initial pose (which latent poses of VPoser is a zero vector)" (Sec. 2.2).

Architecture (VPoser v2, ``human_body_prior/models/vposer_model.py``, at ``PriorConfig.paper()`` sizes):

    encoder  x (N, 126) -> BN -> Linear(126, 512) -> LeakyReLU -> BN -> Dropout -> Linear(512, 512)
             -> Linear(512, 512) -> [Linear(512, 32) = mu, softplus(Linear(512, 32)) = sigma]
    decoder  z (N, 32) -> Linear(32, 512) -> LeakyReLU -> Dropout -> Linear(512, 512) -> LeakyReLU
             -> Linear(512, 126) = 21 x 6D

Two choices differ from VPoser and are the kit's:

- The encoder reads 6D rotations (21 x 6 = 126 numbers), not VPoser's 63 axis-angle numbers: the 6D
  representation is continuous (axis-angle wraps at pi), and it is what every other network of the kit reads.
- The decoder's 6D is in the kit's ``"rows"`` convention (``rotations.DEFAULT_6D``), so its output feeds
  the TPA pose encoder directly. ``rotations.rotation_6d_to_matrix`` makes any 6 numbers a rotation.

Loss (VPoser v2's ``V02_05`` weights): ``4 * joint-position MSE + 2 * rotation-matrix MSE + 0.005 * KL``.
VPoser's first term compares SMPL mesh vertices; the kit has no SMPL mesh in its training loop, so it
compares the 24 joints of the kit's skeleton instead (the same role: errors that move the body count).

``reconstruction_error`` (the In-distrib. metric) is the **mean per-joint position error in metres**
between a pose and ``decode(mu(pose))``, over the 24 joints of the root-less skeleton. Metres read more
easily than a loss value; ``space="rotation"`` gives the rotation-matrix MSE instead.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from torch import nn
import torch.nn.functional as F

from .errors import OohmgError
from .rotations import (DEFAULT_6D, axis_angle_to_matrix, axis_angle_to_rotation_6d, matrix_to_axis_angle,
                        matrix_to_rotation_6d, rotation_6d_to_matrix)
from .skeleton import NUM_BODY_JOINTS, body_pose, forward_kinematics, full_pose

PRIOR_ASSET = "prior/vposer_lite.pt"
MADE_BY = "python -m oohmg_lite train prior --config lite"
LICENCE = "MIT (kit); trained on DeepMimic clips (zlib; CMU/SFU mocap) and the kit's synthetic poses"


@dataclass
class PriorConfig:
    """Sizes and training settings of the pose prior. The field defaults are the ``paper()`` preset
    (VPoser v2, V02_05); ``lite()`` lists what it changes; ``quick()`` is a smoke run."""

    hidden: int = 512
    latent_dim: int = 32
    dropout: float = 0.1
    w_joints: float = 4.0       # VPoser's loss_rec_wt (on vertices there, on joints here)
    w_matrot: float = 2.0       # VPoser's loss_matrot_wt
    w_kl: float = 0.005         # VPoser's loss_kl_wt
    steps: int = 20000
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-5
    # Training data mix (fractions of each batch); the rest comes from the mocap pose bank.
    frac_concept: float = 0.25  # the text stage's concept poses (arms up, squat, kick, ...)
    frac_random: float = 0.15   # random poses within the joint limits
    jitter: float = 0.05        # radians of Gaussian noise added to every joint of a mocap pose
    fold_root: bool = False     # synthetic poses: fold the pelvis tilt into the spine, not drop it (training_poses)
    seed: int = 0

    @classmethod
    def paper(cls) -> "PriorConfig":
        return cls()

    @classmethod
    def lite(cls) -> "PriorConfig":
        """A few minutes on two CPU cores (6.6 min on one busy core); 1.2 MB of weights."""
        return cls(hidden=256, steps=6000, batch_size=256)

    @classmethod
    def quick(cls) -> "PriorConfig":
        """Seconds: for tests and smoke runs."""
        return replace(cls.lite(), hidden=64, steps=150, batch_size=64)


def _as_6d(body_pose: torch.Tensor) -> torch.Tensor:
    """``(N, 21, 3)`` axis-angle, ``(N, 21, 6)`` 6D or ``(N, 21, 3, 3)`` matrices -> ``(N, 21, 6)``."""
    if not isinstance(body_pose, torch.Tensor):
        raise OohmgError(f"body pose must be a torch.Tensor, got {type(body_pose).__name__}")
    if body_pose.dim() >= 3 and body_pose.shape[-3:] == (NUM_BODY_JOINTS, 3, 3):
        return matrix_to_rotation_6d(body_pose, DEFAULT_6D)
    if body_pose.dim() < 2 or body_pose.shape[-2] != NUM_BODY_JOINTS or body_pose.shape[-1] not in (3, 6):
        raise OohmgError(f"body pose must have shape (N, 21, 3) axis-angle or (N, 21, 6) 6D, "
                         f"got {tuple(body_pose.shape)}")
    if not torch.isfinite(body_pose).all():
        raise OohmgError("body pose contains NaN or infinite values")
    return axis_angle_to_rotation_6d(body_pose) if body_pose.shape[-1] == 3 else body_pose


def body_joints(body_matrots: torch.Tensor) -> torch.Tensor:
    """``(N, 21, 3, 3)`` body rotations -> ``(N, 24, 3)`` joints, root at identity and the origin."""
    eye = torch.eye(3, dtype=body_matrots.dtype, device=body_matrots.device)
    eye = eye.expand(body_matrots.shape[:-3] + (1, 3, 3))
    return forward_kinematics(torch.cat([eye, body_matrots, eye, eye], -3))


class PosePrior(nn.Module):
    """VPoser-style VAE. ``encode (N, 21, 3|6) -> Normal``; ``decode (N, 32) -> (N, 21, 6)``."""

    def __init__(self, config: PriorConfig | None = None):
        super().__init__()
        self.config = c = config or PriorConfig.lite()
        d_in = NUM_BODY_JOINTS * 6
        self.encoder_net = nn.Sequential(
            nn.BatchNorm1d(d_in), nn.Linear(d_in, c.hidden), nn.LeakyReLU(),
            nn.BatchNorm1d(c.hidden), nn.Dropout(c.dropout), nn.Linear(c.hidden, c.hidden),
            nn.Linear(c.hidden, c.hidden))
        self.mu = nn.Linear(c.hidden, c.latent_dim)
        self.sigma = nn.Linear(c.hidden, c.latent_dim)
        self.decoder_net = nn.Sequential(
            nn.Linear(c.latent_dim, c.hidden), nn.LeakyReLU(), nn.Dropout(c.dropout),
            nn.Linear(c.hidden, c.hidden), nn.LeakyReLU(), nn.Linear(c.hidden, d_in))

    # -- the VAE ------------------------------------------------------------------------------------------
    def encode(self, body_pose: torch.Tensor) -> torch.distributions.Normal:
        """``(N, 21, 3)`` axis-angle, ``(N, 21, 6)`` 6D or ``(N, 21, 3, 3)`` -> ``Normal(mu, sigma)`` over
        ``(N, latent_dim)``."""
        x = _as_6d(body_pose).reshape(-1, NUM_BODY_JOINTS * 6)
        h = self.encoder_net(x)
        return torch.distributions.Normal(self.mu(h), F.softplus(self.sigma(h)) + 1e-6)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """``(N, latent_dim)`` -> ``(N, 21, 6)`` 6D rotations (kit convention ``"rows"``)."""
        if not isinstance(z, torch.Tensor) or z.dim() != 2 or z.shape[1] != self.config.latent_dim:
            raise OohmgError(f"latent must have shape (N, {self.config.latent_dim}), got "
                             f"{tuple(getattr(z, 'shape', ())) or type(z).__name__}")
        return self.decoder_net(z).reshape(-1, NUM_BODY_JOINTS, 6)

    def decode_matrot(self, z: torch.Tensor) -> torch.Tensor:
        """``(N, latent_dim)`` -> ``(N, 21, 3, 3)`` rotation matrices (Gram-Schmidt of the 6D)."""
        return rotation_6d_to_matrix(self.decode(z), DEFAULT_6D)

    def decode_axis_angle(self, z: torch.Tensor) -> torch.Tensor:
        """``(N, latent_dim)`` -> ``(N, 21, 3)`` axis-angle."""
        return matrix_to_axis_angle(self.decode_matrot(z))

    def forward(self, body_pose: torch.Tensor) -> dict:
        """Encode, sample by reparameterisation, decode. Returns ``q_z``, ``z`` and ``matrot (N, 21, 3, 3)``."""
        q = self.encode(body_pose)
        z = q.rsample()
        return {"q_z": q, "z": z, "matrot": self.decode_matrot(z)}

    # -- what the other stages use --------------------------------------------------------------------------
    @torch.no_grad()
    def reconstruction_error(self, body_pose: torch.Tensor, space: str = "joints") -> torch.Tensor:
        """The In-distrib. metric: ``(N, 21, 3|6) -> (N,)`` error of ``decode(mu(x))`` against ``x``.

        ``space="joints"``: mean per-joint position error in metres over the 24 joints of the skeleton
        (root at identity); ``space="rotation"``: mean squared difference of the 21 rotation matrices.
        """
        if space not in ("joints", "rotation"):
            raise OohmgError(f"space must be 'joints' or 'rotation', got {space!r}")
        was = self.training
        self.eval()
        try:
            d6 = _as_6d(body_pose).reshape(-1, NUM_BODY_JOINTS, 6)
            x = rotation_6d_to_matrix(d6)
            rec = self.decode_matrot(self.encode(d6).mean)
        finally:
            self.train(was)
        if space == "rotation":
            return ((rec - x) ** 2).flatten(1).mean(1)
        return (body_joints(rec) - body_joints(x)).norm(dim=-1).mean(-1)

    @torch.no_grad()
    def initial_pose(self) -> torch.Tensor:
        """``(24, 3)`` axis-angle: the decoded zero latent, root and hands at identity (Sec. 2.2)."""
        was = self.training
        self.eval()
        try:
            body = self.decode_axis_angle(torch.zeros(1, self.config.latent_dim, device=self.mu.weight.device))
        finally:
            self.train(was)
        return full_pose(body[0])


def prior_loss(model: nn.Module, batch: torch.Tensor, config: PriorConfig) -> tuple[torch.Tensor, dict]:
    """VPoser's loss on a batch of ``(N, 21, 3, 3)`` rotation matrices; ``model`` may be a DDP wrapper."""
    out = model(batch)
    rec = out["matrot"]
    joints = ((body_joints(rec) - body_joints(batch)) ** 2).sum(-1).mean()
    matrot = ((rec - batch) ** 2).sum((-1, -2)).mean()
    q = out["q_z"]
    p = torch.distributions.Normal(torch.zeros_like(q.loc), torch.ones_like(q.scale))
    kl = torch.distributions.kl_divergence(q, p).sum(-1).mean()
    loss = config.w_joints * joints + config.w_matrot * matrot + config.w_kl * kl
    return loss, {"joints": joints.detach(), "matrot": matrot.detach(), "kl": kl.detach()}


# ---------------------------------------------------------------------------------------------- training data
def training_poses(seed: int = 0, n_concept: int = 200, fold_root: bool = False) -> dict[str, torch.Tensor]:
    """The pools a prior batch is drawn from, as ``(N, 21, 3, 3)`` rotation matrices.

    ``mocap``: every frame of the shipped clips and their mirrors (``data.mocap_poses``), the kit's stand-in
    for AMASS. ``concept`` / ``random``: the captioner's concept poses and random poses within the joint
    limits, so that the prior also covers poses the text stage asks for (arms up, squat, kick) that 15
    clips may not hold. The prior models the 21 body joints of a root-identity pose; a concept pose that tilts
    its pelvis (a bend forward from the hips) loses that tilt when the root is dropped, leaving the legs
    swung back under an upright torso: the pools then hold almost no forward bend (9 of 27,238 poses, all
    random ones; the bank's bends are spine1 at about 78 degrees). ``fold_root`` instead folds
    the tilt into the spine and hips first (``teacher_train.fold_root``, as the teacher's and TPA's poses
    are). The shipped prior drops the root (``PriorConfig.fold_root`` False); what folding changes is
    measured by ``scripts/probe_prior_fold.py``.
    """
    import numpy as np

    from . import data, pose_sampling

    rng = np.random.default_rng(seed)
    concept, _ = pose_sampling.concept_poses(n_concept, rng)
    limits = pose_sampling.random_pose_within_limits(rng, 20000)
    as_poses = lambda p: torch.as_tensor(p, dtype=torch.float32).reshape(-1, 24, 3)  # noqa: E731
    synthetic = as_poses
    if fold_root:
        from .teacher_train import face_cameras, fold_root as fold
        synthetic = lambda p: fold(face_cameras(as_poses(p)))  # noqa: E731
    return {name: axis_angle_to_matrix(body_pose(p))
            for name, p in (("mocap", as_poses(data.mocap_poses())), ("concept", synthetic(concept)),
                            ("random", synthetic(limits)))}


def make_batch_fn(pools: dict[str, torch.Tensor], config: PriorConfig):
    """``batch_fn(step, batch_size, generator) -> (B, 21, 3, 3)`` for ``train.fit``: a fixed mix of pools,
    mocap poses jittered by ``config.jitter`` radians (light perturbation against 15 clips' overfitting)."""
    fracs = {"concept": config.frac_concept, "random": config.frac_random}

    def batch_fn(step: int, batch_size: int, gen: torch.Generator) -> torch.Tensor:
        parts, used = [], 0
        for name, frac in fracs.items():
            if name in pools:
                n = int(round(frac * batch_size))
                parts.append(pools[name][torch.randint(len(pools[name]), (n,), generator=gen)])
                used += n
        m = pools["mocap"][torch.randint(len(pools["mocap"]), (batch_size - used,), generator=gen)]
        noise = axis_angle_to_matrix(config.jitter * torch.randn(m.shape[:-2] + (3,), generator=gen))
        parts.append(m @ noise)
        return torch.cat(parts)[torch.randperm(batch_size, generator=gen)]

    return batch_fn


def train_prior(config: PriorConfig | None = None, quick: bool = False, out: str | Path | None = None,
                progress: bool = True, ckpt_path: str | Path | None = None, register: bool = False) -> PosePrior:
    """Train the prior with ``train.fit`` (runs under ``torchrun`` too) and save it to ``out``.

    ``quick`` swaps in ``PriorConfig.quick()`` sizes. With ``register`` (and ``out`` inside ``assets/``),
    the file is recorded in the manifest.
    """
    from . import train
    clock = time.time()
    config = PriorConfig.quick() if quick else (config or PriorConfig.lite())
    torch.manual_seed(config.seed)
    model = PosePrior(config)
    pools = training_poses(config.seed, fold_root=config.fold_root)
    hist = train.fit(model, make_batch_fn(pools, config), lambda m, b: prior_loss(m, b, config),
                     steps=config.steps, lr=config.lr, batch_size=config.batch_size,
                     weight_decay=config.weight_decay, ckpt_path=ckpt_path, config=config,
                     progress=progress, seed=config.seed, desc="prior",
                     log_every=train.log_interval(config.steps, most=50))
    model.eval()
    model.history = hist
    if out is not None and train.is_main():
        test = pools["mocap"][:: max(1, len(pools["mocap"]) // 2000)]
        err = float(model.reconstruction_error(test).mean())
        meta = {"steps": config.steps, "final_loss": hist["loss"][-1] if hist["loss"] else None,
                "mocap_recon_m": err, "pools": {k: len(v) for k, v in pools.items()},
                "train_s": round(time.time() - clock, 1)}
        train.save_weights(model, out, config, **meta)
        name = train.asset_name(out, register)
        if name is not None:
            from .assets import register_asset
            register_asset(name, made_by=MADE_BY, licence=LICENCE, config=train.as_plain(config), **meta)
    return model


_CACHE: dict = {}


def load_prior(path: str | Path | None = None) -> PosePrior:
    """The shipped prior (hash-checked, eval mode, frozen), or one saved by ``train_prior(out=path)``."""
    from .train import load_state, read_weights
    key = str(path or PRIOR_ASSET)
    if key not in _CACHE:
        w = read_weights(key)
        cfg = PriorConfig(**{k: v for k, v in (w["config"] or {}).items() if k in PriorConfig.__dataclass_fields__})
        model = PosePrior(cfg)
        load_state(model, w["model"], f"weights {key}")
        model.eval().requires_grad_(False)
        _CACHE[key] = model
    return _CACHE[key]
