"""Automatic pose captions: joint positions -> posecodes -> concepts -> varied English sentences.

The embedded teacher (``teacher``) stands in for the paper's foundation model (CLIP): it is trained
contrastively on (render of a pose, caption) pairs, and the captions come from here. The pipeline follows
PoseScript's automatic captioning (Delmas et al., ECCV 2022), re-written for the kit:

1. **posecodes** (``posecodes``): continuous measures of the joints (elbow angle, hand height relative to
   the head, torso tilt, ...) and categorical codes made from them by thresholds ("left elbow bent").
2. **concepts** (``concepts``): the named poses of ``shared/concepts.md`` ("squat", "left punch"), each a
   rule over posecodes.
3. **selection** (``caption``): the most salient facts first (concepts, then posture, then a random
   draw of body-part states weighted by salience), redundant facts removed ("touch toes" hides "bend
   forward").
4. **aggregation and sentences**: one of many templates (full sentences, fragments, imperatives,
   noun phrases, several sentences) joins the facts; each fact has many verb / "with ..." / noun phrasings.

The kit is judged on free-form text no template produces, so the point is breadth of language, not a
fixed wording; the frozen text tower of the teacher carries the rest.

Frames. Joints come in the kit's frame (metres, y up, body facing +z, +x the body's left). The codes use
a **body frame**: heights and leaning are measured against gravity (world y, from the lowest joint as
the ground), while left / right / forward come from the body's horizontal heading (the hip axis), so
turning the whole body about y leaves every code unchanged. Left and right are always the body's own.

The module also builds poses: ``example_pose(concept)`` (a hand-made ``(24, 3)`` axis-angle pose for
each concept), ``concept_poses`` (jittered variants, for the teacher's training set) and
``random_pose_within_limits`` (poses sampled within per-joint Euler ranges).
"""
from __future__ import annotations

import math
import random
import re

import numpy as np
import torch

from .errors import OohmgError
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle
from .skeleton import JOINT_INDEX, MIRROR, NUM_JOINTS, mirror_pose, rest_joints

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

def _as_joints(joints) -> tuple[np.ndarray, tuple]:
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
    J, lead = _as_joints(joints)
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
    # Twist: shoulder axis against the hip axis (+ = shoulders turned to the left).
    sh_axis = g("left_shoulder") - g("right_shoulder")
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
# 2. Concepts: the named poses of shared/concepts.md, as rules over posecodes
# ----------------------------------------------------------------------------------------------------

def _concept_rules(m: dict) -> dict:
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
    J, lead = _as_joints(joints)
    codes = posecodes(J)
    rules = _concept_rules(codes)
    return np.stack([rules[c] for c in CONCEPTS], -1).reshape(lead + (len(CONCEPTS),))


def concepts(joints):
    """The concepts a pose shows: ``(24, 3)`` joints -> ``set[str]``; ``(N, 24, 3)`` -> list of sets."""
    M = concept_matrix(joints)
    if M.ndim == 1:
        return {c for c, on in zip(CONCEPTS, M) if on}
    return [{CONCEPTS[i] for i in np.flatnonzero(row)} for row in M.reshape(-1, len(CONCEPTS))]


# ----------------------------------------------------------------------------------------------------
# 3. Phrasings. Placeholders: {p} possessive (his / her / their / its / your / the), {self} reflexive,
# {side} / {other} the side a fact is about and the opposite one, {lead} / {trail} the foot ahead / behind.
# "v": verb phrases in the base form (conjugated by ``_v3`` / ``_ving``), "w": absolute phrases that
# follow "with" ("with both arms raised"), "n": noun phrases.
# ----------------------------------------------------------------------------------------------------

