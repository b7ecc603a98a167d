"""Posecodes and concepts: what a pose shows, measured from its joint positions.

The first two steps of PoseScript's automatic captioning (Delmas et al., ECCV 2022), re-written for the
kit; the captioner (``captions``) turns their output into sentences, and the kit's notebooks and
evaluations use the concepts to grade poses ("does the pose show the concept?").

1. **posecodes** (``posecodes``): continuous measures of the joints (elbow angle, hand height relative to
   the head, torso tilt, ...) and categorical codes made from them by thresholds ("left elbow bent").
2. **concepts** (``concepts``, ``concept_matrix``): the 26 named poses the kit's teacher must understand
   (``CONCEPTS``: "squat", "left punch", ...), each a rule over posecodes.

Frames. Joints come in the kit's frame (metres, y up, body facing +z, +x the body's left). The codes use
a **body frame**: heights and leaning are measured against gravity (world y, from the lowest joint as
the ground), while left / right / forward come from the body's horizontal heading (the hip axis), so
turning the whole body about y leaves every code unchanged. Left and right are always the body's own.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from .errors import OohmgError
from .skeleton import JOINT_INDEX, NUM_JOINTS, rest_joints

CONCEPTS = [
    "arms up", "left arm up", "right arm up", "arms out", "arms forward", "hands on hips",
    "hands on head", "arms crossed", "squat", "kneel", "lunge", "stand on left leg",
    "stand on right leg", "left front kick", "right front kick", "bend forward", "touch toes",
    "lean back", "lean left", "lean right", "stride", "sit", "neutral stand", "star", "left punch",
    "right punch",
]

_J = JOINT_INDEX
# Height of the pelvis above the lowest joint (the foot) when standing in the rest pose: "standing" = 1.
_REST = rest_joints().numpy()
STAND_PELVIS_HEIGHT = float(_REST[0, 1] - _REST[:, 1].min())


# ----------------------------------------------------------------------------------------------------
# 1. Posecodes
# ----------------------------------------------------------------------------------------------------

def as_joints(joints) -> tuple[np.ndarray, tuple]:
    """Any ``(..., 24, 3)`` tensor / array -> ``(N, 24, 3)`` float64 numpy and the leading shape."""
    if isinstance(joints, torch.Tensor):
        joints = joints.detach().cpu().double().numpy()
    try:
        j = np.asarray(joints, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise OohmgError(f"joints must be an array of shape (..., 24, 3): {e}") from None
    if j.ndim < 2 or j.shape[-2:] != (NUM_JOINTS, 3):
        raise OohmgError(f"joints must have shape (..., 24, 3) (joint positions, not rotations), got "
                         f"{tuple(j.shape)}")
    if not np.isfinite(j).all():
        raise OohmgError("joints contain NaN or infinite values")
    lead = j.shape[:-2]
    return j.reshape(-1, NUM_JOINTS, 3), lead


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Angle at ``b`` of the triangle a-b-c, degrees (180 = a straight limb)."""
    u, v = _unit(a - b), _unit(c - b)
    return np.degrees(np.arccos(np.clip((u * v).sum(-1), -1.0, 1.0)))


def body_frame(joints: np.ndarray) -> np.ndarray:
    """``(N, 24, 3)`` world joints -> ``(N, 24, 3)`` body-frame coordinates ``(x, h, z)``.

    x: towards the body's left along the horizontal hip axis (shoulder axis if the hips point straight
    up, e.g. lying on the side); h: height above the ground (the lowest joint), world y; z: the body's
    horizontal forward direction (left x up). Origin of x and z: the pelvis.
    """
    up = np.array([0.0, 1.0, 0.0])
    hip = joints[:, _J["left_hip"]] - joints[:, _J["right_hip"]]
    sho = joints[:, _J["left_shoulder"]] - joints[:, _J["right_shoulder"]]
    hip[:, 1] = 0.0
    sho[:, 1] = 0.0
    use_hip = np.linalg.norm(hip, axis=-1, keepdims=True) > 0.04  # hip width is 0.12 m
    left = _unit(np.where(use_hip, hip, sho + 1e-6 * np.array([1.0, 0.0, 0.0])))
    fwd = np.cross(left, up)
    rel = joints - joints[:, :1]
    x = (rel * left[:, None]).sum(-1)
    z = (rel * fwd[:, None]).sum(-1)
    h = joints[..., 1] - joints[..., 1].min(-1, keepdims=True)
    return np.stack([x, h, z], -1)


