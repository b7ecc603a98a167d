"""The pretrained motion model: a masked motion generator, and the unconditioned motion VAE of the metric.

Supplementary Sec. 1, "Pretrained motion generator":

    "the motion encoder takes in a motion with 6D-rotation representations and two tokens for mean and
    standard deviation. The predicted mean and standard of the encoder are used to sample latent code via
    the reparameterization trick. The motion generator takes the latent code and randomly masks motion as
    input to reconstruct the complete motion. [...] λ_KL is set as 1e-4 empirically. [...] During
    inference, the values of the latent code are set as 0."

and Sec. 2.6: "In-distrib. also uses reconstruction loss of a pretrained motion VAE [...] similar to the
architecture of ACTOR without condition input. The KL loss term is 1e-4."

**The modules.** The representation -- ``to_features`` / ``from_features``, the layout of the ``F = 136``
numbers of a frame, key poses to known features -- is ``motion_features``; training and evaluation
(data, ``motion_loss``, ``train_motion``) are ``motion_train``. Both are re-exported here, so that
``motion.to_features`` and ``motion.train_motion`` work as they always did.

**Sizes.** Windows of ``window = 60`` frames at ``fps = 20`` (3 s): the kit's 15 DeepMimic clips last
0.8 to 4.4 s, so shorter crops are padded (``TransformerNet``'s ``pad_mask``) and the model learns every
length up to 60. ``MotionConfig.paper()``: 8 layers, 8 heads, hidden 1024, batch 64, lr 1e-4 cosine,
λ_KL 1e-4; ``lite()``: minutes on two CPU cores.

**Masks.** A known frame reveals its 21 body joints, and with probability ``p_root`` its root orientation;
height and velocities are never revealed (a text-generated pose has none). Unknown entries are replaced by
a learned mask token, one value per feature (BERT's [MASK], applied per entry so that part of a frame can
be given). Training keeps 1 to 5 key frames at random positions, frame 0 among them with probability
``p_first``; the loss is the mean squared error of all real (non-padded) frames in normalised feature
units (key frames weighted ``key_weight`` times in ``lite()``, so the motion passes through its prompt),
plus λ_KL times the KL divergence.

One addition of the kit: with probability ``p_zero_latent`` the generator is trained with z = 0, the
latent it gets at inference; with λ_KL = 1e-4 the posterior means stay far from 0 and a generator that
never saw z = 0 would meet it only at test time (``paper()`` sets it to 0, as the paper describes).

**Generalising from 15 clips** (additions of the kit: (1) and (5) are part of the model, so ``paper()``
has them too; the rest are ``lite()`` settings, ``paper()`` keeps the paper's). (1) The generator's unknown frames start from the linear interpolation
of the known ones and it predicts the residual (``MaskedMotionModel``'s note): without it, a prompt of
standing poses had its pelvis sink to ~0.26 m between the keys and its joints jitter at ~48 m/s^2 (real
mocap: 11-14). (2) Augmentation: mirrors, five speeds 0.7-1.4x, random crops, noise on the key poses.
(3) Regularisation: dropout 0.15, weight decay 0.01, a loss on frame-to-frame differences. (4) Keys
also come dense (every 2-20 frames, ``p_dense``), so the residual shrinks where the keys are close.
(5) The height starts from the legs: it is never given, so its input (and the base of its residual)
is ``standing_height`` of the interpolated body -- how high the pelvis is when the lowest joint touches
the floor, with the root tilt where known and upright where not. (6) An upright prior for body-only keys:
a sample whose keys have a pelvis tilted more than 45 degrees always reveals its root
(``p_root_tilted`` = 1 in ``lite()``; upright ones with ``p_root`` = 0.5), so a hidden root -- every
text-generated pose -- means upright. Half of the 15 clips are on the floor, and the body alone does not
say which way is up (straight legs and raised arms are a cartwheel too): with 0.5 and 0.85 the standing
prompts still sank to a blend with the floor clips' height. The price: a lying pose given without its
root is stood up; give its root (a ``(24, 3)`` key, ``prompts.Key.use_root``) to lie it down.
(7) A fair held-out set: three whole clips (``val_clips``) and their mirrors, never seen in training.
(8) Options measured against interpolation on that set (issue 10, notebook 04 section 7): ``cubic_base``
(a Catmull-Rom base), ``residual_gate`` (the residual times ``key_bump``: exact keys, a smooth
departure), ``lambda_residual`` (a penalty on the residual, so it moves off the base only where that
pays), ``p_vel`` (root velocities as a key channel at the keys), ``lambda_pos`` (a loss on the body's
joint positions in metres, beside the one on normalised features), ``p_mix`` (each arm and the torso of a
sample from another crop: body-part mixing); ``lite()`` has the gate, the penalty, the cubic base, the
position loss and the mixing.
(9) Root paths (the prompts' ``root_velocity``, ``prompts.with_root_path``): ``p_vel_track`` gives a
sample's root velocities at every frame, and ``generate`` keeps given velocities exactly; ``p_hold`` makes
a sample come to rest on (or start from) a frame a person could hold, root velocity 0 -- no clip of the
kit's holds still; ``loop_frames`` repeats the cyclic clips (walk, run, dances) into long sequences.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import torch
from torch import nn

from .errors import OohmgError
from .nets import TransformerNet
# The representation lived here: all of it is re-exported (``motion.to_features``, ``motion.BODY``, ...).
from .motion_features import (BODY, FPS, HEIGHT, NUM_FEATURES, ROOT, SOLE, VEL, YAW_VEL,  # noqa: F401
                              body_error, feature_joints, frame_mask_to_features, from_features,
                              interpolate_known, key_bump, keys_to_features, lerp_feature_keys,
                              smoothstep, standing_height, to_features)

MOTION_ASSET = "motion/motion_lite.pt"
VAE_ASSET = "motion/motion_vae_lite.pt"
MADE_BY = "python -m oohmg_lite train motion --config lite"
VAE_MADE_BY = "python -m oohmg_lite train motion-vae --config lite"
LICENCE = "MIT (kit); trained on DeepMimic clips (zlib; CMU/SFU mocap)"


# ------------------------------------------------------------------------------------------------- config
@dataclass
class MotionConfig:
    """Sizes and training settings. ``vae=True``: the unconditioned motion VAE of the In-distrib. metric."""

    vae: bool = False
    hidden: int = 1024
    layers: int = 8
    heads: int = 8
    dropout: float = 0.1
    latent_dim: int = 256
    fps: float = FPS
    window: int = 60
    min_len: int = 16
    steps: int = 100000
    batch_size: int = 64
    lr: float = 1e-4
    lambda_kl: float = 1e-4
    max_keys: int = 5
    p_first: float = 0.3
    p_root: float = 0.5
    p_root_tilted: float = 0.5  # p_root for a sample whose keys include a pelvis tilted > 45 deg from upright
    p_dense: float = 0.0        # probability of keys every 2-max_dense_gap frames instead of 1..max_keys random ones
    max_dense_gap: int = 20
    p_zero_latent: float = 0.0
    key_weight: float = 1.0     # loss weight of the key frames relative to the frames to fill
    speeds: tuple = (0.8, 1.0, 1.25)
    val_fraction: float = 0.25
    val_clips: tuple = ()       # whole clips held out (with their mirrors); empty: the time split
    weight_decay: float = 0.0
    input_noise: float = 0.0    # std (normalised units) of the noise on the known entries the generator sees
    lambda_vel: float = 0.0     # weight of the frame-to-frame difference loss (smoothness)
    residual_gate: bool = False  # multiply the residual of the given channels by key_bump (0 at the keys)
    cubic_base: bool = False     # the residual's base: Catmull-Rom through the keys instead of linear
    lambda_residual: float = 0.0  # weight of the mean squared residual: only move off the base where it pays
    p_vel: float = 0.0           # probability that a sample's keys also give the root velocities (a key channel)
    p_vel_track: float = 0.0     # probability that a sample gives its root velocities at every frame (a root path)
    p_hold: float = 0.0          # probability that a sample comes to rest (or starts from rest) on one of its frames
    loop_frames: int = 0         # cyclic clips (walk, run, ...) repeated to at least this many frames; 0: as they are
    lambda_pos: float = 0.0      # weight of the body's joint position error (metres, forward kinematics)
    p_mix: float = 0.0           # probability that each arm and the torso of a sample come from another crop
    reverse: bool = False        # also train on every clip played backwards (data.reverse_clip; notebook 04 row R)
    seed: int = 0

    @classmethod
    def paper(cls, vae: bool = False) -> "MotionConfig":
        return cls(vae=vae)

    @classmethod
    def lite(cls, vae: bool = False) -> "MotionConfig":
        """About 38 minutes on one busy CPU core (8000 steps of 32); 2.4 MB of weights.

        The generator is regularised for 15 clips: five speeds (0.7-1.4x), dropout 0.15, weight decay, a
        velocity loss, dense keys in 80 % of the samples (every 2-30 frames), the residual gated to 0 at
        the keys and penalised between them (``residual_gate``, ``lambda_residual``: exact keys), a
        Catmull-Rom base (``cubic_base``), a loss on the joints' positions (``lambda_pos``: what completion
        is judged on) and each arm and the torso taken from another crop half the time (``p_mix``: new
        combinations of the parts' movements; with these three it is better than interpolation at 5
        frames and level from 20 up, notebook 04 section 7), root paths, holds and looped cycles
        (``p_vel_track``, ``p_hold``, ``loop_frames``: what the prompts' root path needs, notebook 04
        section 6b), and three whole clips held out (``val_clips``: each has a relative left in training --
        dance_a, getup_facedown, kick and spin -- so the held-out error measures generalisation, not a
        motion never seen). The VAE keeps the settings it was shipped with (the time split)."""
        if vae:
            return cls(vae=True, hidden=128, layers=2, heads=4, latent_dim=32, steps=3000, batch_size=16,
                       lr=5e-4, p_zero_latent=0.0, key_weight=1.0, min_len=16)
        return cls(hidden=128, layers=2, heads=4, latent_dim=32, steps=8000, batch_size=32, lr=5e-4,
                   dropout=0.15, weight_decay=0.01, p_zero_latent=0.1, key_weight=4.0, min_len=8,
                   speeds=(0.7, 0.85, 1.0, 1.2, 1.4), val_clips=("dance_b", "getup_faceup", "spinkick"),
                   input_noise=0.0, lambda_vel=1.0, p_dense=0.8, max_dense_gap=30, p_root_tilted=1.0,
                   residual_gate=True, lambda_residual=1.0, p_vel_track=0.5, p_hold=0.3, loop_frames=120,
                   lambda_pos=5.0, p_mix=0.5, cubic_base=True)

    @classmethod
    def quick(cls, vae: bool = False) -> "MotionConfig":
        """Seconds: for tests and smoke runs."""
        return replace(cls.lite(vae), hidden=32, layers=1, heads=2, latent_dim=16, steps=60, batch_size=16)


# -------------------------------------------------------------------------------------------------- models
def _decoder_was_generator(module, state_dict, prefix, *_):
    """Weights saved before the decoder had its name (the shipped lite ones) call it ``generator``: the
    kit's word for the text-to-pose network and the callables that make poses, so the motion model's
    half that writes the motion is its ``decoder``, as in any VAE."""
    old = prefix + "generator."
    for k in [k for k in state_dict if k.startswith(old)]:
        state_dict[prefix + "decoder." + k[len(old):]] = state_dict.pop(k)


class MaskedMotionModel(nn.Module):
    """Motion encoder + generator (supplementary Sec. 1). Works on features normalised by the training
    set's mean and std (buffers ``feat_mean`` / ``feat_std``, saved with the weights).

    - ``encode(x (N, T, 136), pad (N, T)) -> mu, logvar (N, latent_dim)``: a ``TransformerNet`` over the
      frames with two learned prefix tokens whose outputs are the mean and the log-variance.
    - ``generate(z (N, latent_dim), x, known (N, T, 136) bool, pad) -> (N, T, 136)``: a ``TransformerNet``
      over the latent (projected to one prefix token) and the masked motion.

    **The masked motion, made easier to generalise from 15 clips.** A frame to fill does not get the mask
    token alone: every feature that is known somewhere in the sample gets its linear interpolation
    between the known frames (``interpolate_known``), and the generator predicts the *residual* to that
    interpolation. Features known nowhere (height and velocities always, the root where no key gives it)
    get the learned mask token and are predicted outright. Two indicator inputs per frame say whether the
    frame is a key (body known, root known), so that the generator tells a given pose from an
    interpolated guess. The paper's structure is unchanged -- the mask token still marks what is unknown;
    what changes is that an unknown frame between two standing poses now *looks* standing, so the height
    predicted for it stays up (a model that saw only mask tokens there regressed to the data's mean height,
    half of the 15 clips being on the floor), and the output is as smooth as the interpolation it corrects.
    """

    key_flags = 2  # extra decoder inputs per frame: body known, root known

    def __init__(self, config: MotionConfig | None = None):
        super().__init__()
        self.config = c = config or MotionConfig.lite()
        self.encoder = TransformerNet(NUM_FEATURES, c.latent_dim, c.hidden, c.layers, c.heads, c.dropout,
                                      max_len=c.window)
        self.dist_tokens = nn.Parameter(0.02 * torch.randn(2, c.hidden))
        self.decoder = TransformerNet(NUM_FEATURES + self.key_flags, NUM_FEATURES, c.hidden, c.layers,
                                      c.heads, c.dropout, max_len=c.window)
        self.latent_proj = nn.Linear(c.latent_dim, c.hidden)
        self.mask_token = nn.Parameter(torch.zeros(NUM_FEATURES))
        self.register_buffer("feat_mean", torch.zeros(NUM_FEATURES))
        self.register_buffer("feat_std", torch.ones(NUM_FEATURES))
        self.register_load_state_dict_pre_hook(_decoder_was_generator)

    # -- normalisation ----------------------------------------------------------------------------------------
    def set_normalisation(self, feats: torch.Tensor) -> None:
        """Mean and std over ``(M, 136)`` training frames. The std is floored (0.1 for rotations, 0.05 for
        the root channels) so that joints the 15 clips hardly move do not blow up a prompt that moves them."""
        std = feats.std(0)
        floor = torch.full_like(std, 0.05)
        floor[:ROOT.stop] = 0.1
        self.feat_mean.copy_(feats.mean(0))
        self.feat_std.copy_(torch.maximum(std, floor))

    def normalise(self, feats: torch.Tensor) -> torch.Tensor:
        return (feats - self.feat_mean) / self.feat_std

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.feat_std + self.feat_mean

    # -- the two networks -------------------------------------------------------------------------------------
    def encode(self, x: torch.Tensor, pad: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.encoder(x, prefix=self.dist_tokens, pad_mask=pad)
        return out[:, 0], out[:, 1]

    def generate(self, z: torch.Tensor, x: torch.Tensor, known: torch.Tensor,
                 pad: torch.Tensor | None = None, return_residual: bool = False):
        if pad is not None:  # a padded frame is never a key, whatever the caller's mask says
            known = known & ~pad[..., None]
        base, defined = interpolate_known(x, known, cubic=self.config.cubic_base)
        # Height is never given: start it from what the (interpolated) legs and root tilt say.
        has_body = defined[..., BODY].all(-1)
        raw = self.denormalise(torch.where(defined, base, torch.zeros_like(base)))
        hint = (standing_height(raw, defined[..., ROOT].all(-1)) - self.feat_mean[HEIGHT]) / self.feat_std[HEIGHT]
        base = base.clone()
        base[..., HEIGHT] = torch.where(has_body, hint.to(base.dtype), base[..., HEIGHT])
        defined = defined.clone()
        defined[..., HEIGHT] = defined[..., HEIGHT] | has_body
        x_in = torch.where(defined, base, self.mask_token.to(x.dtype))
        flags = torch.stack([known[..., BODY].any(-1), known[..., ROOT].any(-1)], -1).to(x.dtype)
        res = self.decoder(torch.cat([x_in, flags], -1), prefix=self.latent_proj(z)[:, None], pad_mask=pad)[:, 1:]
        if self.config.residual_gate:  # the given channels stay exact at their keys and leave them smoothly
            g = key_bump(known[..., BODY].any(-1)).to(res.dtype)[..., None]
            gate = torch.ones_like(res)
            gate[..., :ROOT.stop] = torch.where(defined[..., :ROOT.stop], g, torch.ones_like(g))
            res = res * gate
        out = base + res   # base is 0 where nothing is known: predicted outright there
        # Root velocities the prompt gives (a root path: ``p_vel_track``, ``PosePrompt.root_velocity``) are
        # kept exactly: the pelvis goes where it is told, and a held pose (velocity 0) does not drift.
        given = torch.zeros_like(known)
        given[..., VEL.start:YAW_VEL + 1] = known[..., VEL.start:YAW_VEL + 1]
        out = torch.where(given, base, out)
        return (out, res) if return_residual else out

    def forward(self, x: torch.Tensor, known: torch.Tensor, pad: torch.Tensor | None = None,
                zero_latent: torch.Tensor | None = None, input_noise: float = 0.0) -> dict:
        """Training pass on normalised ``x (N, T, 136)``. ``zero_latent (N,)`` bool: samples whose generator
        gets z = 0 (the inference latent) instead of the sampled one. ``input_noise``: std of Gaussian
        noise added to the known entries the generator sees (not to the encoder's input nor the target),
        so that key poses a little off the data (text-generated ones) still give clean motions."""
        mu, logvar = self.encode(x, pad)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        if zero_latent is not None:
            z = torch.where(zero_latent[:, None], torch.zeros_like(z), z)
        x_gen = x + input_noise * torch.randn_like(x) * known if input_noise > 0 else x
        pred, res = self.generate(z, x_gen, known, pad, return_residual=True)
        return {"pred": pred, "residual": res, "mu": mu, "logvar": logvar}

    # -- inference ----------------------------------------------------------------------------------------------
    @torch.no_grad()
    def complete(self, known: torch.Tensor, mask: torch.Tensor, paste_known: bool = False) -> torch.Tensor:
        """Fill a partly known motion with latent 0 (Sec. 1: "During inference, the values of the latent code
        are set as 0").

        known: ``(T, 136)`` or ``(N, T, 136)`` features (values where ``mask`` is False are ignored);
        mask: ``(T,)`` / ``(N, T)`` bool (True: the frame's body and root orientation are known) or
        ``(..., T, 136)`` bool per feature. ``T <= config.window``. Returns features of ``known``'s shape;
        the model's own prediction at the known frames too, unless ``paste_known``.
        """
        single = known.dim() == 2
        x = known[None] if single else known
        if x.dim() != 3 or x.shape[-1] != NUM_FEATURES:
            raise OohmgError(f"known must have shape (T, {NUM_FEATURES}) or (N, T, {NUM_FEATURES}), got "
                             f"{tuple(known.shape)}")
        n, T, _ = x.shape
        if not 1 <= T <= self.config.window:
            raise OohmgError(f"the motion model completes 1 to {self.config.window} frames, got T={T}")
        m = mask[None] if single else mask
        if m.dtype != torch.bool:
            raise OohmgError("mask must be a bool tensor")
        if m.shape == (n, T):
            m = frame_mask_to_features(m, root=True)
        if m.shape != x.shape:
            raise OohmgError(f"mask must have shape {(T,) if single else (n, T)} or that of known, got "
                             f"{tuple(mask.shape)}")
        was = self.training
        self.eval()
        try:
            x = x.to(self.feat_mean)
            z = x.new_zeros(n, self.config.latent_dim)
            out = self.denormalise(self.generate(z, self.normalise(x), m.to(x.device)))
        finally:
            self.train(was)
        if paste_known:
            out = torch.where(m.to(out.device), x, out)
        return out[0] if single else out

    def complete_poses(self, frames: dict, T: int, with_root: bool = True,
                       paste_known: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Complete a motion from key poses: ``{frame index: (24, 3) or (21, 3) axis-angle}`` -> ``pose
        (T, 24, 3)``, ``trans (T, 3)`` (starting above the origin, heading 0).

        A ``(24, 3)`` pose also gives the root orientation (its heading is dropped: the representation has
        none), unless ``with_root=False``; a ``(21, 3)`` pose gives the body only (``keys_to_features``).
        """
        if not isinstance(frames, dict) or not frames:
            raise OohmgError("frames must be a non-empty dict {frame index: pose}")
        T = int(T)
        if not 1 <= T <= self.config.window:
            raise OohmgError(f"the motion model completes 1 to {self.config.window} frames, got T={T}")
        known, mask = keys_to_features(frames, T, with_root, self.config.fps)
        return from_features(self.complete(known, mask, paste_known=paste_known), self.config.fps)


class MotionVAE(MaskedMotionModel):
    """ACTOR-like motion VAE without conditions (supplementary Sec. 2.6): the same encoder, and a decoder
    that sees only the latent and the frames' positions (the generator with every frame masked)."""

    key_flags = 0  # the decoder sees no keys: nothing to interpolate, nothing to flag

    def __init__(self, config: MotionConfig | None = None):
        super().__init__(config or MotionConfig.lite(vae=True))

    def generate(self, z, x, known, pad=None, return_residual=False):
        x_in = torch.where(known, x, self.mask_token.to(x.dtype))
        out = self.decoder(x_in, prefix=self.latent_proj(z)[:, None], pad_mask=pad)[:, 1:]
        return (out, out) if return_residual else out

    def forward(self, x, known=None, pad=None, zero_latent=None, input_noise=0.0):
        return super().forward(x, torch.zeros_like(x, dtype=torch.bool), pad)

    @torch.no_grad()
    def reconstruction_error(self, feats: torch.Tensor, pad: torch.Tensor | None = None,
                             trajectory: bool = False) -> torch.Tensor:
        """The motion In-distrib. metric: ``(N, T, 136)`` features -> ``(N,)`` mean per-joint position error
        (metres) of ``decode(mu(x))`` against ``x``, over the frames that ``pad (N, T)`` does not mark as
        padding. Joints come from ``feature_joints``: by default without the integrated path (pose, root
        tilt and height count; heading and travel do not), because a small velocity error integrates into a
        drift that grows with time and would swamp the pose; ``trajectory=True`` includes it."""
        if feats.dim() == 2:
            feats = feats[None]
        if feats.dim() != 3 or feats.shape[-1] != NUM_FEATURES or not 1 <= feats.shape[1] <= self.config.window:
            raise OohmgError(f"motion features must have shape (N, T <= {self.config.window}, {NUM_FEATURES}), "
                             f"got {tuple(feats.shape)}")
        if not torch.isfinite(feats).all():
            raise OohmgError("motion features contain NaN or infinite values")
        was = self.training
        self.eval()
        try:
            x = self.normalise(feats)
            mu, _ = self.encode(x, pad)
            rec = self.denormalise(self.generate(mu, x, torch.zeros_like(x, dtype=torch.bool), pad))
        finally:
            self.train(was)
        if pad is not None:  # padded frames: copy the input so they add no error and no integrated drift
            rec = torch.where(pad[..., None], feats, rec)
        fps = self.config.fps
        err = (feature_joints(rec, fps, trajectory) - feature_joints(feats, fps, trajectory)).norm(dim=-1).mean(-1)
        w = torch.ones_like(err) if pad is None else (~pad).to(err)
        return (err * w).sum(-1) / w.sum(-1)


# ------------------------------------------------------------------------------------------ long motions
def window_starts(T: int, window: int, overlap: int) -> list[int]:
    """First frames of the windows that cover ``T`` frames: a stride of ``window - overlap``, the last window
    flush with the end (so it may overlap its neighbour more). ``[0]`` when one window holds everything."""
    if T <= window:
        return [0]
    stride = window - overlap
    starts = list(range(0, T - window, stride)) + [T - window]
    return sorted(set(starts))


@torch.no_grad()
def complete_long(model: MaskedMotionModel, known: torch.Tensor, mask: torch.Tensor,
                  latent: torch.Tensor | None = None, overlap: int = 30,
                  carry: slice = slice(0, ROOT.stop)) -> torch.Tensor:
    """Complete a motion of any length window by window: ``known (N, T, 136)``, ``mask (N, T, 136)`` bool ->
    ``(N, T, 136)``. Time and memory grow linearly with ``T`` (one window of ``config.window`` frames at a
    time). A deviation of the kit: the paper gives no length (its motions fit one window).

    Each window after the first is conditioned on the frames already made, through the model's own
    mechanism: the first half of its ``overlap`` with them is given as known entries (``carry``: the body and the root
    tilt, what training reveals at a key; the prompt's own keys there win), so the window continues the
    motion instead of starting afresh. Over the overlap the two windows are then cross-faded (smoothstep weights), so
    that no feature -- the root velocities included, which are never given -- jumps at a border.
    ``latent (N, latent_dim)``: the same for every window (None: 0, the paper's inference).
    """
    N, T, F = known.shape
    W = model.config.window
    if not 0 < overlap < W:
        raise OohmgError(f"overlap must be in [1, {W - 1}], got {overlap}")
    z = known.new_zeros(N, model.config.latent_dim) if latent is None else latent.to(known)

    def one(k, m):
        x = model.normalise(k.to(model.feat_mean))
        return model.denormalise(model.generate(z, x, m.to(x.device))).to(known)

    was = model.training
    model.eval()
    try:
        out = known.new_zeros(N, T, F)
        made = 0                                   # frames [0, made) are generated
        for a in window_starts(T, W, overlap):
            b = min(a + W, T)
            k, m = known[:, a:b].clone(), mask[:, a:b].clone()
            o = made - a                           # frames of this window already made
            if o > 0:
                # Only the first half is given: the previous window never saw the keys past its end, and
                # frames given right up to a new key would have to jump onto it in one frame.
                given = torch.zeros_like(m)
                given[:, :max(1, o // 2), carry] = True
                given &= ~m
                k = torch.where(given, out[:, a:b], k)
                m = m | given
            new = one(k, m)
            if o > 0:
                new = torch.where(given, k, new)   # the given frames stay as made: no second version to blend
                w = torch.arange(1, o + 1, dtype=known.dtype) / (o + 1)
                w = smoothstep(w)[None, :, None]            # no kink where the fade starts or ends
                new[:, :o] = (1 - w) * out[:, a:made] + w * new[:, :o]
            out[:, a:b] = new
            made = b
    finally:
        model.train(was)
    return out


# ------------------------------------------------------------------------------------------------ loading
_CACHE: dict = {}


def _load(path, cls):
    from .train import read_weights
    key = str(path)
    if key not in _CACHE:
        w = read_weights(key)
        cfg = dict(w["config"] or {})
        for k in ("speeds", "val_clips"):
            if k in cfg:
                cfg[k] = tuple(cfg[k])
        model = cls(MotionConfig(**{k: v for k, v in cfg.items() if k in MotionConfig.__dataclass_fields__}))
        try:
            model.load_state_dict(w["model"])
        except RuntimeError as e:  # e.g. weights of the first lite model, whose generator had no key flags
            raise OohmgError(f"{key} does not fit this version of the motion model ({str(e).splitlines()[-1].strip()}); "
                             f"retrain it: {MADE_BY}") from None
        model.eval().requires_grad_(False)
        _CACHE[key] = model
    return _CACHE[key]


def load_motion_model(path: str | Path | None = None) -> MaskedMotionModel:
    """The shipped masked motion model (hash-checked, eval mode, frozen), or one saved by ``train_motion``."""
    return _load(path or MOTION_ASSET, MaskedMotionModel)


def load_motion_vae(path: str | Path | None = None) -> MotionVAE:
    """The shipped motion VAE of the In-distrib. metric (hash-checked, eval mode, frozen)."""
    return _load(path or VAE_ASSET, MotionVAE)


# Training and evaluation live in motion_train, which imports this module; they are re-exported here on
# first use (PEP 562) so that ``motion.train_motion`` and ``from oohmg_lite.motion import make_batch_fn``
# keep working without a circular import, and loading a model does not import the training code.
TRAINING = ("motion_sequences", "make_batch_fn", "motion_loss", "evaluate_completion", "evaluate_gaps",
            "mean_acceleration", "evaluate_vae", "train_motion")


def __getattr__(name: str):
    if name in TRAINING:
        from . import motion_train
        return getattr(motion_train, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(TRAINING))
