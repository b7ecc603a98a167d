"""Poses to caption: one hand-built pose per concept, jittered variants, and poses within joint limits.

The teacher's training set (``teacher_train.build_poses``) and the pose prior's (``prior``) are drawn
here: ``example_pose(concept)`` (a hand-made ``(24, 3)`` axis-angle pose for each concept of
``posecodes.CONCEPTS``), ``concept_poses`` (jittered variants) and ``random_pose_within_limits`` (poses
sampled within per-joint Euler ranges, ``JOINT_LIMITS``). ``coerce_rng`` is the kit's one way to take a
seed or a generator.

A joint's rotation is written as a sequence of turns about its *own* (intrinsic) axes, in degrees:
"z-55 x90" = first -55 deg about z, then 90 deg about the new x. Signs in the kit's frame (checked by
FK in the tests): the rest pose is a T-pose with the left arm along +x, so a left shoulder turns about
z to lower (-) or raise (+) the arm and about y to bring it forward (-); a hip flexes (thigh forward)
about -x, a knee bends about +x, the spine bends forward about +x and leans left about -z. Poses given
for the left side are mirrored to the right (``symmetric`` in ``_POSE_SPECS``), mirror concepts come
from ``mirror_pose``.
"""
from __future__ import annotations

import math
import random

import numpy as np
import torch

from .errors import OohmgError
from .posecodes import CONCEPTS
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle
from .skeleton import JOINT_INDEX, MIRROR, NUM_JOINTS, mirror_pose

_J = JOINT_INDEX


def coerce_rng(rng, to: type = np.random.Generator):
    """A seed or a generator -> a generator of type ``to`` (``np.random.Generator`` or ``random.Random``).

    One of type ``to`` is returned as it is; one of the other type seeds the new one with one draw of its
    own stream (so the caller's stream moves on); an int seeds it directly; None (a fresh, unseeded
    generator) only where a numpy Generator is asked for.
    """
    if to not in (np.random.Generator, random.Random):
        raise OohmgError(f"coerce_rng makes a np.random.Generator or a random.Random, not {to!r}")
    if isinstance(rng, to):
        return rng
    if isinstance(rng, np.random.Generator):
        return random.Random(int(rng.integers(0, 2 ** 63 - 1)))
    if isinstance(rng, random.Random):
        return np.random.default_rng(rng.getrandbits(64))
    if isinstance(rng, (int, np.integer)):
        return random.Random(int(rng)) if to is random.Random else np.random.default_rng(rng)
    if rng is None and to is np.random.Generator:
        return np.random.default_rng()
    raise OohmgError(f"rng must be a random.Random, a numpy Generator or an int seed, got {type(rng).__name__}")


_ARMS_DOWN = {"left_shoulder": "z-75", "left_elbow": "y-10"}
_POSE_SPECS = {
    "neutral stand": (True, {"left_shoulder": "z-82", "left_elbow": "y-8"}),
    "arms up": (True, {"left_shoulder": "z80"}),
    "left arm up": (False, {"left_shoulder": "z80", "right_shoulder": "z75", "right_elbow": "y10"}),
    "arms out": (True, {"left_shoulder": "z-3"}),
    "arms forward": (True, {"left_shoulder": "y-85"}),
    "hands on hips": (True, {"left_shoulder": "z-53 x90", "left_elbow": "y-105"}),
    "hands on head": (True, {"left_shoulder": "z40 x-90", "left_elbow": "y-135"}),
    "arms crossed": (True, {"left_collar": "y-20", "left_shoulder": "y-95 z-30", "left_elbow": "y-90"}),
    "squat": (True, {"left_hip": "x-115", "left_knee": "x135", "left_ankle": "x-15", "spine1": "x20",
                     **_ARMS_DOWN}),
    "sit": (True, {"left_hip": "x-90", "left_knee": "x90", **_ARMS_DOWN}),
    "kneel": (True, {"left_knee": "x95", "left_ankle": "x30", **_ARMS_DOWN}),
    "lunge": (False, {"left_hip": "x-70", "left_knee": "x70", "right_hip": "x55", "right_knee": "x5",
                      "left_shoulder": "z-75", "right_shoulder": "z75"}),
    "stand on left leg": (False, {"right_hip": "x-60", "right_knee": "x90", "left_shoulder": "z-60",
                                  "right_shoulder": "z60"}),
    "left front kick": (False, {"left_hip": "x-90", "left_knee": "x5", "left_ankle": "x-20",
                                "left_shoulder": "z-70 x-30", "left_elbow": "y-125",
                                "right_shoulder": "z70 x30", "right_elbow": "y125"}),
    "bend forward": (True, {"pelvis": "x40", "left_hip": "x-40", "spine1": "x10", "spine2": "x10",
                            "spine3": "x10", "left_shoulder": "z-75 y-55"}),
    "touch toes": (True, {"pelvis": "x85", "left_hip": "x-85", "spine1": "x15", "spine2": "x15",
                          "spine3": "x15", "left_shoulder": "z-10 y-90"}),
    "lean back": (True, {"spine1": "x-12", "spine2": "x-12", "spine3": "x-12", "neck": "x15", **_ARMS_DOWN}),
    "lean left": (True, {"spine1": "z-14", "spine2": "z-14", "spine3": "z-14", **_ARMS_DOWN}),
    "stride": (False, {"left_hip": "x-22", "left_knee": "x8", "right_hip": "x18", "right_knee": "x20",
                       "left_shoulder": "z-75 y20", "right_shoulder": "z75 y20"}),
    "star": (True, {"left_shoulder": "z40", "left_hip": "z22"}),
    "left punch": (False, {"left_shoulder": "y-88", "right_shoulder": "z70 x30", "right_elbow": "y125",
                           "spine1": "y-10", "spine2": "y-10"}),
}
_MIRRORED = {"right arm up": "left arm up", "stand on right leg": "stand on left leg",
             "right front kick": "left front kick", "lean right": "lean left", "right punch": "left punch"}