_LEX = {
    "arms up": dict(
        v=["raise both arms", "raise {p} arms above {p} head", "lift both hands overhead", "put {p} hands up",
           "reach up with both arms", "hold both arms up high", "stretch {p} arms toward the sky",
           "throw {p} hands up in the air", "reach for the ceiling", "lift {p} arms straight up",
           "put both hands in the air", "stretch upward with both hands", "hold {p} hands high above {p} head",
           "raise {p} hands overhead", "reach skyward", "put {p} arms up"],
        w=["both arms raised", "{p} arms up", "{p} hands above {p} head", "both hands up in the air",
           "arms stretched overhead", "{p} arms raised high", "hands held high", "both arms pointing up",
           "arms reaching toward the sky", "{p} hands up high", "arms lifted above the head",
           "both hands over {p} head"],
        n=["a pose with both arms raised", "an overhead reach", "a hands-up pose", "an arms-up stretch",
           "a double arm raise", "a reach for the sky", "an overhead stretch"]),
    "side arm up": dict(
        v=["raise {p} {side} arm", "lift {p} {side} hand above {p} head", "put {p} {side} hand up",
           "reach up with {p} {side} hand", "hold {p} {side} arm up high", "stretch {p} {side} arm toward the sky",
           "raise one arm, the {side} one", "put {p} {side} hand in the air", "reach overhead with the {side} arm",
           "raise {p} {side} hand while the {other} arm stays down", "wave {p} {side} hand above {p} head",
           "lift {p} {side} arm straight up", "point up with {p} {side} hand"],
        w=["{p} {side} arm raised", "the {side} hand above {p} head", "one arm up, the {side} one",
           "the {side} arm up and the {other} arm down", "{p} {side} hand held high",
           "{p} {side} arm stretched overhead", "the {side} hand up in the air", "only the {side} arm raised",
           "{p} {side} arm up and {p} {other} arm by {p} side"],
        n=["a one-armed reach with the {side} hand", "a {side} arm raise", "a {side}-handed reach upward",
           "a raised {side} hand", "a single-arm raise on the {side}"]),
    "arms out": dict(
        v=["stretch {p} arms out to the sides", "hold both arms out sideways", "spread {p} arms wide",
           "extend both arms to the sides", "make a T with {p} arms", "hold {p} arms out horizontally",
           "open {p} arms wide", "reach out to both sides", "stand in a T-pose",
           "hold {p} arms level with {p} shoulders, out to the sides", "spread both arms like wings",
           "balance with {p} arms outstretched"],
        w=["arms out to the sides", "both arms extended sideways", "{p} arms spread wide",
           "arms held horizontally", "arms straight out at shoulder height", "{p} arms outstretched",
           "arms stretched out like wings", "arms forming a T", "both arms out level with the shoulders",
           "{p} arms wide open"],
        n=["a T-pose", "a T shape", "a pose with outstretched arms", "an arms-wide stance",
           "a wide-armed pose", "an airplane pose"]),
    "arms forward": dict(
        v=["stretch both arms out in front", "hold {p} arms straight forward", "reach forward with both hands",
           "extend {p} arms in front of {p} body", "point both arms ahead",
           "hold both hands out in front at shoulder height", "reach out in front with both arms",
           "push both arms forward", "hold {p} arms out like a sleepwalker", "stretch {p} hands forward",
           "reach straight ahead"],
        w=["both arms extended forward", "arms straight out in front", "{p} hands reaching forward",
           "arms held out in front at shoulder height", "{p} arms stretched ahead", "both arms pointing forward",
           "arms parallel to the ground in front", "{p} arms out in front of {p} chest"],
        n=["a forward reach with both arms", "a zombie pose", "an arms-forward pose",
           "a two-handed forward reach", "a sleepwalker pose"]),
    "hands on hips": dict(
        v=["put {p} hands on {p} hips", "rest both hands on {p} hips", "place {p} hands on {p} waist",
           "stand with hands on hips", "plant {p} fists on {p} hips",
           "hold {p} hands at {p} waist with the elbows out", "put {p} hands on {p} sides, elbows out",
           "stand akimbo", "rest {p} fists at {p} waist"],
        w=["hands on {p} hips", "both hands resting on the hips", "{p} hands on {p} waist", "arms akimbo",
           "fists on the hips", "hands at the waist and elbows pointing out", "elbows out and hands on the hips"],
        n=["a hands-on-hips pose", "an akimbo stance", "a superhero pose",
           "a confident stance with hands on the hips", "a power pose"]),
    "hands on head": dict(
        v=["put {p} hands on {p} head", "place both hands on top of {p} head", "hold {p} head with both hands",
           "rest {p} hands on {p} head", "clasp {p} hands behind {p} head", "touch {p} head with both hands",
           "put both hands to {p} head", "cover {p} head with {p} hands", "grab {p} head"],
        w=["both hands on {p} head", "hands resting on the head", "{p} hands on top of {p} head",
           "hands behind the head", "both hands touching the head", "hands clasped on the head",
           "elbows up and hands on {p} head"],
        n=["a hands-on-head pose", "a surrender pose with hands on the head", "a head-holding pose"]),
    "arms crossed": dict(
        v=["cross {p} arms", "fold {p} arms across {p} chest", "cross {p} arms in front of {p} chest",
           "stand with folded arms", "hold {p} arms crossed", "fold both arms",
           "cross {p} forearms over {p} chest", "wrap {p} arms across {p} body"],
        w=["arms crossed", "{p} arms folded across {p} chest", "arms crossed over the chest",
           "forearms folded in front of the body", "{p} arms folded", "hands tucked under the opposite arms",
           "arms crossed in front"],
        n=["a crossed-arms pose", "a folded-arms stance", "a defensive stance with arms crossed",
           "an arms-folded posture"]),
    "squat": dict(
        v=["squat", "squat down", "crouch down", "do a deep squat", "sink into a squat", "crouch low",
           "squat on {p} heels", "drop into a low squat", "hunker down",
           "bend both knees deeply & lower {p} hips", "get down in a squat", "lower {p} hips toward the ground",
           "squat all the way down", "crouch"],
        w=["knees deeply bent and hips low", "hips dropped low", "both knees fully bent", "{p} hips near {p} heels",
           "the body crouched low", "{p} bottom close to the ground"],
        n=["a deep squat", "a squat", "a low crouch", "a squatting pose", "a full squat", "a crouching position",
           "a crouch"]),
    "kneel": dict(
        v=["kneel", "kneel down", "kneel on the floor", "get down on {p} knees", "drop to {p} knees",
           "go down on {p} knees", "kneel on the ground", "rest on {p} knees", "kneel upright",
           "go down on one knee"],
        w=["a knee on the ground", "{p} knees on the floor", "shins flat on the ground", "the knees down",
           "{p} weight on {p} knees"],
        n=["a kneeling pose", "a kneel", "a kneeling position", "a kneeling stance"]),
    "lunge": dict(
        v=["lunge", "lunge forward", "do a lunge", "step into a deep lunge",
           "take a big step forward & bend the front knee", "drop into a lunge", "lunge with one leg forward",
           "stretch in a lunge", "step forward into a lunge", "lunge forward on {p} {lead} leg"],
        w=["one leg far forward with the knee bent and the other stretched back", "feet far apart front to back",
           "front knee bent and back leg extended", "legs split front and back", "the {lead} leg bent in front",
           "the {trail} leg stretched out behind"],
        n=["a lunge", "a deep lunge", "a forward lunge", "a lunging stance", "a split stance",
           "a lunge on the {lead} leg"]),
    "stand on side leg": dict(
        v=["stand on {p} {side} leg", "balance on {p} {side} leg", "stand on one leg, the {side} one",
           "lift {p} {other} foot off the ground", "balance on one foot", "raise {p} {other} leg & balance on the {side} one",
           "hop on {p} {side} foot", "hold {p} {other} foot up", "stand on {p} {side} foot",
           "pull up {p} {other} leg", "balance on the {side} leg"],
        w=["{p} {other} foot off the ground", "the {other} leg raised", "all {p} weight on the {side} leg",
           "the {other} foot lifted", "only the {side} foot on the ground", "one foot in the air"],
        n=["a one-legged stance on the {side} leg", "a balance on the {side} foot",
           "a flamingo pose on the {side} leg", "a single-leg balance", "a one-legged stand"]),
    "side front kick": dict(
        v=["kick forward with {p} {side} leg", "do a front kick with the {side} leg", "kick {p} {side} foot up high",
           "throw a {side} front kick", "kick straight ahead with the {side} foot",
           "swing {p} {side} leg up in front", "raise {p} {side} leg high in front", "kick out with {p} {side} leg",
           "snap a kick forward with the {side} foot", "kick high with the {side} leg"],
        w=["the {side} foot kicking high in front", "{p} {side} leg raised high and forward",
           "the {side} leg extended forward at hip height", "{p} {side} foot up in a kick",
           "the {side} leg kicked out in front"],
        n=["a {side} front kick", "a high kick with the {side} leg", "a forward kick of the {side} foot",
           "a {side}-legged front kick", "a karate kick with the {side} leg"]),
    "bend forward": dict(
        v=["bend forward", "bend over", "lean far forward", "bend at the waist", "tip {p} torso forward",
           "fold forward from the hips", "hinge forward at the hips", "bow deeply", "bend {p} upper body forward",
           "stoop over", "bow"],
        w=["torso bent forward", "bent over at the waist", "{p} upper body tilted far forward",
           "back bent forward", "the chest tipped toward the ground"],
        n=["a forward bend", "a deep bow", "a bent-over pose", "a forward fold", "a bow"]),
    "touch toes": dict(
        v=["touch {p} toes", "reach down to {p} toes", "bend down & touch {p} feet",
           "fold forward & reach for {p} toes", "stretch down toward the floor", "reach for the ground",
           "bend over to touch {p} toes", "put {p} hands down by {p} feet", "touch the floor"],
        w=["hands reaching down to the toes", "{p} hands below {p} knees", "the hands near the feet",
           "fingers touching the toes", "hands down near the floor"],
        n=["a toe touch", "a forward fold to the toes", "a hamstring stretch", "a toe-touching stretch"]),
    "lean back": dict(
        v=["lean back", "lean backwards", "arch {p} back", "tilt {p} upper body back", "bend backwards",
           "lean {p} torso back", "arch backwards", "lean back slightly", "recline {p} upper body"],
        w=["torso tilted back", "{p} back arched", "upper body leaning backwards", "the chest pushed up and back",
           "shoulders behind the hips"],
        n=["a backward lean", "a back arch", "a backbend", "a lean backwards"]),
    "lean side": dict(
        v=["lean to the {side}", "lean {side}", "tilt {p} torso to the {side}", "bend sideways to the {side}",
           "lean over to {p} {side}", "tip {p} upper body to the {side}", "do a side bend to the {side}",
           "sway to the {side}", "bend to the {side} side"],
        w=["torso tilted to the {side}", "{p} upper body leaning {side}", "the body bent sideways to the {side}",
           "{p} torso tipped to the {side}", "shoulders tilted toward the {side}"],
        n=["a side bend to the {side}", "a {side} lean", "a lean to the {side}", "a sideways stretch to the {side}"]),
    "stride": dict(
        v=["take a step", "step forward", "stride", "walk forward", "stride ahead", "take a long step",
           "step out with one foot", "move one foot ahead of the other", "step forward with {p} {lead} foot",
           "walk with a long stride", "put {p} {lead} foot forward"],
        w=["one foot in front of the other", "{p} legs apart front to back", "one leg forward and one leg back",
           "the {lead} foot in front", "the {trail} foot behind", "feet staggered", "the {lead} leg ahead"],
        n=["a stride", "a walking step", "a mid-stride pose", "a step forward", "a staggered stance",
           "a step with the {lead} foot"]),
    "sit": dict(
        v=["sit", "sit down", "sit on a chair", "take a seat", "sit upright", "be seated",
           "sit on an invisible chair", "sit with {p} thighs level", "sit as if on a stool", "perch on a seat"],
        w=["thighs horizontal and knees bent", "knees bent at a right angle", "{p} thighs parallel to the floor",
           "the legs bent as if on a chair"],
        n=["a seated pose", "a sitting position", "a chair pose", "a seated posture"]),
    "neutral stand": dict(
        v=["stand still", "stand upright", "stand straight", "stand at ease", "stand relaxed",
           "stand up straight with {p} arms at {p} sides", "stand tall", "stand in a neutral pose",
           "stand normally", "stand with {p} feet together", "stand quietly", "stand at attention", "stand"],
        w=["arms hanging at {p} sides", "arms relaxed by {p} sides", "feet together", "hands down by the sides",
           "arms down", "the body upright and relaxed"],
        n=["a neutral standing pose", "a relaxed stance", "an upright standing pose", "an A-pose", "a rest pose",
           "a neutral pose", "a standing position", "a plain standing posture"]),
    "star": dict(
        v=["do a jumping jack", "make a star shape", "spread {p} arms and legs wide", "jump into a star",
           "form an X with {p} body", "stretch out like a star", "do a star jump", "spread {p} limbs wide",
           "hold a star pose", "spread-eagle"],
        w=["arms and legs spread wide", "arms up in a V and legs apart", "limbs stretched out like a star",
           "arms raised diagonally and feet wide apart", "the body in an X shape"],
        n=["a star jump", "a jumping jack", "a star pose", "an X shape", "a spread-eagle pose", "a star shape"]),
    "side punch": dict(
        v=["punch with {p} {side} hand", "throw a {side} punch", "punch forward with the {side} fist",
           "jab with {p} {side} arm", "strike forward with {p} {side} hand", "throw a straight {side}",
           "punch straight ahead with the {side} arm", "extend {p} {side} fist forward",
           "hit forward with {p} {side} hand", "throw a {side}-handed punch"],
        w=["the {side} arm punching straight forward", "{p} {side} fist thrust out in front",
           "the {side} arm fully extended forward", "{p} {side} hand punching ahead", "the {side} fist out and the {other} fist kept back",
           "the {side} fist shooting forward"],
        n=["a {side} punch", "a {side} jab", "a straight punch with the {side} hand", "a {side}-handed punch",
           "a boxing punch with the {side} fist"]),
    # Postures (not concepts of concepts.md, but salient when present).
    "upside down": dict(
        v=["hang upside down", "turn upside down", "flip over", "go head over heels", "do a handstand",
           "balance upside down"],
        w=["the body upside down", "the head below the hips", "the body inverted", "the feet above the head"],
        n=["an inverted pose", "an upside-down position", "a handstand"]),
    "lying down": dict(
        v=["lie down", "lie on the ground", "lie flat", "stretch out on the floor", "lie on the floor"],
        w=["the body horizontal", "lying on the floor", "stretched out on the ground"],
        n=["a lying pose", "a horizontal position", "a lying-down position"]),
    "on all fours": dict(
        v=["get down on all fours", "crawl on hands and knees", "kneel on hands and knees",
           "rest on {p} hands and knees"],
        w=["hands and knees on the ground", "on all fours", "both hands on the floor"],
        n=["an all-fours position", "a tabletop position", "a crawling position"]),
    "standing": dict(v=["stand", "stand up", "stand upright", "stand on both feet", "stand"],
                     w=["standing"], n=["a standing pose"]),
}
_SIDED = {"left arm up": "side arm up", "right arm up": "side arm up", "stand on left leg": "stand on side leg",
          "stand on right leg": "stand on side leg", "left front kick": "side front kick",
          "right front kick": "side front kick", "lean left": "lean side", "lean right": "lean side",
          "left punch": "side punch", "right punch": "side punch"}

