"""The pretrained motion model: a masked motion generator, and the unconditioned motion VAE of the metric.

Supplementary Sec. 1, "Pretrained motion generator":

    "the motion encoder takes in a motion with 6D-rotation representations and two tokens for mean and
    standard deviation. The predicted mean and standard of the encoder are used to sample latent code via
    the reparameterization trick. The motion generator takes the latent code and randomly masks motion as
    input to reconstruct the complete motion. [...] λ_KL is set as 1e-4 empirically. [...] During
    inference, the values of the latent code are set as 0."

and Sec. 2.6: "In-distrib. also uses reconstruction loss of a pretrained motion VAE [...] similar to the
architecture of ACTOR without condition input. The KL loss term is 1e-4."

**Motion representation** (``to_features`` / ``from_features``), ``F = 136`` numbers per frame:

    [0:126]   21 body joints, 6D ("rows"), relative to their parents
    [126:132] root orientation with its heading (yaw) removed, 6D: the tilt of the pelvis
    [132]     root height y, metres (so a jump leaves the ground)
    [133:135] root horizontal velocity (x, z) in the heading frame of the frame, metres / second
    [135]     heading (yaw) velocity, radians / second

The paper only says "6D-rotation representations"; a motion also moves through the world, so the kit
adds the root channels that the character-animation literature uses. Heading and horizontal position are
given as velocities in the body's own heading frame: the features do not change when a motion is turned
about y or moved over the floor, so a walk learnt facing one way works facing any way (the random yaw
augmentation this makes unnecessary), and ``from_features`` integrates them back into a path that travels.
Heading is the yaw of the pelvis's forward axis (+z); where that axis points straight up or down (lying
face down) it is ill-defined, but the round trip stays exact because the heading-free root orientation
absorbs whatever heading was chosen.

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
(8) Options measured against interpolation on that set (issue 10; none is in ``lite()`` because none
beats it at every gap, notebook 04 section 6): ``cubic_base`` (a Catmull-Rom base), ``residual_gate``
(the residual times ``key_bump``: exact keys, a smooth departure), ``lambda_residual`` (a penalty on the
residual, so it moves off the base only where that pays), ``p_vel`` (root velocities as a key channel).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from torch import nn

from .errors import OohmgError
from .nets import TransformerNet
from .rotations import (axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rotation_6d,
                        rotation_6d_to_matrix)
from .skeleton import NUM_BODY_JOINTS, NUM_JOINTS, PELVIS_HEIGHT, forward_kinematics, rest_joints

MOTION_ASSET = "motion/motion_lite.pt"
VAE_ASSET = "motion/motion_vae_lite.pt"
MADE_BY = "python -m oohmg_lite train motion --config lite"
VAE_MADE_BY = "python -m oohmg_lite train motion-vae --config lite"
LICENCE = "MIT (kit); trained on DeepMimic clips (zlib; CMU/SFU mocap)"

BODY = slice(0, 126)
ROOT = slice(126, 132)
HEIGHT = 132
VEL = slice(133, 135)
YAW_VEL = 135
NUM_FEATURES = 136
# Pelvis height of a pose standing on y = 0 is SOLE - (lowest joint's y, pelvis at the origin).
SOLE = PELVIS_HEIGHT + float(rest_joints()[:, 1].min() - rest_joints()[0, 1])


# ------------------------------------------------------------------------------------------ representation
def _yaw_matrix(psi: torch.Tensor) -> torch.Tensor:
    """``(...)`` angles -> ``(..., 3, 3)`` rotations about +y (maps +z to ``(sin psi, 0, cos psi)``)."""
    c, s = torch.cos(psi), torch.sin(psi)
    o, z = torch.ones_like(psi), torch.zeros_like(psi)
    return torch.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(psi.shape + (3, 3))


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def to_features(pose: torch.Tensor, trans: torch.Tensor, fps: float = 20.0) -> torch.Tensor:
    """``pose (..., T, 24, 3)`` axis-angle, ``trans (..., T, 3)`` -> ``(..., T, 136)`` features.

    Velocities are forward differences times ``fps``; the last frame repeats the one before it.
    """
    if not isinstance(pose, torch.Tensor) or pose.dim() < 3 or pose.shape[-2:] != (NUM_JOINTS, 3):
        raise OohmgError(f"pose must have shape (T, 24, 3), got {tuple(getattr(pose, 'shape', ()))}")
    if not isinstance(trans, torch.Tensor) or trans.shape != pose.shape[:-2] + (3,):
        raise OohmgError(f"trans must have shape {tuple(pose.shape[:-2]) + (3,)}, got "
                         f"{tuple(getattr(trans, 'shape', ()))}")
    if not (torch.isfinite(pose).all() and torch.isfinite(trans).all()):
        raise OohmgError("pose or trans contains NaN or infinite values")
    R = axis_angle_to_matrix(pose)
    Rroot = R[..., 0, :, :]
    fwd = Rroot[..., :, 2]
    psi = torch.atan2(fwd[..., 0], fwd[..., 2])                                     # (..., T)
    Ryaw = _yaw_matrix(psi)
    root_local = Ryaw.transpose(-1, -2) @ Rroot
    T = pose.shape[-3]
    if T > 1:
        d = trans[..., 1:, :] - trans[..., :-1, :]
        d = (Ryaw[..., :-1, :, :].transpose(-1, -2) @ d[..., None])[..., 0]
        vel = torch.cat([d, d[..., -1:, :]], -2)[..., [0, 2]] * fps
        dpsi = _wrap(psi[..., 1:] - psi[..., :-1])
        yaw_vel = torch.cat([dpsi, dpsi[..., -1:]], -1) * fps
    else:
        vel = trans.new_zeros(trans.shape[:-1] + (2,))
        yaw_vel = psi.new_zeros(psi.shape)
    body = matrix_to_rotation_6d(R[..., 1:22, :, :]).flatten(-2)
    return torch.cat([body, matrix_to_rotation_6d(root_local), trans[..., 1:2], vel, yaw_vel[..., None]], -1)


def from_features(feats: torch.Tensor, fps: float = 20.0, heading0: float | torch.Tensor = 0.0,
                  origin: tuple[float, float] | torch.Tensor = (0.0, 0.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """``(..., T, 136)`` -> ``pose (..., T, 24, 3)`` (hands at rest), ``trans (..., T, 3)``.

    Integrates the heading from ``heading0`` (radians) and the horizontal path from ``origin`` (x, z);
    ``to_features`` followed by this with the first frame's heading and position gives back the motion.
    """
    if not isinstance(feats, torch.Tensor) or feats.dim() < 2 or feats.shape[-1] != NUM_FEATURES:
        raise OohmgError(f"motion features must have shape (T, {NUM_FEATURES}), got "
                         f"{tuple(getattr(feats, 'shape', ()))}")
    heading0 = torch.as_tensor(heading0, dtype=feats.dtype)
    origin = torch.as_tensor(origin, dtype=feats.dtype)
    steps = feats[..., :-1, YAW_VEL] / fps
    psi = torch.cat([torch.zeros_like(feats[..., :1, YAW_VEL]), torch.cumsum(steps, -1)], -1)
    psi = psi + heading0[..., None]
    Ryaw = _yaw_matrix(psi)
    v = feats[..., VEL]
    v3 = torch.stack([v[..., 0], torch.zeros_like(v[..., 0]), v[..., 1]], -1)
    d = (Ryaw @ v3[..., None])[..., 0] / fps                                          # world steps
    xz = torch.cat([torch.zeros_like(d[..., :1, :]), torch.cumsum(d[..., :-1, :], -2)], -2)[..., [0, 2]]
    xz = xz + origin[..., None, :]
    trans = torch.stack([xz[..., 0], feats[..., HEIGHT], xz[..., 1]], -1)
    body = rotation_6d_to_matrix(feats[..., BODY].unflatten(-1, (NUM_BODY_JOINTS, 6)))
    root = Ryaw @ rotation_6d_to_matrix(feats[..., ROOT])
    eye = torch.eye(3, dtype=feats.dtype).expand(feats.shape[:-1] + (2, 3, 3))
    R = torch.cat([root[..., None, :, :], body, eye], -3)
    return matrix_to_axis_angle(R), trans


def feature_joints(feats: torch.Tensor, fps: float = 20.0, trajectory: bool = True) -> torch.Tensor:
    """``(..., T, 136)`` -> ``(..., T, 24, 3)`` joint positions. ``trajectory=False``: the pelvis stays above
    the origin at its height and the heading stays 0, so errors of the integrated path do not count."""
    if trajectory:
        pose, trans = from_features(feats, fps)
        return forward_kinematics(pose, trans)
    f = feats.clone()
    f[..., VEL] = 0
    f[..., YAW_VEL] = 0
    pose, trans = from_features(f, fps)
    return forward_kinematics(pose, trans)


def body_error(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-frame mean per-joint position error (metres) of the body alone (root at identity and the origin):
    ``(..., T, 136)`` x2 -> ``(..., T)``. What interpolating body poses can be compared on."""
    def joints(f):
        body = rotation_6d_to_matrix(f[..., BODY].unflatten(-1, (NUM_BODY_JOINTS, 6)))
        eye = torch.eye(3, dtype=f.dtype).expand(f.shape[:-1] + (1, 3, 3))
        return forward_kinematics(torch.cat([eye, body, eye, eye], -3))
    return (joints(a) - joints(b)).norm(dim=-1).mean(-1)