def posecodes(joints) -> dict:
    """Continuous measures and categorical codes of joint positions ``(..., 24, 3)`` (torch or numpy).

    Returns a dict of numpy arrays of the leading shape: measures (metres or degrees, names in
    ``MEASURES``) and boolean codes (names in ``CODES``). Heights are above the ground (lowest joint);
    ``l_``/``r_`` are the body's own left and right; "out" is away from the midline on that side.
    Vectorised: 20k poses take a few milliseconds.
    """
    J, lead = as_joints(joints)
    B = body_frame(J)
    g = lambda name: B[:, _J[name]]  # noqa: E731  (N, 3) body-frame position of a joint
    m: dict[str, np.ndarray] = {}
    head, neck, pelvis = g("head"), g("neck"), g("pelvis")
    spine3 = g("spine3")
    for s, side, sign in (("l", "left", 1.0), ("r", "right", -1.0)):
        sh, el, wr = g(f"{side}_shoulder"), g(f"{side}_elbow"), g(f"{side}_wrist")
        hip, kn, an = g(f"{side}_hip"), g(f"{side}_knee"), g(f"{side}_ankle")
        ft = g(f"{side}_foot")
        m[f"{s}_elbow_angle"] = _angle(sh, el, wr)
        m[f"{s}_knee_angle"] = _angle(hip, kn, an)
        m[f"{s}_hand_vs_head"] = wr[:, 1] - head[:, 1]
        m[f"{s}_hand_vs_shoulder"] = wr[:, 1] - sh[:, 1]
        m[f"{s}_hand_vs_pelvis"] = wr[:, 1] - pelvis[:, 1]
        m[f"{s}_hand_vs_knee"] = wr[:, 1] - kn[:, 1]
        m[f"{s}_hand_height"] = wr[:, 1]
        m[f"{s}_hand_forward"] = wr[:, 2] - sh[:, 2]
        m[f"{s}_hand_out"] = sign * (wr[:, 0] - sh[:, 0])
        m[f"{s}_hand_side"] = sign * wr[:, 0]  # < 0: past the midline
        m[f"{s}_elbow_out"] = sign * (el[:, 0] - sh[:, 0])
        m[f"{s}_hand_to_head"] = np.linalg.norm(wr - head, axis=-1)
        m[f"{s}_hand_to_chest"] = np.linalg.norm(wr - spine3, axis=-1)
        m[f"{s}_foot_height"] = np.minimum(an[:, 1], ft[:, 1])
        m[f"{s}_foot_forward"] = an[:, 2] - pelvis[:, 2]
        m[f"{s}_knee_height"] = kn[:, 1]
        thigh = kn - hip
        m[f"{s}_thigh_angle"] = np.degrees(np.arcsin(np.clip(thigh[:, 1] / np.maximum(
            np.linalg.norm(thigh, axis=-1), 1e-9), -1, 1)))  # -90 hanging, 0 horizontal
        m[f"{s}_thigh_forward"] = thigh[:, 2]
        m[f"{s}_shin_back"] = kn[:, 2] - an[:, 2]
    m["hands_dist"] = np.linalg.norm(g("left_wrist") - g("right_wrist"), axis=-1)
    m["knees_dist"] = np.linalg.norm(g("left_knee") - g("right_knee"), axis=-1)
    m["feet_side"] = np.abs(g("left_ankle")[:, 0] - g("right_ankle")[:, 0])
    m["feet_front"] = g("left_ankle")[:, 2] - g("right_ankle")[:, 2]  # > 0: left foot ahead
    m["feet_cross"] = g("left_ankle")[:, 0] - g("right_ankle")[:, 0]  # < 0: legs crossed
    m["pelvis_ratio"] = pelvis[:, 1] / STAND_PELVIS_HEIGHT
    m["head_vs_pelvis"] = head[:, 1] - pelvis[:, 1]
    t = neck - pelvis
    m["torso_forward"] = np.degrees(np.arctan2(t[:, 2], t[:, 1]))
    m["torso_side"] = np.degrees(np.arcsin(np.clip(t[:, 0] / np.maximum(np.linalg.norm(t, axis=-1), 1e-9), -1, 1)))
    m["torso_tilt"] = np.degrees(np.arccos(np.clip(t[:, 1] / np.maximum(np.linalg.norm(t, axis=-1),
                                                                          1e-9), -1, 1)))
    # Twist: yaw of the shoulder axis against the hip axis (body x); + = shoulders turned to the left.
    sh_axis = g("left_shoulder") - g("right_shoulder")
    m["torso_twist"] = np.degrees(np.arctan2(-sh_axis[:, 2], sh_axis[:, 0]))
    # Head in an upper-torso frame (shoulder axis, spine3 -> neck): only the neck joint moves the head
    # joint (the head joint's own rotation moves no joint), so that is what these measures see.
    tx = _unit(sh_axis)
    ty = _unit((neck - spine3) - ((neck - spine3) * tx).sum(-1, keepdims=True) * tx)
    tz = np.cross(tx, ty)  # x = left, y = up -> z = forward (matches the body frame's handedness)
    hv = head - neck
    hx, hy, hz = (hv * tx).sum(-1), (hv * ty).sum(-1), (hv * tz).sum(-1)
    rest_pitch = math.degrees(math.atan2(*(_REST[_J["head"]] - _REST[_J["neck"]])[[2, 1]]))
    m["head_yaw"] = np.degrees(np.arctan2(hx, hz))  # + = turned to the left
    m["head_pitch"] = np.degrees(np.arctan2(hz, hy)) - rest_pitch  # + = looking down
    m["head_roll"] = np.degrees(np.arctan2(hx, hy))  # + = tilted to the left
    codes = _codes(m)
    out = {k: v.reshape(lead) for k, v in {**m, **codes}.items()}
    return out