# Body-part states: code -> (nouns, adjectives, verbs); "{s}" = the side's word. Codes present on both
# sides merge into one plural fact ("both elbows bent"), as PoseScript's aggregation does.
_PART = {  # part: (singular nouns, plural nouns)
    "elbow": (["{p} {s} elbow", "the {s} elbow", "{p} {s} arm"], ["both elbows", "{p} elbows", "both arms"]),
    "knee": (["{p} {s} knee", "the {s} knee", "{p} {s} leg"], ["both knees", "{p} knees", "both legs"]),
    "hand": (["{p} {s} hand", "the {s} hand", "{p} {s} arm"], ["both hands", "{p} hands", "both arms"]),
    "foot": (["{p} {s} foot", "the {s} foot", "{p} {s} leg"], ["both feet", "{p} feet"]),
    "kneeonly": (["{p} {s} knee", "the {s} knee"], ["both knees", "{p} knees"]),
}
_STATES = {  # code suffix: (part, adjectives, verbs, salience)
    "elbow bent": ("elbow", ["bent", "flexed", "bent sharply", "folded"], ["bend {p} {s} elbow", "flex {p} {s} arm"], 0.8),
    "elbow straight": ("elbow", ["straight", "fully extended", "straightened", "kept straight"],
                       ["straighten {p} {s} arm", "keep {p} {s} arm straight"], 0.2),
    "knee bent": ("knee", ["bent", "flexed", "bent deeply"], ["bend {p} {s} knee"], 0.7),
    "knee straight": ("knee", ["straight", "extended", "locked"], ["keep {p} {s} leg straight"], 0.15),
    "hand above head": ("hand", ["above the head", "raised over the head", "up high", "lifted overhead"],
                        ["raise {p} {s} hand above {p} head"], 1.0),
    "hand at shoulder height": ("hand", ["at shoulder height", "level with the shoulders", "held at shoulder level"],
                                [], 0.5),
    "hand low": ("hand", ["hanging low", "lowered", "down by the hips", "relaxed and low"], ["lower {p} {s} arm"], 0.3),
    "hand below knee": ("hand", ["below the knee", "reaching down past the knee", "near the floor"],
                        ["reach down with {p} {s} hand"], 0.8),
    "hand forward": ("hand", ["reaching forward", "stretched out in front", "held out in front"],
                     ["reach forward with {p} {s} hand", "stretch {p} {s} arm forward"], 0.8),
    "hand out": ("hand", ["out to the side", "extended sideways", "held away from the body"],
                 ["stretch {p} {s} arm out to the side"], 0.8),
    "hand behind": ("hand", ["behind the body", "reaching back", "swung back"],
                    ["put {p} {s} hand behind {p} back", "reach back with {p} {s} arm"], 0.8),
    "hand on head": ("hand", ["on the head", "touching the head", "resting on the head"],
                     ["touch {p} head with {p} {s} hand", "put {p} {s} hand on {p} head"], 1.0),
    "hand past midline": ("hand", ["across the body", "crossing the midline", "reaching across the chest"],
                          ["reach across {p} body with {p} {s} hand"], 0.7),
    "foot lifted": ("foot", ["off the ground", "lifted", "raised off the floor", "in the air"],
                    ["lift {p} {s} foot", "raise {p} {s} foot off the ground"], 1.0),
    "foot forward": ("foot", ["forward", "in front", "placed ahead"], ["put {p} {s} foot forward"], 0.5),
    "knee raised": ("kneeonly", ["raised", "lifted high", "pulled up toward the chest", "up"],
                    ["raise {p} {s} knee", "lift {p} {s} knee high"], 1.0),
    "knee down": ("kneeonly", ["on the ground", "touching the floor", "down on the floor"],
                  ["put {p} {s} knee on the ground"], 1.0),
}
_GLOBAL_STATES = {  # code: (nouns, adjectives, verbs, salience)
    "hands together": (["{p} hands", "both hands", "the hands"], ["together", "close together", "touching", "joined"],
                       ["bring {p} hands together", "put {p} hands together", "clasp {p} hands"], 0.9),
    "hands wide apart": (["{p} hands", "the hands"], ["wide apart", "far apart", "spread far from each other"], [], 0.5),
    "knees together": (["{p} knees", "the knees"], ["together", "close together", "pressed together"],
                       ["keep {p} knees together"], 0.4),
    "knees apart": (["{p} knees", "the knees"], ["apart", "spread apart", "wide apart"], ["spread {p} knees"], 0.6),
    "feet together": (["{p} feet", "the feet"], ["together", "close together", "side by side"],
                      ["keep {p} feet together"], 0.25),
    "feet wide apart": (["{p} feet", "the legs", "{p} legs"], ["wide apart", "spread wide", "far apart"],
                        ["spread {p} legs wide", "plant {p} feet wide apart"], 0.8),
    "legs crossed": (["{p} legs", "the ankles"], ["crossed", "crossed over each other"], ["cross {p} legs"], 0.8),
    "upright": (["{p} torso", "{p} back", "the upper body"], ["upright", "straight", "vertical", "erect"],
                ["keep {p} back straight"], 0.1),
    "torso twisted left": (["{p} torso", "{p} upper body", "the shoulders"],
                           ["twisted to the left", "turned to the left", "rotated left"],
                           ["twist {p} torso to the left", "turn {p} shoulders to the left"], 0.8),
    "torso twisted right": (["{p} torso", "{p} upper body", "the shoulders"],
                            ["twisted to the right", "turned to the right", "rotated right"],
                            ["twist {p} torso to the right", "turn {p} shoulders to the right"], 0.8),
    "head turned left": (["{p} head", "the face"], ["turned to the left", "facing left", "turned left"],
                         ["turn {p} head to the left", "look to the left", "glance left",
                          "look over {p} left shoulder"], 1.0),
    "head turned right": (["{p} head", "the face"], ["turned to the right", "facing right", "turned right"],
                          ["turn {p} head to the right", "look to the right", "glance right",
                           "look over {p} right shoulder"], 1.0),
    "looking up": (["{p} head", "the chin", "{p} face"], ["tilted up", "raised", "turned upward"],
                   ["look up", "gaze upward", "look up at the sky", "tilt {p} head back", "raise {p} chin"], 1.0),
    "looking down": (["{p} head", "the chin", "{p} face"], ["tilted down", "lowered", "bowed"],
                     ["look down", "gaze at the floor", "look at {p} feet", "lower {p} head", "bow {p} head"], 1.0),
    "head tilted left": (["{p} head"], ["tilted to the left", "cocked to the left"], ["tilt {p} head to the left"], 0.7),
    "head tilted right": (["{p} head"], ["tilted to the right", "cocked to the right"],
                          ["tilt {p} head to the right"], 0.7),
}
_POSTURES = {"upside down": 2.0, "lying down": 2.0, "on all fours": 2.0, "standing": 0.15}