def standing_height(feats: torch.Tensor, root_known: torch.Tensor | None = None) -> torch.Tensor:
    """``(..., 136)`` features -> ``(...)`` the pelvis height (metres) at which the pose's lowest joint
    touches the floor, with the root's tilt where ``root_known (...)`` bool says it is known and upright
    elsewhere: what the legs say about the height, the generator's starting guess for it."""
    body = rotation_6d_to_matrix(feats[..., BODY].unflatten(-1, (NUM_BODY_JOINTS, 6)))
    eye = torch.eye(3, dtype=feats.dtype, device=feats.device).expand(feats.shape[:-1] + (3, 3))
    root = rotation_6d_to_matrix(feats[..., ROOT])
    if root_known is not None:
        root = torch.where(root_known[..., None, None], root, eye)
    else:
        root = eye
    R = torch.cat([root[..., None, :, :], body, eye[..., None, :, :].expand(feats.shape[:-1] + (2, 3, 3))], -3)
    return SOLE - forward_kinematics(R)[..., 1].min(-1).values


def _key_neighbours(known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``known (N, T, F)`` bool -> the last key at or before each frame (-1: none) and the first at or
    after it (T: none), ``(N, T, F)`` long each."""
    N, T, F = known.shape
    t = torch.arange(T, device=known.device)[None, :, None].expand(N, T, F)
    prev = torch.where(known, t, torch.full_like(t, -1)).cummax(1).values
    nxt = torch.where(known, t, torch.full_like(t, T)).flip(1).cummin(1).values.flip(1)
    return prev, nxt


def interpolate_known(x: torch.Tensor, known: torch.Tensor, cubic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Each feature interpolated in time between the frames where it is known, held before the first and
    after the last: ``x (N, T, F)``, ``known (N, T, F)`` bool -> ``(interp (N, T, F), defined (N, T, F)
    bool)``; ``defined`` is False (and ``interp`` 0) for a feature known at no frame of a sample.

    Linear by default; ``cubic``: a Catmull-Rom spline (cubic Hermite, each key's tangent the slope between
    its two neighbouring keys, one-sided at the ends), which passes through the same keys with a velocity
    continuous at them -- linear interpolation's kinks are acceleration spikes at every key.

    What the generator starts from (see ``MaskedMotionModel.generate``). Interpolated 6D rotations are
    rotations after ``rotation_6d_to_matrix``'s Gram-Schmidt, close to slerp for the gaps of a prompt; the
    interpolation is linear in the values, so it commutes with the normalisation."""
    N, T, F = x.shape
    t = torch.arange(T, device=x.device)[None, :, None].expand(N, T, F)
    prev, nxt = _key_neighbours(known)
    defined = (prev >= 0) | (nxt < T)
    a = torch.where(prev >= 0, prev, nxt).clamp(0, T - 1)
    b = torch.where(nxt < T, nxt, prev).clamp(0, T - 1)
    xa, xb = x.gather(1, a), x.gather(1, b)
    w = ((t - a) / (b - a).clamp(min=1)).clamp(0, 1).to(x.dtype)
    if not cubic:
        interp = xa + w * (xb - xa)
    else:
        # the keys before a and after b (a itself / b itself where there is none)
        before = torch.cat([torch.full_like(prev[:, :1], -1), prev[:, :-1]], 1)
        after = torch.cat([nxt[:, 1:], torch.full_like(nxt[:, :1], T)], 1)
        a0 = torch.where(before.gather(1, a) >= 0, before.gather(1, a), a).clamp(0, T - 1)
        b1 = torch.where(after.gather(1, b) < T, after.gather(1, b), b).clamp(0, T - 1)
        h = (b - a).to(x.dtype)
        slope = lambda i, j: (x.gather(1, j) - x.gather(1, i)) / (j - i).clamp(min=1).to(x.dtype)  # noqa: E731
        ma = torch.where(a0 < a, slope(a0, b), slope(a, b)) * h      # tangents, per unit of w
        mb = torch.where(b1 > b, slope(a, b1), slope(a, b)) * h
        w2, w3 = w * w, w * w * w
        interp = (2 * w3 - 3 * w2 + 1) * xa + (w3 - 2 * w2 + w) * ma + (3 * w2 - 2 * w3) * xb + (w3 - w2) * mb
    return torch.where(defined, interp, torch.zeros_like(x)), defined


def key_bump(frames: torch.Tensor, ramp: int = 10) -> torch.Tensor:
    """``(N, T)`` bool key frames -> ``(N, T)`` weights in [0, 1]: 0 at a key, rising (smoothstep, so with
    zero slope at the key) to 1 halfway to the next key, or ``ramp`` frames past the first / last one.
    The generator's residual is multiplied by it (``MotionConfig.residual_gate``): the keys stay exact and
    the motion leaves them smoothly; the model can only add between them. All ones where no frame is a key."""
    prev, nxt = _key_neighbours(frames[..., None])
    prev, nxt = prev[..., 0], nxt[..., 0]
    T = frames.shape[-1]
    t = torch.arange(T, device=frames.device).expand_as(prev)
    inner = (prev >= 0) & (nxt < T)
    d = torch.minimum(torch.where(prev >= 0, t - prev, T), torch.where(nxt < T, nxt - t, T)).to(torch.float32)
    half = torch.where(inner, (nxt - prev).to(torch.float32) / 2, torch.full_like(d, float(ramp)))
    s = (d / half.clamp(min=1)).clamp(0, 1)
    return torch.where(frames.any(-1, keepdim=True), s * s * (3 - 2 * s), torch.ones_like(s))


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
    fps: float = 20.0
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
    seed: int = 0

    @classmethod
    def paper(cls, vae: bool = False) -> "MotionConfig":
        return cls(vae=vae)

    @classmethod
    def lite(cls, vae: bool = False) -> "MotionConfig":
        """About 10-15 minutes on one busy CPU core; 2.4 MB of weights.

        The generator is regularised for 15 clips: five speeds (0.7-1.4x), dropout 0.15, weight decay,
        noisy key poses (text-generated poses are never exactly on the data), a velocity loss, and three
        whole clips held out (``val_clips``: each has a relative left in training -- dance_a, getup_facedown,
        kick and spin -- so the held-out error measures generalisation, not a motion never seen). The VAE
        keeps the settings it was shipped with (the time split)."""
        if vae:
            return cls(vae=True, hidden=128, layers=2, heads=4, latent_dim=32, steps=3000, batch_size=16,
                       lr=5e-4, p_zero_latent=0.0, key_weight=1.0, min_len=16)
        return cls(hidden=128, layers=2, heads=4, latent_dim=32, steps=4000, batch_size=16, lr=5e-4,
                   dropout=0.15, weight_decay=0.01, p_zero_latent=0.1, key_weight=4.0, min_len=8,
                   speeds=(0.7, 0.85, 1.0, 1.2, 1.4), val_clips=("dance_b", "getup_faceup", "spinkick"),
                   input_noise=0.05, lambda_vel=1.0, p_dense=0.4, p_root_tilted=1.0)

    @classmethod
    def quick(cls, vae: bool = False) -> "MotionConfig":
        """Seconds: for tests and smoke runs."""
        return replace(cls.lite(vae), hidden=32, layers=1, heads=2, latent_dim=16, steps=60, batch_size=16)


# -------------------------------------------------------------------------------------------------- models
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

    key_flags = 2  # extra generator inputs per frame: body known, root known

    def __init__(self, config: MotionConfig | None = None):
        super().__init__()
        self.config = c = config or MotionConfig.lite()
        self.encoder = TransformerNet(NUM_FEATURES, c.latent_dim, c.hidden, c.layers, c.heads, c.dropout,
                                      max_len=c.window)
        self.dist_tokens = nn.Parameter(0.02 * torch.randn(2, c.hidden))
        self.generator = TransformerNet(NUM_FEATURES + self.key_flags, NUM_FEATURES, c.hidden, c.layers,
                                        c.heads, c.dropout, max_len=c.window)
        self.latent_proj = nn.Linear(c.latent_dim, c.hidden)
        self.mask_token = nn.Parameter(torch.zeros(NUM_FEATURES))
        self.register_buffer("feat_mean", torch.zeros(NUM_FEATURES))
        self.register_buffer("feat_std", torch.ones(NUM_FEATURES))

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
        res = self.generator(torch.cat([x_in, flags], -1), prefix=self.latent_proj(z)[:, None], pad_mask=pad)[:, 1:]
        if self.config.residual_gate:  # the given channels stay exact at their keys and leave them smoothly
            g = key_bump(known[..., BODY].any(-1)).to(res.dtype)[..., None]
            gate = torch.ones_like(res)
            gate[..., :ROOT.stop] = torch.where(defined[..., :ROOT.stop], g, torch.ones_like(g))
            res = res * gate
        out = base + res   # base is 0 where nothing is known: predicted outright there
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
        none), unless ``with_root=False``; a ``(21, 3)`` pose gives the body only.
        """
        if not isinstance(frames, dict) or not frames:
            raise OohmgError("frames must be a non-empty dict {frame index: pose}")
        T = int(T)
        if not 1 <= T <= self.config.window:
            raise OohmgError(f"the motion model completes 1 to {self.config.window} frames, got T={T}")
        known = torch.zeros(T, NUM_FEATURES)
        mask = torch.zeros(T, NUM_FEATURES, dtype=torch.bool)
        for t, p in frames.items():
            if not isinstance(t, int) or not 0 <= t < T:
                raise OohmgError(f"key frame index {t!r} is outside 0..{T - 1}")
            p = torch.as_tensor(p, dtype=torch.float32)
            if p.shape == (NUM_BODY_JOINTS, 3):
                p, root = torch.cat([p.new_zeros(1, 3), p, p.new_zeros(2, 3)]), False
            elif p.shape == (NUM_JOINTS, 3):
                root = with_root
            else:
                raise OohmgError(f"key pose at frame {t} must have shape (24, 3) or (21, 3), got {tuple(p.shape)}")
            known[t] = to_features(p[None], torch.zeros(1, 3), self.config.fps)[0]
            mask[t, BODY] = True
            mask[t, ROOT] = root
        return from_features(self.complete(known, mask, paste_known=paste_known), self.config.fps)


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
                w = (w * w * (3 - 2 * w))[None, :, None]    # smoothstep: no kink where the fade starts or ends
                new[:, :o] = (1 - w) * out[:, a:made] + w * new[:, :o]
            out[:, a:b] = new
            made = b
    finally:
        model.train(was)
    return out


def frame_mask_to_features(frame_mask: torch.Tensor, root: bool = True) -> torch.Tensor:
    """``(..., T)`` bool known frames -> ``(..., T, 136)`` bool: body (and root orientation) entries known."""
    m = torch.zeros(frame_mask.shape + (NUM_FEATURES,), dtype=torch.bool, device=frame_mask.device)
    m[..., BODY] = frame_mask[..., None]
    if root:
        m[..., ROOT] = frame_mask[..., None]
    return m


class MotionVAE(MaskedMotionModel):
    """ACTOR-like motion VAE without conditions (supplementary Sec. 2.6): the same encoder, and a decoder
    that sees only the latent and the frames' positions (the generator with every frame masked)."""

    key_flags = 0  # the decoder sees no keys: nothing to interpolate, nothing to flag

    def __init__(self, config: MotionConfig | None = None):
        super().__init__(config or MotionConfig.lite(vae=True))

    def generate(self, z, x, known, pad=None, return_residual=False):
        x_in = torch.where(known, x, self.mask_token.to(x.dtype))
        out = self.generator(x_in, prefix=self.latent_proj(z)[:, None], pad_mask=pad)[:, 1:]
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