def _codes(m: dict) -> dict:
    """Categorical codes (bool arrays) from the measures: the thresholds live here, in one place."""
    c = {}
    for s, side in (("l", "left"), ("r", "right")):
        e, k = m[f"{s}_elbow_angle"], m[f"{s}_knee_angle"]
        c[f"{side} elbow straight"] = e > 150
        c[f"{side} elbow bent"] = e < 115
        c[f"{side} knee straight"] = k > 160
        c[f"{side} knee bent"] = k < 130
        c[f"{side} hand above head"] = m[f"{s}_hand_vs_head"] > 0.1
        c[f"{side} hand at shoulder height"] = np.abs(m[f"{s}_hand_vs_shoulder"]) < 0.12
        c[f"{side} hand low"] = m[f"{s}_hand_vs_pelvis"] < 0.1
        c[f"{side} hand below knee"] = m[f"{s}_hand_vs_knee"] < 0.0
        c[f"{side} hand forward"] = m[f"{s}_hand_forward"] > 0.35
        c[f"{side} hand out"] = m[f"{s}_hand_out"] > 0.35
        c[f"{side} hand behind"] = m[f"{s}_hand_forward"] < -0.3
        c[f"{side} hand on head"] = m[f"{s}_hand_to_head"] < 0.22
        c[f"{side} hand past midline"] = m[f"{s}_hand_side"] < -0.02
        c[f"{side} foot lifted"] = m[f"{s}_foot_height"] > 0.15
        c[f"{side} foot grounded"] = m[f"{s}_foot_height"] < 0.06
        c[f"{side} foot forward"] = m[f"{s}_foot_forward"] > 0.3
        c[f"{side} knee raised"] = (m[f"{s}_thigh_angle"] > -30) & (m[f"{s}_thigh_forward"] > 0.2)
        c[f"{side} knee down"] = (m[f"{s}_knee_height"] < 0.15) & (k < 135) & (m[f"{s}_shin_back"] > 0.1)
    c["hands together"] = m["hands_dist"] < 0.15
    c["hands wide apart"] = m["hands_dist"] > 1.1
    c["knees together"] = m["knees_dist"] < 0.17
    c["knees apart"] = m["knees_dist"] > 0.4
    c["feet together"] = (m["feet_side"] < 0.22) & (np.abs(m["feet_front"]) < 0.15)
    c["feet wide apart"] = m["feet_side"] > 0.5
    c["legs crossed"] = m["feet_cross"] < -0.03
    c["upright"] = m["torso_tilt"] < 10
    c["torso twisted left"] = m["torso_twist"] > 30
    c["torso twisted right"] = m["torso_twist"] < -30
    c["head turned left"] = m["head_yaw"] > 30
    c["head turned right"] = m["head_yaw"] < -30
    c["looking up"] = m["head_pitch"] < -20
    c["looking down"] = m["head_pitch"] > 20
    c["head tilted left"] = m["head_roll"] > 20
    c["head tilted right"] = m["head_roll"] < -20
    c["upside down"] = m["head_vs_pelvis"] < -0.1
    c["lying down"] = (m["torso_tilt"] > 65) & (m["pelvis_ratio"] < 0.4) & ~c["upside down"]
    c["on all fours"] = (c["left knee down"] | c["right knee down"]) & (m["l_hand_height"] < 0.15) & \
        (m["r_hand_height"] < 0.15) & (m["torso_tilt"] > 50)
    c["standing"] = (m["pelvis_ratio"] > 0.85) & (m["torso_tilt"] < 30) & \
        (c["left foot grounded"] | c["right foot grounded"])
    return c