# Mocap clip actions: keyword in the clip name -> (verbs, nouns). Checked in this order.
_ACTIONS = [
    (("getup", "get_up", "getting", "standup", "stand_up", "rise"), "getting up", dict(
        v=["get up", "stand up", "rise from the floor", "get up off the ground", "push up to standing",
           "pick {self} up", "climb back to {p} feet"], n=["a rise from the ground", "a get-up"])),
    (("cartwheel",), "cartwheel", dict(
        v=["do a cartwheel", "cartwheel", "turn a cartwheel", "perform a cartwheel",
           "wheel sideways over {p} hands"], n=["a cartwheel", "a sideways cartwheel"])),
    (("backflip", "flip", "somersault"), "backflip", dict(
        v=["do a backflip", "flip backwards", "perform a back somersault", "do a back tuck",
           "somersault backwards"], n=["a backflip", "a back somersault", "a back tuck"])),
    (("crawl",), "crawling", dict(
        v=["crawl", "crawl on all fours", "crawl along the floor", "creep on hands and knees", "crawl forward"],
        n=["a crawl", "a crawling motion"])),
    (("roll",), "rolling", dict(
        v=["roll", "roll on the floor", "tumble", "roll over", "do a forward roll", "roll across the ground"],
        n=["a roll", "a forward roll", "a tumble"])),
    (("spin", "turn", "twirl", "pirouette"), "spinning", dict(
        v=["spin", "spin around", "turn around", "twirl", "pivot", "rotate in place", "do a spin"],
        n=["a spin", "a turn", "a twirl", "a pirouette"])),
    (("kick",), "kicking", dict(
        v=["kick", "throw a kick", "kick out", "do a kick", "kick the air", "deliver a kick"],
        n=["a kick", "a kicking motion", "a martial arts kick"])),
    (("punch", "box", "jab", "strike"), "punching", dict(
        v=["punch", "throw a punch", "box", "jab", "throw punches", "shadowbox", "strike with a fist"],
        n=["a punch", "a boxing move", "a jab", "a punching motion"])),
    (("danc",), "dancing", dict(
        v=["dance", "dance around", "bust a move", "groove to music", "do a dance move", "dance energetically"],
        n=["a dance", "a dance move", "a dance step", "a dance routine"])),
    (("jump", "hop", "leap"), "jumping", dict(
        v=["jump", "leap", "hop", "jump up", "spring into the air", "jump in place", "leap up"],
        n=["a jump", "a leap", "a hop"])),
    (("run", "jog", "sprint"), "running", dict(
        v=["run", "jog", "sprint", "run forward", "jog along", "dash ahead", "run fast"],
        n=["a run", "a jog", "a sprint", "a running stride"])),
    (("walk", "stroll", "march"), "walking", dict(
        v=["walk", "walk forward", "stroll", "take a walk", "walk along", "amble along", "march"],
        n=["a walk", "a walking motion", "a walking step", "a stroll"])),
]