_AXIS = {"x": 0, "y": 1, "z": 2}


def _spec_rotation(spec: str) -> torch.Tensor:
    """"z-55 x90" -> ``(3, 3)``: turns about the joint's own axes, applied left to right."""
    R = torch.eye(3, dtype=torch.float64)
    for tok in spec.split():
        v = torch.zeros(3, dtype=torch.float64)
        v[_AXIS[tok[0]]] = math.radians(float(tok[1:]))
        R = R @ axis_angle_to_matrix(v)
    return R


def _pose_from_spec(symmetric: bool, spec: dict) -> torch.Tensor:
    pose = torch.zeros(NUM_JOINTS, 3, dtype=torch.float64)
    for name, s in spec.items():
        pose[_J[name]] = matrix_to_axis_angle(_spec_rotation(s))
        if symmetric and name.startswith("left_"):
            aa = pose[_J[name]].clone()
            pose[MIRROR[_J[name]]] = torch.stack([aa[0], -aa[1], -aa[2]])
    return pose.float()


def example_pose(concept: str) -> torch.Tensor:
    """The hand-built ``(24, 3)`` axis-angle pose of a concept (root at identity, facing +z)."""
    if concept in _MIRRORED:
        return mirror_pose(example_pose(_MIRRORED[concept]))
    if concept not in _POSE_SPECS:
        raise OohmgError(f"no example pose for {concept!r}; choose one of {CONCEPTS}")
    return _pose_from_spec(*_POSE_SPECS[concept])


# Concepts that constrain only the legs or the trunk: their jittered variants may borrow the arms of an
# arm concept, so the teacher also sees combinations ("squatting with both arms raised").
_LOWER = ["squat", "kneel", "lunge", "stand on left leg", "stand on right leg", "stride", "sit",
          "lean back", "lean left", "lean right", "bend forward"]
_ARMS = ["arms up", "left arm up", "right arm up", "arms out", "arms forward", "hands on hips",
         "hands on head", "arms crossed", "left punch", "right punch"]
_ARM_JOINTS = [_J[n] for n in ("left_collar", "right_collar", "left_shoulder", "right_shoulder",
                                "left_elbow", "right_elbow", "left_wrist", "right_wrist")]

def _compose(R: torch.Tensor, aa: torch.Tensor) -> torch.Tensor:
    """Local rotations ``(..., 24, 3)`` axis-angle composed with small turns ``aa``: R @ exp(aa)."""
    return matrix_to_axis_angle(axis_angle_to_matrix(R.double()) @ axis_angle_to_matrix(aa.double())).float()