# ----------------------------------------------------------------------------------------------------
# 2. Concepts: the 26 named poses the teacher must understand, as rules over posecodes
# ----------------------------------------------------------------------------------------------------

def concept_rules(m: dict) -> dict:
    """Posecodes (``posecodes``) -> ``{concept: bool array}``, one rule per concept of ``CONCEPTS``."""
    c = {}
    up_l, up_r = m["l_hand_vs_head"] > 0.1, m["r_hand_vs_head"] > 0.1  # head joint: mid-head
    low_l, low_r = m["l_hand_vs_shoulder"] < -0.15, m["r_hand_vs_shoulder"] < -0.15
    c["arms up"] = up_l & up_r
    c["left arm up"] = up_l & low_r
    c["right arm up"] = up_r & low_l
    out = lambda s: (m[f"{s}_hand_out"] > 0.38) & (np.abs(m[f"{s}_hand_vs_shoulder"]) < 0.2) & \
        (np.abs(m[f"{s}_hand_forward"]) < 0.3)  # noqa: E731
    c["arms out"] = out("l") & out("r")
    fwd = lambda s: (m[f"{s}_hand_forward"] > 0.38) & (np.abs(m[f"{s}_hand_vs_shoulder"]) < 0.2) & \
        (m[f"{s}_elbow_angle"] > 140)  # noqa: E731
    c["arms forward"] = fwd("l") & fwd("r")
    hips = lambda s: (m[f"{s}_hand_vs_pelvis"] > -0.12) & (m[f"{s}_hand_vs_pelvis"] < 0.25) & \
        (m[f"{s}_hand_side"] > 0.06) & (m[f"{s}_hand_side"] < 0.3) & (np.abs(m[f"{s}_hand_forward"]) < 0.2) \
        & (m[f"{s}_elbow_out"] > 0.07) & (m[f"{s}_elbow_angle"] < 130)  # noqa: E731
    c["hands on hips"] = hips("l") & hips("r")
    c["hands on head"] = (m["l_hand_to_head"] < 0.22) & (m["r_hand_to_head"] < 0.22)
    cross = lambda s: (m[f"{s}_hand_side"] < -0.02) & (m[f"{s}_hand_vs_shoulder"] < 0.05) & \
        (m[f"{s}_hand_vs_pelvis"] > 0.1) & (m[f"{s}_elbow_angle"] < 120)  # noqa: E731
    c["arms crossed"] = cross("l") & cross("r")
    kneel_l = (m["l_knee_height"] < 0.15) & (m["l_knee_angle"] < 135) & (m["l_shin_back"] > 0.1)
    kneel_r = (m["r_knee_height"] < 0.15) & (m["r_knee_angle"] < 135) & (m["r_shin_back"] > 0.1)
    c["kneel"] = kneel_l | kneel_r
    deep = (m["l_knee_angle"] + m["r_knee_angle"]) / 2 < 75
    thighs_flat = (np.abs(m["l_thigh_angle"]) < 25) & (np.abs(m["r_thigh_angle"]) < 25) & \
        (m["l_thigh_forward"] > 0.25) & (m["r_thigh_forward"] > 0.25)
    c["squat"] = (m["pelvis_ratio"] < 0.6) & (m["l_knee_angle"] < 100) & (m["r_knee_angle"] < 100) & \
        (deep | ~thighs_flat) & ~c["kneel"]
    c["sit"] = thighs_flat & ~deep & (m["l_knee_angle"] < 135) & (m["r_knee_angle"] < 135) & ~c["kneel"]
    front_bent = np.where(m["feet_front"] > 0, m["l_knee_angle"], m["r_knee_angle"])
    c["lunge"] = (np.abs(m["feet_front"]) > 0.55) & (front_bent < 135) & (m["pelvis_ratio"] < 0.85)
    lifted_l, lifted_r = m["l_foot_height"] > 0.15, m["r_foot_height"] > 0.15
    grounded_l, grounded_r = m["l_foot_height"] < 0.06, m["r_foot_height"] < 0.06
    tall = m["pelvis_ratio"] > 0.8
    c["stand on left leg"] = lifted_r & grounded_l & tall
    c["stand on right leg"] = lifted_l & grounded_r & tall
    c["left front kick"] = (m["l_foot_height"] > 0.55) & (m["l_foot_forward"] > 0.4)
    c["right front kick"] = (m["r_foot_height"] > 0.55) & (m["r_foot_forward"] > 0.4)
    bend = m["torso_forward"] > 45
    c["touch toes"] = bend & (m["l_hand_vs_knee"] < 0) & (m["r_hand_vs_knee"] < 0)
    c["bend forward"] = bend
    c["lean back"] = m["torso_forward"] < -15
    c["lean left"] = (m["torso_side"] > 15) & (m["torso_tilt"] < 60)
    c["lean right"] = (m["torso_side"] < -15) & (m["torso_tilt"] < 60)
    c["stride"] = (np.abs(m["feet_front"]) > 0.3) & ~c["lunge"] & (m["pelvis_ratio"] > 0.85) & \
        (np.minimum(m["l_foot_height"], m["r_foot_height"]) < 0.06) & \
        (np.maximum(m["l_foot_height"], m["r_foot_height"]) < 0.25)
    c["neutral stand"] = (m["torso_tilt"] < 14) & (m["pelvis_ratio"] > 0.93) & \
        (m["l_hand_vs_pelvis"] < 0.15) & (m["r_hand_vs_pelvis"] < 0.15) & \
        (m["l_hand_out"] < 0.32) & (m["r_hand_out"] < 0.32) & \
        (np.abs(m["l_hand_forward"]) < 0.25) & (np.abs(m["r_hand_forward"]) < 0.25) & \
        (m["feet_side"] < 0.38) & (np.abs(m["feet_front"]) < 0.25) & grounded_l & grounded_r & \
        (m["l_elbow_angle"] > 140) & (m["r_elbow_angle"] > 140)
    c["star"] = (m["l_hand_vs_shoulder"] > 0.08) & (m["r_hand_vs_shoulder"] > 0.08) & \
        (m["l_hand_out"] > 0.2) & (m["r_hand_out"] > 0.2) & (m["feet_side"] > 0.42)
    punch = lambda s: (m[f"{s}_hand_forward"] > 0.4) & (m[f"{s}_elbow_angle"] > 150) & \
        (np.abs(m[f"{s}_hand_vs_shoulder"]) < 0.2)  # noqa: E731
    notfwd = lambda s: (m[f"{s}_hand_forward"] < 0.28) | (m[f"{s}_elbow_angle"] < 120)  # noqa: E731
    c["left punch"] = punch("l") & notfwd("r")
    c["right punch"] = punch("r") & notfwd("l")
    return c