def action_phrases(name: str) -> dict:
    """A mocap clip name ("walk", "getup_facedown", "dance_a") -> ``{"name", "v", "n"}`` phrasings."""
    if not isinstance(name, str) or not name.strip():
        raise OohmgError(f"action must be a non-empty clip name, got {name!r}")
    low = name.lower()
    for keys, label, lex in _ACTIONS:
        if any(k in low for k in keys):
            v = list(lex["v"])
            if label == "getting up" and ("facedown" in low or "face_down" in low or "prone" in low):
                v += [x + " from lying face down" for x in v[:3]] + ["push up off {p} stomach"]
            elif label == "getting up" and ("faceup" in low or "face_up" in low or "supine" in low):
                v += [x + " from lying on {p} back" for x in v[:3]] + ["sit up & get up"]
            return {"name": label, "v": v, "n": list(lex["n"])}
    words = " ".join(re.findall(r"[a-z]+", low)) or low
    return {"name": words, "v": [f"do a {words} move", f"perform a {words} motion"], "n": [f"a {words} motion"]}


# ----------------------------------------------------------------------------------------------------
# 4. Selection, aggregation, sentences
# ----------------------------------------------------------------------------------------------------

# Concepts in order of salience; when several fire, the first is the caption's main fact.
_PRIORITY = ["star", "touch toes", "left front kick", "right front kick", "squat", "kneel", "lunge", "sit",
             "stand on left leg", "stand on right leg", "bend forward", "lean back", "lean left", "lean right",
             "arms up", "left arm up", "right arm up", "arms out", "arms forward", "hands on hips",
             "hands on head", "arms crossed", "left punch", "right punch", "stride", "neutral stand"]
_HIDES = {  # a concept makes these facts redundant (substrings of concept / code names)
    "star": ["arms up", "hand above head", "hands wide", "feet wide", "hand out", "elbow straight"],
    "touch toes": ["bend forward", "hand below knee", "hand low", "upside down", "hand behind", "hands behind"],
    "left front kick": ["stand on right leg", "left foot", "left knee raised", "left knee straight"],
    "right front kick": ["stand on left leg", "right foot", "right knee raised", "right knee straight"],
    "squat": ["knee bent", "knees bent", "knee raised", "knees raised"], "kneel": ["knee down", "knee bent", "knees down", "knees bent"],
    "lunge": ["knee bent", "foot forward", "stride", "knee raised"], "sit": ["knee bent", "knee raised", "knees"],
    "stand on left leg": ["right foot lifted"], "stand on right leg": ["left foot lifted"],
    "arms up": ["hand above head", "hands above head"], "left arm up": ["left hand above head", "right hand low"],
    "right arm up": ["right hand above head", "left hand low"],
    "arms out": ["hand out", "hands out", "hands wide", "elbow straight", "elbows straight", "shoulder height"],
    "arms forward": ["hand forward", "hands forward", "shoulder height", "elbow straight", "elbows straight"],
    "hands on hips": ["elbow bent", "elbows bent", "hand low", "hands low"],
    "hands on head": ["hand on head", "hands on head", "elbow bent", "elbows bent", "above head"],
    "arms crossed": ["past midline", "elbow bent", "elbows bent"],
    "left punch": ["left elbow straight", "left hand forward", "left hand at shoulder"],
    "right punch": ["right elbow straight", "right hand forward", "right hand at shoulder"],
    "stride": ["foot forward"], "bend forward": ["upright", "upside down"], "lean back": ["upright"],
    "lean left": ["upright"], "lean right": ["upright"],
    "neutral stand": ["hand low", "hands low", "feet together", "upright", "straight", "standing"],
}
_SUBJECTS = [  # (subject, possessive, pronoun for a second sentence)
    ("a person", "their", "they"), ("someone", "their", "they"), ("the person", "their", "they"),
    ("a man", "his", "he"), ("a woman", "her", "she"), ("the man", "his", "he"), ("the woman", "her", "she"),
    ("the figure", "its", "it"), ("a figure", "its", "it"), ("a human", "their", "they"),
    ("an individual", "their", "they"), ("a guy", "his", "he"), ("a girl", "her", "she"), ("a boy", "his", "he"),
    ("the character", "their", "they"), ("an athlete", "their", "they"), ("a dancer", "their", "they"),
    ("a 3d figure", "its", "it"), ("a mannequin", "its", "it"), ("this person", "their", "they"),
    ("the subject", "their", "they"), ("a kid", "their", "they"), ("an avatar", "its", "it"),
    ("a young man", "his", "he"), ("an old woman", "her", "she"), ("a lady", "her", "she"),
]
_REFLEXIVE = {"his": "himself", "her": "herself", "their": "themselves", "its": "itself", "your": "yourself",
              "the": "oneself"}