# ----------------------------------------------------------------------------------------------- data
def motion_sequences(config: MotionConfig, clips=None) -> dict[str, list[torch.Tensor]]:
    """Feature sequences for training and validation: ``{"train": [(T_i, 136)], "val": [...], "names":
    [...], "val_names": [...]}``.

    Every clip and its mirror (``data.mirror_clip``) at each speed of ``config.speeds`` (resampled with
    ``data.resample``, then read at ``config.fps``). Validation:

    - ``config.val_clips`` names whole clips to hold out: they and their mirrors are left out of training
      (a mirror is the same motion: keeping it would leak), and validation gets them at speed 1 in
      windows of up to ``window`` frames (stride half a window, the last one flush with the end).
    - otherwise each sequence is split in time, its last ``val_fraction`` held out (segments of 7-30
      frames, where interpolating the keys is nearly exact: a weak test of generalisation).
    """
    from . import data
    clips = data.load_clips() if clips is None else list(clips)
    held = set(config.val_clips)
    missing = held - {c.name for c in clips}
    if missing:
        raise OohmgError(f"val_clips {sorted(missing)} are not among the clips {[c.name for c in clips]}")
    out = {"train": [], "val": [], "names": [], "val_names": []}
    W = config.window
    for c in clips:
        for cc in (c, data.mirror_clip(c)):
            if c.name in held:
                r = data.resample(cc, config.fps)
                f = to_features(r.pose, r.trans, config.fps)
                starts = sorted(set(range(0, max(1, len(f) - W), W // 2)) | {max(0, len(f) - W)})
                out["val"] += [f[a:a + W] for a in starts]
                out["val_names"] += [f"{cc.name}[{a}:{a + W}]" for a in starts]
                continue
            for s in config.speeds:
                r = data.resample(cc, config.fps / s)
                f = to_features(r.pose, r.trans, config.fps)
                cut = len(f) if held else max(2, int(round(len(f) * (1 - config.val_fraction))))
                out["train"].append(f[:cut])
                out["names"].append(f"{cc.name}@{s}")
                if not held:
                    out["val"].append(f[cut:])
                    out["val_names"].append(f"{cc.name}@{s}[{cut}:]")
    return out


def make_batch_fn(seqs: list[torch.Tensor], config: MotionConfig):
    """``batch_fn(step, B, generator) -> {"x", "pad", "known", "zero_latent"}`` for ``train.fit``: random
    crops of 16..60 frames (padded to ``window``), and random key-frame masks."""
    W = config.window
    lens = torch.tensor([len(s) for s in seqs])
    weights = lens.float()
    # R[1, 1] of the heading-free root: cos of the pelvis's tilt from upright
    upright = [rotation_6d_to_matrix(s[:, ROOT])[:, 1, 1] > math.cos(math.pi / 4) for s in seqs]

    def batch_fn(step: int, B: int, gen: torch.Generator) -> dict:
        x = torch.zeros(B, W, NUM_FEATURES)
        pad = torch.ones(B, W, dtype=torch.bool)
        frames = torch.zeros(B, W, dtype=torch.bool)
        root = torch.rand(B, generator=gen) < config.p_root
        idx = torch.multinomial(weights, B, replacement=True, generator=gen)
        for b in range(B):
            s = seqs[int(idx[b])]
            hi = min(W, len(s))
            lo = min(config.min_len, hi)
            L = hi if torch.rand(1, generator=gen) < 0.5 else int(torch.randint(lo, hi + 1, (1,), generator=gen))
            start = int(torch.randint(0, len(s) - L + 1, (1,), generator=gen))
            x[b, :L] = s[start:start + L]
            pad[b, :L] = False
            if torch.rand(1, generator=gen) < config.p_dense:
                # dense keys too, so that the residual to the interpolation shrinks as the keys close in
                g = int(torch.randint(2, config.max_dense_gap + 1, (1,), generator=gen))
                keys = torch.arange(int(torch.randint(0, g, (1,), generator=gen)) % L, L, g)
            else:
                k = int(torch.randint(1, config.max_keys + 1, (1,), generator=gen))
                keys = torch.randperm(L, generator=gen)[:k]
            frames[b, keys] = True
            if torch.rand(1, generator=gen) < config.p_first:
                frames[b, 0] = True
            # Body-only keys (every text-generated pose) should read as upright unless the body says
            # otherwise: a tilted root is revealed more often, so a hidden one mostly means upright.
            if not bool(upright[int(idx[b])][start:start + L][frames[b, :L]].all()):
                root[b] = torch.rand(1, generator=gen) < config.p_root_tilted
        known = frame_mask_to_features(frames, root=False)
        known[..., ROOT] = frames[..., None] & root[:, None, None]
        if config.p_vel > 0:  # drawn only when used, so the batches of older configs stay the same
            vel = torch.rand(B, generator=gen) < config.p_vel
            known[..., VEL.start:YAW_VEL + 1] = frames[..., None] & vel[:, None, None]
        zero = torch.rand(B, generator=gen) < config.p_zero_latent
        # Trim to the longest crop: the padding past it would only cost attention time.
        n = int((~pad).sum(1).max())
        return {"x": x[:, :n], "pad": pad[:, :n], "known": known[:, :n], "zero_latent": zero}

    return batch_fn


def motion_loss(model: nn.Module, batch: dict, lambda_kl: float, key_weight: float = 1.0,
                lambda_vel: float = 0.0, input_noise: float = 0.0,
                lambda_residual: float = 0.0) -> tuple[torch.Tensor, dict]:
    """Weighted MSE over the real frames (normalised units; key frames count ``key_weight`` times, so
    that the motion passes through its prompt) + ``lambda_vel`` * MSE of the frame-to-frame differences
    (a jittery motion can sit close to every frame and still move wrongly between them) + ``lambda_kl``
    * KL(q(z|x) || N(0, I)). ``input_noise``: see ``MaskedMotionModel.forward``."""
    inner = model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model
    x = inner.normalise(batch["x"])
    if input_noise > 0:
        out = model(x, batch["known"], batch["pad"], batch["zero_latent"], input_noise=input_noise)
    else:
        out = model(x, batch["known"], batch["pad"], batch["zero_latent"])
    real = (~batch["pad"]).to(x)
    w = real * (1 + (key_weight - 1) * batch["known"].any(-1).to(x))
    rec = (((out["pred"] - x) ** 2).mean(-1) * w).sum() / w.sum()
    mu, logvar = out["mu"], out["logvar"]
    kl = (0.5 * (mu ** 2 + logvar.exp() - 1 - logvar)).sum(-1).mean()
    logs = {"rec": rec.detach(), "kl": kl.detach()}
    loss = rec + lambda_kl * kl
    if lambda_vel > 0:
        dp, dx = out["pred"].diff(dim=1), x.diff(dim=1)
        wv = real[:, 1:] * real[:, :-1]
        vel = (((dp - dx) ** 2).mean(-1) * wv).sum() / wv.sum().clamp(min=1)
        loss = loss + lambda_vel * vel
        logs["vel"] = vel.detach()
    if lambda_residual > 0:  # the body's residual to the base: worth paying only where it lowers the error
        r = ((out["residual"][..., :ROOT.stop] ** 2).mean(-1) * real).sum() / real.sum()
        loss = loss + lambda_residual * r
        logs["residual"] = r.detach()
    return loss, logs


# ------------------------------------------------------------------------------------------ evaluation
def _interpolate_keys(target: torch.Tensor, keys: list[int]) -> torch.Tensor:
    """Body features interpolated linearly between key frames (held before the first and after the last):
    the Interpolation baseline, for comparison. ``(T, 136)`` -> ``(T, 136)``."""
    T = len(target)
    out = target.clone()
    ks = sorted(keys)
    for t in range(T):
        if t <= ks[0]:
            out[t] = target[ks[0]]
        elif t >= ks[-1]:
            out[t] = target[ks[-1]]
        else:
            j = max(i for i in range(len(ks)) if ks[i] <= t)
            a, b = ks[j], ks[j + 1]
            w = (t - a) / (b - a)
            out[t] = (1 - w) * target[a] + w * target[b]
    return out


@torch.no_grad()
def evaluate_completion(model: MaskedMotionModel, seqs: list[torch.Tensor], n_keys: int = 3,
                        min_len: int = 8, gap: int | None = None) -> dict:
    """Complete each sequence (cropped to ``window``) from ``n_keys`` evenly spaced key frames (first and
    last included) -- or, with ``gap``, from a key every ``gap`` frames and the last one -- with latent 0.
    Returns mean per-joint body position errors in metres: ``key`` at the key frames, ``other`` at the
    rest, and ``interp_other`` for linear interpolation of the key poses."""
    key_err, other_err, interp_err = [], [], []
    for s in seqs:
        s = s[: model.config.window]
        T = len(s)
        if T < min_len:
            continue
        if gap is not None:
            keys = sorted(set(range(0, T, int(gap))) | {T - 1})
        else:
            keys = sorted({int(round(i * (T - 1) / (n_keys - 1))) for i in range(n_keys)})
        fm = torch.zeros(T, dtype=torch.bool)
        fm[keys] = True
        pred = model.complete(s, fm)
        e = body_error(pred, s)
        key_err.append(e[fm])
        other_err.append(e[~fm])
        interp_err.append(body_error(_interpolate_keys(s, keys), s)[~fm])
    cat = lambda xs: float(torch.cat(xs).mean()) if xs else float("nan")  # noqa: E731
    return {"key": cat(key_err), "other": cat(other_err), "interp_other": cat(interp_err),
            "sequences": len(key_err)}


@torch.no_grad()
def evaluate_gaps(model: MaskedMotionModel, seqs: list[torch.Tensor], gaps=(5, 10, 20, 30)) -> dict:
    """``{"gap<g>": evaluate_completion(..., gap=g)}``: completion against interpolation as keys thin out."""
    return {f"gap{g}": evaluate_completion(model, seqs, gap=g) for g in gaps}


def mean_acceleration(pose: torch.Tensor, trans: torch.Tensor, fps: float = 20.0) -> float:
    """Mean joint acceleration (m/s^2) of a motion ``pose (T, 24, 3)``, ``trans (T, 3)``: second
    differences of the world joints. Jitter shows up here (real mocap: ~11-14 m/s^2 at 20 fps)."""
    j = forward_kinematics(pose, trans)
    if len(j) < 3:
        raise OohmgError(f"mean_acceleration needs at least 3 frames, got {len(j)}")
    return float(((j[2:] - 2 * j[1:-1] + j[:-2]) * fps * fps).norm(dim=-1).mean())


@torch.no_grad()
def evaluate_vae(model: MotionVAE, seqs: list[torch.Tensor], min_len: int = 16) -> float:
    """Mean ``reconstruction_error`` (metres) over the sequences (cropped to ``window``)."""
    errs = [float(model.reconstruction_error(s[: model.config.window][None]))
            for s in seqs if len(s) >= min_len]
    return sum(errs) / max(1, len(errs))


# ------------------------------------------------------------------------------------------- training
def train_motion(config: MotionConfig | None = None, quick: bool = False, out: str | Path | None = None,
                 vae: bool = False, progress: bool = True, ckpt_path: str | Path | None = None,
                 register: bool = False, clips=None) -> MaskedMotionModel:
    """Train the masked motion model (or, with ``vae`` / ``config.vae``, the motion VAE) with ``train.fit``
    (runs under ``torchrun``). Saves to ``out`` with the held-out errors in the metadata; with
    ``register`` the file (inside ``assets/``) is recorded in the manifest."""
    from . import train
    vae = vae or (config is not None and config.vae)
    config = MotionConfig.quick(vae) if quick else replace(config or MotionConfig.lite(vae), vae=vae)
    seqs = motion_sequences(config, clips)
    torch.manual_seed(config.seed)
    model = (MotionVAE if vae else MaskedMotionModel)(config)
    model.set_normalisation(torch.cat(seqs["train"]))
    hist = train.fit(model, make_batch_fn(seqs["train"], config),
                     lambda m, b: motion_loss(m, b, config.lambda_kl, config.key_weight, config.lambda_vel,
                                              config.input_noise, config.lambda_residual),
                     steps=config.steps, lr=config.lr, batch_size=config.batch_size, grad_clip=1.0,
                     weight_decay=config.weight_decay,
                     ckpt_path=ckpt_path, config=config, progress=progress, seed=config.seed,
                     log_every=max(1, min(50, config.steps // 20)),
                     desc="motion-vae" if vae else "motion")
    model.eval()
    model.history = hist
    if train.is_main():
        if vae:
            held = {"train_recon_m": evaluate_vae(model, seqs["train"]),
                    "val_recon_m": evaluate_vae(model, seqs["val"])}
        else:
            tr, va = evaluate_completion(model, seqs["train"]), evaluate_completion(model, seqs["val"])
            held = {"train_3keys": tr, "val_3keys": va, "val_gaps": evaluate_gaps(model, seqs["val"]),
                    "metric": "mean per-joint body position error (m), latent 0; interp_other: linear "
                              "interpolation of the keys"}
        model.held_out = held
        if out is not None:
            split = (f"whole clips {', '.join(config.val_clips)} and their mirrors, at speed 1"
                     if config.val_clips else f"last {config.val_fraction:.0%} of every clip")
            meta = {"steps": config.steps, "final_loss": hist["loss"][-1] if hist["loss"] else None,
                    "held_out": held, "val_split": split}
            train.save_weights(model, out, config, **meta)
            if register:
                from .assets import assets_dir, register_asset
                name = Path(out).resolve().relative_to(assets_dir().resolve()).as_posix()
                register_asset(name, made_by=VAE_MADE_BY if vae else MADE_BY, licence=LICENCE,
                               config=train.as_plain(config), **meta)
    return model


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