def _with_yaw(pose: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Turn whole poses ``(N, 24, 3)`` about world y by ``yaw`` ``(N,)`` radians (world-frame turn)."""
    ry = torch.zeros(len(yaw), 3, dtype=torch.float64)
    ry[:, 1] = yaw.double()
    root = axis_angle_to_matrix(ry) @ axis_angle_to_matrix(pose[:, 0].double())
    out = pose.clone()
    out[:, 0] = matrix_to_axis_angle(root).float()
    return out


def concept_poses(n_per_concept: int, rng=0, jitter_deg: float = 5.0, mix_arms: float = 0.4,
                  yaw: bool = True) -> tuple[torch.Tensor, list[str]]:
    """Jittered variants of every concept's example pose, for the teacher's training set.

    Returns ``(len(CONCEPTS) * n_per_concept, 24, 3)`` axis-angle poses and the concept each came from.
    Every joint gets a random turn of ``jitter_deg`` (std, per axis); the root a random yaw; with
    probability ``mix_arms`` a leg/trunk concept takes the arms of a random arm concept.
    """
    if n_per_concept < 1:
        raise OohmgError(f"n_per_concept must be >= 1, got {n_per_concept}")
    g = coerce_rng(rng)
    base = {c: example_pose(c) for c in CONCEPTS}
    poses, labels = [], []
    for c in CONCEPTS:
        p = base[c].expand(n_per_concept, NUM_JOINTS, 3).clone()
        if c in _LOWER:
            mix = np.flatnonzero(g.random(n_per_concept) < mix_arms)
            for i in mix:
                p[i, _ARM_JOINTS] = base[_ARMS[g.integers(len(_ARMS))]][_ARM_JOINTS]
        poses.append(p)
        labels += [c] * n_per_concept
    pose = torch.cat(poses)
    noise = torch.from_numpy(g.normal(0.0, math.radians(jitter_deg), pose.shape))
    noise[:, 0] = 0.0
    noise[:, 22:] = 0.0  # the hands carry no joint the codes or the renders depend on
    pose = _compose(pose, noise)
    if yaw:
        pose = _with_yaw(pose, torch.from_numpy(g.uniform(-math.pi, math.pi, len(pose))))
    return pose, labels


# Per-joint ranges of extrinsic Euler angles (degrees; applied z, then y, then x, in the parent frame)
# for the left side and the spine; the right side mirrors them. Wide but plausible.
JOINT_LIMITS = {
    "left_hip": ((-110, 30), (-30, 40), (-15, 45)),
    "left_knee": ((0, 140), (0, 0), (0, 0)),
    "left_ankle": ((-30, 30), (-10, 10), (-15, 15)),
    "spine1": ((-15, 35), (-20, 20), (-15, 15)),
    "spine2": ((-10, 25), (-15, 15), (-10, 10)),
    "spine3": ((-10, 20), (-15, 15), (-10, 10)),
    "neck": ((-30, 35), (-50, 50), (-20, 20)),
    "head": ((-20, 20), (-20, 20), (-15, 15)),
    "left_collar": ((-5, 5), (-15, 10), (-10, 20)),
    "left_shoulder": ((-60, 60), (-100, 40), (-85, 90)),
    "left_elbow": ((-10, 10), (-140, 0), (-10, 10)),
    "left_wrist": ((-30, 30), (-20, 20), (-40, 40)),
}


def _euler_zyx(ang: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` degrees (x, y, z) -> ``(..., 3)`` axis-angle of Rx @ Ry @ Rz."""
    rad = torch.deg2rad(ang.double())
    Rs = []
    for k in range(3):
        v = torch.zeros_like(rad)
        v[..., k] = rad[..., k]
        Rs.append(axis_angle_to_matrix(v))
    return matrix_to_axis_angle(Rs[0] @ Rs[1] @ Rs[2]).float()


def random_pose_within_limits(rng, n: int, concept_frac: float = 0.25) -> torch.Tensor:
    """``(n, 24, 3)`` axis-angle poses: each joint uniform within ``JOINT_LIMITS``, a random root yaw.

    A fraction ``concept_frac`` of them are jittered concept poses (``concept_poses``), so that every
    concept appears even though uniform sampling rarely crosses the arms or stands on one leg.
    """
    if n < 1:
        raise OohmgError(f"n must be >= 1, got {n}")
    g = coerce_rng(rng)
    ang = torch.zeros(n, NUM_JOINTS, 3, dtype=torch.float64)
    for name, ranges in JOINT_LIMITS.items():
        lo = torch.tensor([r[0] for r in ranges], dtype=torch.float64)
        hi = torch.tensor([r[1] for r in ranges], dtype=torch.float64)
        a = lo + (hi - lo) * torch.from_numpy(g.random((n, 3)))
        ang[:, _J[name]] = a
        if name.startswith("left_"):
            ang[:, MIRROR[_J[name]]] = a * torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)
    pose = _with_yaw(_euler_zyx(ang), torch.from_numpy(g.uniform(-math.pi, math.pi, n)))
    k = int(round(concept_frac * n))
    if k:
        cp, _ = concept_poses(-(-k // len(CONCEPTS)), g)
        pick = torch.from_numpy(g.choice(len(cp), k, replace=False))
        where = torch.from_numpy(g.choice(n, k, replace=False))
        pose[where] = cp[pick]
    return pose