_PREFIXES = ["a photo of", "an image of", "a picture of", "a render of", "a 3d model of", "a drawing of",
             "a snapshot of", "a still of", "a sketch of", "an illustration of"]
_IRREGULAR_3 = {"be": "is", "have": "has", "do": "does", "go": "goes"}
_IRREGULAR_ING = {"be": "being", "lie": "lying", "die": "dying", "tie": "tying"}
_DOUBLE = {"sit", "squat", "get", "put", "run", "step", "drop", "hop", "jog", "stop", "grip", "swim", "spin",
           "clap", "flip", "tip", "nod", "wrap", "skip", "slip", "trip", "hug", "tap", "pat", "bob", "snap",
           "grab", "drag", "wag", "shrug", "strut", "plop"}


def _v3(phrase: str, plural: bool = False) -> str:
    """Base-form verb phrase -> third person present ("squat down" -> "squats down"); " & " joins verbs."""
    if " & " in phrase:
        return " and ".join(_v3(p, plural) for p in phrase.split(" & "))
    w, _, rest = phrase.partition(" ")
    if plural:
        w = "are" if w == "be" else w
    elif w in _IRREGULAR_3:
        w = _IRREGULAR_3[w]
    elif w.endswith(("s", "sh", "ch", "x", "z", "o")):
        w += "es"
    elif len(w) > 1 and w.endswith("y") and w[-2] not in "aeiou":
        w = w[:-1] + "ies"
    else:
        w += "s"
    return w + (" " + rest if rest else "")


def _ving(phrase: str) -> str:
    """Base-form verb phrase -> gerund ("sit down" -> "sitting down"); " & " joins verbs."""
    if " & " in phrase:
        return " and ".join(_ving(p) for p in phrase.split(" & "))
    w, _, rest = phrase.partition(" ")
    if w in _IRREGULAR_ING:
        w = _IRREGULAR_ING[w]
    elif w in _DOUBLE:
        w = w + w[-1] + "ing"
    elif w.endswith("e") and not w.endswith(("ee", "ye", "oe")) and len(w) > 2:
        w = w[:-1] + "ing"
    else:
        w += "ing"
    return w + (" " + rest if rest else "")


def _and_join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _plural_noun(noun: str) -> bool:
    last = noun.split()[-1]
    return last.endswith("s") and last not in ("pelvis", "torso")


class _Fact:
    """One thing to say: verb phrases (base form), "with" phrases, noun phrases, a salience."""

    __slots__ = ("key", "v", "w", "n", "clauses", "slots", "salience")

    def __init__(self, key, v=(), w=(), n=(), clauses=(), slots=None, salience=1.0):
        self.key, self.v, self.w, self.n = key, list(v), list(w), list(n)
        self.clauses = list(clauses)  # (noun, adjective) pairs: "the left elbow" + "bent"
        self.slots = slots or {}
        self.salience = salience


def _concept_fact(name: str, m_row: dict) -> _Fact:
    lex = _LEX[_SIDED.get(name, name)]
    side = "left" if "left" in name else "right"
    lead = "left" if m_row["feet_front"] > 0 else "right"
    slots = {"side": side, "other": "right" if side == "left" else "left",
             "lead": lead, "trail": "right" if lead == "left" else "left"}
    return _Fact(name, lex["v"], lex["w"], lex["n"], slots=slots, salience=3.0)


def _build_state_facts() -> tuple[list, list]:
    """All body-part facts, built once: per suffix (left, right, both) and the global ones."""
    plural = {"elbow": "elbows", "knee": "knees", "hand": "hands", "foot": "feet"}
    sided = []
    for suffix, (part, adjs, verbs, sal) in _STATES.items():
        sing, plur = _PART[part]
        first, _, rest = suffix.partition(" ")
        both = _Fact(f"both {plural[first]} {rest}", [], clauses=[(nn, a) for nn in plur for a in adjs],
                     salience=sal * 1.2)
        one = [_Fact(f"{side} {suffix}", [v.replace("{s}", side) for v in verbs],
                     clauses=[(nn.replace("{s}", side), a) for nn in sing for a in adjs], salience=sal)
               for side in ("left", "right")]
        sided.append((suffix, one[0], one[1], both))
    glob = [(code, _Fact(code, verbs, clauses=[(nn, a) for nn in nouns for a in adjs], salience=sal))
            for code, (nouns, adjs, verbs, sal) in _GLOBAL_STATES.items()]
    return sided, glob


_SIDED_FACTS, _GLOBAL_FACTS = _build_state_facts()


def _state_facts(on: set) -> list[_Fact]:
    """Codes that hold -> body-part facts, left + right merged into "both" (PoseScript's aggregation)."""
    facts = []
    for suffix, left, right, both in _SIDED_FACTS:
        l, r = f"left {suffix}" in on, f"right {suffix}" in on
        if l and r:
            facts.append(both)
        elif l:
            facts.append(left)
        elif r:
            facts.append(right)
    facts += [f for code, f in _GLOBAL_FACTS if code in on]
    return facts