_REST_CODES = posecodes(_REST)
MEASURES = [k for k, v in _REST_CODES.items() if v.dtype != bool]  # continuous posecodes
CODES = [k for k, v in _REST_CODES.items() if v.dtype == bool]  # categorical posecodes


def concept_matrix(joints) -> np.ndarray:
    """``(..., 24, 3)`` joints -> ``(..., len(CONCEPTS))`` bool, columns in the order of ``CONCEPTS``."""
    J, lead = as_joints(joints)
    codes = posecodes(J)
    rules = concept_rules(codes)
    return np.stack([rules[c] for c in CONCEPTS], -1).reshape(lead + (len(CONCEPTS),))


_SIDES = {"left": "right", "right": "left"}


def mirror_concept(concept: str) -> str:
    """``"left arm up"`` -> ``"right arm up"``; a concept without a side is its own mirror."""
    return " ".join(_SIDES.get(w, w) for w in concept.split())


def concepts(joints):
    """The concepts a pose shows: ``(24, 3)`` joints -> ``set[str]``; ``(N, 24, 3)`` -> list of sets."""
    M = concept_matrix(joints)
    if M.ndim == 1:
        return {c for c, on in zip(CONCEPTS, M) if on}
    return [{CONCEPTS[i] for i in np.flatnonzero(row)} for row in M.reshape(-1, len(CONCEPTS))]