class _Writer:
    """Turns facts into text for one subject; every choice goes through ``rng``."""

    def __init__(self, rng: random.Random, subject: tuple | None, imperative: bool = False):
        self.rng = rng
        if imperative:
            self.subj, self.pos, self.pron = "", "your", "you"
        elif subject is None:
            self.subj, self.pos, self.pron = "", rng.choice(["the", "the", "their"]), "they"
        else:
            self.subj, self.pos, self.pron = subject
        self.plural = self.pron in ("they", "you")

    def fill(self, text: str, fact: _Fact) -> str:
        pos = self.pos if (self.pos == "your" or self.rng.random() < 0.7) else "the"
        out = text.replace("{p} ", (pos + " ") if pos else "").replace("{self}", _REFLEXIVE.get(pos, "oneself"))
        for k, v in fact.slots.items():
            out = out.replace("{" + k + "}", v)
        return re.sub(r"\s+", " ", out).strip()

    def verb(self, fact: _Fact, form: str, pronoun: bool = False) -> str:
        """form "v3" agrees with the subject (singular) or, with ``pronoun``, with "they" / "he"."""
        v = self.fill(self.rng.choice(fact.v), fact)
        if form == "v3":
            return _v3(v, pronoun and self.plural)
        return _ving(v) if form == "ving" else v.replace(" & ", " and ")

    def with_(self, fact: _Fact) -> str:
        if fact.clauses and (not fact.w or self.rng.random() < 0.7):
            noun, adj = self.rng.choice(fact.clauses)
            return self.fill(f"{noun} {adj}", fact)
        return self.fill(self.rng.choice(fact.w), fact)

    def clause(self, fact: _Fact) -> str:
        """A full clause: "his left elbow is bent" or "he squats"."""
        if fact.clauses and (not fact.v or self.rng.random() < 0.6):
            noun, adj = self.rng.choice(fact.clauses)
            noun = self.fill(noun, fact)
            return f"{noun} {'are' if _plural_noun(noun) else 'is'} {self.fill(adj, fact)}"
        return f"{self.pron} {self.verb(fact, 'v3', pronoun=True)}"

    def noun(self, fact: _Fact) -> str:
        return self.fill(self.rng.choice(fact.n), fact)

    def tail(self, extras: list[_Fact], form: str | None) -> str:
        """Attach the extra facts: ", raises both arms and ..." / " with both arms raised" / " while ..."."""
        if not extras:
            return ""
        rng = self.rng
        verbs, withs, during = [], [], []
        for f in extras:
            if form and f.v and (rng.random() < 0.45 or not (f.w or f.clauses)):
                verbs.append(f)
            elif f.w or f.clauses:
                withs.append(f)
            elif f.n:
                during.append(f)  # an action without a verb slot: "during a dance"
        out = ""
        if verbs:
            if form in ("v3", "base") and len(verbs) == 1 and rng.random() < 0.3:
                out += " while " + self.verb(verbs[0], "ving")
            else:
                vs = [self.verb(f, form) for f in verbs]
                out += (", " + ", ".join(vs[:-1]) if len(vs) > 1 else "") + " and " + vs[-1]
        if withs:
            ws = [self.with_(f) for f in withs]
            out += rng.choice([" with ", " with ", ", with ", ", "]) + _and_join(ws)
        for f in during:
            out += rng.choice([" during ", ", in the middle of ", " in "]) + self.noun(f)
        return out


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _finish(text: str, rng: random.Random, sentence: bool) -> str:
    text = re.sub(r"\s+", " ", text).strip().replace(" ,", ",")
    if sentence or rng.random() < 0.5:
        text = text[0].upper() + text[1:]
    if sentence and rng.random() < 0.85:
        text += "."
    return text


def _realise(facts: list[_Fact], action: dict | None, rng: random.Random) -> str:
    """Write the facts (``facts[0]`` is the main one); the clip's action leads or rides along."""
    if action is None:
        return _template(facts, rng)
    act = _Fact("action:" + action["name"], action["v"], [], action["n"], salience=5.0)
    if rng.random() < 0.7:
        return _template([act] + facts, rng)
    text = _template(facts, rng)
    dot = text.endswith(".")
    W = _Writer(rng, None)
    tail = rng.choice([f", while {W.verb(act, 'ving')}", f" during {W.noun(act)}", f", in the middle of {W.noun(act)}",
                       f" ({W.verb(act, 'ving')})", f", {W.verb(act, 'ving')}"])
    return text.rstrip(".") + tail + ("." if dot else "")


def _template(facts: list[_Fact], rng: random.Random) -> str:
    """Pick one of the templates and write the facts into it."""
    main, extras = facts[0], facts[1:]
    subject = rng.choice(_SUBJECTS)
    t = rng.random()
    has_v, has_n = bool(main.v), bool(main.n)
    if not has_v:
        # A body-part state as the main fact: "a person stands with the left elbow bent".
        W = _Writer(rng, subject if rng.random() < 0.7 else None)
        lead = rng.choice(["stands", "is standing", "poses", "is posing", "is shown", "appears", "holds a pose"]) \
            if W.subj else rng.choice(["standing", "posing", "", ""])
        if not W.subj and t < 0.4:
            return _finish(", ".join(W.with_(f) for f in [main] + extras), rng, False)
        if t < 0.7 or not W.subj:
            return _finish(f"{W.subj} {lead} with {_and_join([W.with_(f) for f in [main] + extras])}",
                           rng, bool(W.subj))
        return _finish(". ".join(_cap(W.clause(f)) for f in [main] + extras), rng, True)
    if t < 0.16:   # "A man squats, raises both arms and ..."
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} {W.verb(main, 'v3')}{W.tail(extras, 'v3')}", rng, True)
    if t < 0.28:   # "A woman is squatting with ..."
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} is {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, True)
    if t < 0.40:   # "someone squatting with both arms raised"
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)
    if t < 0.50:   # "squatting with both arms raised"
        W = _Writer(rng, None)
        return _finish(f"{W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)
    if t < 0.58:   # imperative: "Squat down and raise your arms."
        W = _Writer(rng, None, imperative=True)
        return _finish(f"{W.verb(main, 'base')}{W.tail(extras, 'base')}", rng, True)
    if t < 0.66 and has_n:   # "a deep squat with both arms raised"
        W = _Writer(rng, None)
        return _finish(f"{W.noun(main)}{W.tail(extras, None)}", rng, False)
    if t < 0.72:   # "a photo of a man squatting ..." / "a render of a deep squat"
        W = _Writer(rng, subject)
        pre = rng.choice(_PREFIXES)
        if has_n and rng.random() < 0.3:
            return _finish(f"{pre} {W.noun(main)}{W.tail(extras, None)}", rng, False)
        return _finish(f"{pre} {W.subj} {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)
    if t < 0.80 and main.w and not main.key.startswith("action"):   # "arms raised above the head, knees bent"
        W = _Writer(rng, subject if rng.random() < 0.3 else None)
        ws = [W.with_(f) if (f.w or f.clauses) else W.verb(f, "ving") for f in [main] + extras]
        return _finish(", ".join(ws), rng, False)
    if t < 0.88:   # several sentences: "A man squats. His left elbow is bent."
        W = _Writer(rng, subject)
        parts = [f"{W.subj} {W.verb(main, 'v3')}"] + [W.clause(f) for f in extras]
        return _finish(". ".join(_cap(p) for p in parts), rng, True)
    if t < 0.93 and extras and extras[0].v:   # "A person raises both arms while squatting."
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} {W.verb(extras[0], 'v3')} while {W.verb(main, 'ving')}{W.tail(extras[1:], None)}",
                       rng, True)
    if has_n and not main.key.startswith("action") and rng.random() < 0.5:   # "a woman in a deep squat"
        W = _Writer(rng, subject)
        return _finish(f"{W.subj} in {W.noun(main)}{W.tail(extras, None)}", rng, False)
    W = _Writer(rng, subject)   # "here, a man who is squatting"
    lead = rng.choice(["here,", "in this image,", "this shows", "we see", "the pose shows", ""])
    return _finish(f"{lead} {W.subj} who is {W.verb(main, 'ving')}{W.tail(extras, 'ving')}", rng, False)


def _select(con: set, on: set, m_row: dict, rng: random.Random, n_facts: int | None) -> list[_Fact]:
    """Most salient facts first: concepts, then postures, then body-part states drawn by salience."""
    n = n_facts if n_facts is not None else rng.choice([1, 2, 2, 3, 3, 3, 4, 4, 5])
    n = max(1, int(n))
    hidden = [h for c in con for h in _HIDES.get(c, [])]
    cons = [c for c in _PRIORITY if c in con and not any(h == c for h in hidden)]
    if len(cons) > 1 and rng.random() < 0.3:  # the main fact is not always the leg concept
        cons[0], cons[1] = cons[1], cons[0]
    facts = [_concept_fact(c, m_row) for c in cons]
    postures = [p for p in _POSTURES if p in on and not any(h in p for h in hidden)]
    for p in postures:
        if p != "standing" or not facts:
            lex = _LEX[p]
            facts.append(_Fact(p, lex["v"], lex["w"], lex["n"], salience=_POSTURES[p]))
    facts = facts[:n]
    if any("below knee" in c for c in on):
        hidden = hidden + ["hand low", "hands low"]
    pool = [f for f in _state_facts(on) if not any(h in f.key for h in hidden)]
    while len(facts) < n and pool:
        w = [f.salience for f in pool]
        i = rng.choices(range(len(pool)), weights=w)[0]
        facts.append(pool.pop(i))
    if not facts:
        facts = [_Fact("pose", ["pose", "strike a pose", "hold a pose", "stand"], ["posing"],
                       ["a pose", "a body pose", "a posture"])]
    return facts


def _as_rng(rng) -> random.Random:
    if isinstance(rng, random.Random):
        return rng
    if isinstance(rng, np.random.Generator):
        return random.Random(int(rng.integers(0, 2 ** 63 - 1)))
    if isinstance(rng, (int, np.integer)):
        return random.Random(int(rng))
    raise OohmgError(f"rng must be a random.Random, a numpy Generator or an int, got {type(rng).__name__}")


def _rows(joints):
    """Batched posecodes -> per-row (concepts, codes, measures) for the sentence writer."""
    J, _ = _as_joints(joints)
    m = posecodes(J)
    rules = _concept_rules(m)
    code_names = [k for k, v in m.items() if v.dtype == bool]
    C = np.stack([rules[c] for c in CONCEPTS], -1)
    S = np.stack([m[k] for k in code_names], -1)
    ff = m["feet_front"]
    for i in range(len(J)):
        yield ({CONCEPTS[k] for k in np.flatnonzero(C[i])}, {code_names[k] for k in np.flatnonzero(S[i])},
               {"feet_front": float(ff[i])})


def caption(joints, rng, n_facts: int | None = None, action: str | None = None) -> str:
    """One caption of one pose: ``(24, 3)`` joints (torch or numpy) -> str.

    rng: ``random.Random``, numpy ``Generator`` or int seed; n_facts: how many pose facts to say (default:
    1 to 5 at random; concepts first); action: a mocap clip name ("walk", "getup_facedown", "dance_a").
    """
    J, lead = _as_joints(joints)
    if len(J) != 1:
        raise OohmgError(f"caption() takes one pose (24, 3); use captions() for a batch, got shape {lead}")
    act = action_phrases(action) if action is not None else None
    r = _as_rng(rng)
    con, on, row = next(_rows(J))
    return _realise(_select(con, on, row, r, n_facts), act, r)


def captions(joints_batch, seed: int = 0, n_facts: int | None = None, actions=None) -> list[str]:
    """Captions of a batch ``(N, 24, 3)`` of joints: one per pose, pose ``i`` seeded by ``(seed, i)``.

    actions: None, one clip name for all, or a list of N names (None entries allowed). Deterministic for a
    fixed seed, independent of how the batch is split. About 10k captions a second.
    """
    J, lead = _as_joints(joints_batch)
    if len(lead) != 1:
        raise OohmgError(f"captions() takes a batch (N, 24, 3), got leading shape {lead}")
    if actions is None or isinstance(actions, str):
        actions = [actions] * len(J)
    if len(actions) != len(J):
        raise OohmgError(f"actions has {len(actions)} entries for {len(J)} poses")
    cache: dict = {}
    out = []
    for i, (con, on, row) in enumerate(_rows(J)):
        r = random.Random(int(seed) * 1_000_003 + i)
        a = actions[i]
        if a is not None and a not in cache:
            cache[a] = action_phrases(a)
        out.append(_realise(_select(con, on, row, r, n_facts), cache.get(a) if a is not None else None, r))
    return out


# ----------------------------------------------------------------------------------------------------
# 5. Poses: one hand-built pose per concept, jittered variants, and poses within joint limits
# ----------------------------------------------------------------------------------------------------
# A joint's rotation is written as a sequence of turns about its *own* (intrinsic) axes, in degrees:
# "z-55 x90" = first -55 deg about z, then 90 deg about the new x. Signs in the kit's frame (checked by
# FK in the tests): the rest pose is a T-pose with the left arm along +x, so a left shoulder turns about
# z to lower (-) or raise (+) the arm and about y to bring it forward (-); a hip flexes (thigh forward)
# about -x, a knee bends about +x, the spine bends forward about +x and leans left about -z. Poses given
# for the left side are mirrored to the right (``_sym``), mirror concepts come from ``mirror_pose``.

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


def _generator(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, random.Random):
        return np.random.default_rng(rng.getrandbits(64))
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise OohmgError(f"rng must be a numpy Generator, a random.Random or an int seed, got {type(rng).__name__}")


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
    g = _generator(rng)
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
    g = _generator(rng)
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
