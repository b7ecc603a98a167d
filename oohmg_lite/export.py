"""Export poses and motions to the formats animation tools open: BVH and glTF binary (GLB).

The paper's results are motions of an SMPL body (supplementary Sec. 2.2 and 2.7 show them as videos); a
student who wants to look at a generated motion in Blender, or hand it to a game engine, needs it in a
file those tools read. Two formats, both written without extra dependencies:

* **BVH** (:func:`write_bvh`, :func:`read_bvh`): the skeleton only. A ``HIERARCHY`` with the SMPL-24 tree
  (``skeleton.PARENTS``, offsets ``skeleton.REST_OFFSETS``), a ``ROOT`` with 6 channels, every other joint
  with 3 rotation channels in ``Zrotation Xrotation Yrotation`` order, then ``MOTION`` with
  ``Frame Time = 1 / fps``. **Units are metres** by default (``unit="m"``): Blender's importer
  (File > Import > Motion Capture) treats one file unit as one Blender unit (= 1 m) at its default scale
  1.0, so the mannequin comes in 1.7 m tall; pass ``unit="cm"`` for tools that expect centimetres
  (MotionBuilder, many CMU-style files) and import those into Blender with scale 0.01. The file is y-up,
  body facing +z, which is what Blender's importer assumes by default (forward -Z, up Y).
* **GLB** (:func:`write_glb`, :func:`read_glb`): the mannequin mesh skinned to a joint hierarchy, with an
  animation (a rotation quaternion per joint per frame, the root's translation) sampled at ``fps``. This
  is glTF 2.0 written by hand - JSON plus one binary buffer - because trimesh writes scenes but not
  skins or animations. ``mode="frames"`` instead writes one static mesh node per frame with trimesh.
  glTF keys are in seconds, not frames: in Blender set the scene's frame rate to ``fps`` *before*
  File > Import > glTF, or the importer spreads the keys over its default 24 fps.

Checked in Blender 3.4 (``blender -b``): the BVH imports as a 24-bone armature at the file's fps, and
the GLB as an armature with the skinned mannequin; joint positions at sampled frames match
``skeleton.forward_kinematics`` within 1e-6 m for both. The Khronos glTF validator reports no issue.

Both writers go through ``assets.atomic_write``: a reader never sees half a file, and a failed write
leaves nothing behind.
"""
from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path

import numpy as np
import torch

from .assets import atomic_write
from .errors import OohmgError
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_quaternion, quaternion_to_matrix
from .skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, REST_OFFSETS, check_poses

_UNITS = {"m": 1.0, "cm": 100.0}
# BVH channel order written for every joint. ZXY (twist about the bone last) is the order of most mocap
# BVH files (CMU); with it a rotation matrix is R = Rz(a) @ Rx(b) @ Ry(c).
EULER_ORDER = "ZXY"


# ---------------------------------------------------------------------------------------- input checks
def _motion(pose, trans, fps):
    """Validate and convert to float64 tensors: ``(T, 24, 3)`` pose, ``(T, 3)`` trans, float fps."""
    pose = check_poses(pose if torch.is_tensor(pose) else np.asarray(pose), "pose", lead="T?").detach().cpu().double()
    if pose.dim() == 2:
        pose = pose[None]
    T = pose.shape[0]
    if trans is None:
        trans = torch.zeros(T, 3, dtype=torch.float64)
    trans = torch.as_tensor(np.asarray(trans) if not torch.is_tensor(trans) else trans).detach().cpu().double()
    if trans.dim() == 1:
        trans = trans[None]
    if trans.shape != (T, 3):
        raise OohmgError(f"trans must have shape ({T}, 3) to match pose, got {tuple(trans.shape)}")
    if not torch.isfinite(trans).all():
        raise OohmgError("trans contains NaN or infinite values")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise OohmgError(f"fps must be a positive number, got {fps!r}") from None
    if not (fps > 0 and math.isfinite(fps)):
        raise OohmgError(f"fps must be a positive number, got {fps!r}")
    return pose, trans, fps


def _check_names(names) -> list[str]:
    names = list(names)
    if len(names) != NUM_JOINTS:
        raise OohmgError(f"names must hold {NUM_JOINTS} joint names, got {len(names)}")
    if len(set(names)) != len(names):
        raise OohmgError("joint names must be unique")
    for n in names:
        if not isinstance(n, str) or not re.fullmatch(r"[A-Za-z0-9_.:\-]+", n):
            raise OohmgError(f"joint name {n!r} must be non-empty without spaces or braces (BVH/glTF names)")
    return names


# ------------------------------------------------------------------------------------------------ Euler
def matrix_to_euler_zxy(R: torch.Tensor) -> torch.Tensor:
    """``(..., 3, 3)`` -> ``(..., 3)`` angles ``(z, x, y)`` in radians with ``R = Rz(z) Rx(x) Ry(y)``.

    Multiplying out, ``R[2,1] = sin x``, ``R[0,1] = -sin z cos x``, ``R[1,1] = cos z cos x``,
    ``R[2,0] = -cos x sin y``, ``R[2,2] = cos x cos y``. At gimbal lock (``cos x = 0``) only z + y or
    z - y is determined; we put it all in z (y = 0), where ``R[1,0] = sin z``, ``R[0,0] = cos z``.
    """
    sx = R[..., 2, 1].clamp(-1.0, 1.0)
    x = torch.asin(sx)
    locked = torch.sqrt(R[..., 2, 0] ** 2 + R[..., 2, 2] ** 2) < 1e-9
    z = torch.where(locked, torch.atan2(R[..., 1, 0], R[..., 0, 0]), torch.atan2(-R[..., 0, 1], R[..., 1, 1]))
    y = torch.where(locked, torch.zeros_like(x), torch.atan2(-R[..., 2, 0], R[..., 2, 2]))
    return torch.stack([z, x, y], -1)


def _axis_rotation(axis: str, angle: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    rows = {"X": [o, z, z, z, c, -s, z, s, c], "Y": [c, z, s, z, o, z, -s, z, c], "Z": [c, -s, z, s, c, z, z, z, o]}
    return torch.stack(rows[axis], -1).reshape(angle.shape + (3, 3))


def euler_to_matrix(angles: torch.Tensor, order: str) -> torch.Tensor:
    """``(..., 3)`` radians in the listed axis order -> ``(..., 3, 3)``, ``R = R_order[0] R_order[1] R_order[2]``.

    This is how BVH channels compose: the rotation channels, in the order they are listed, multiply
    left to right (the last listed axis is applied to the bone first).
    """
    R = _axis_rotation(order[0], angles[..., 0])
    for k in (1, 2):
        R = R @ _axis_rotation(order[k], angles[..., k])
    return R


# -------------------------------------------------------------------------------------------------- BVH
def _children(parents) -> list[list[int]]:
    kids = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


def _end_site(j: int, offsets: torch.Tensor) -> torch.Tensor:
    """A leaf's End Site: half the leaf's own bone again, along the same direction (the tip of the head,
    the toes, the finger tips), so Blender gives the leaf bone a sensible length."""
    return 0.5 * offsets[j]


def write_bvh(path, pose, trans=None, fps: float = 30.0, names=JOINT_NAMES, unit: str = "m") -> Path:
    """Write a motion as BVH.

    pose: ``(T, 24, 3)`` axis-angle (or one ``(24, 3)`` pose); trans: ``(T, 3)`` pelvis position in metres
    (default zeros); fps: frames per second (``Frame Time = 1 / fps``); names: the 24 bone names;
    unit: ``"m"`` (default, Blender at scale 1) or ``"cm"``. Joints are written depth first, the MOTION
    columns in that same order. Returns the path.
    """
    pose, trans, fps = _motion(pose, trans, fps)
    names = _check_names(names)
    if unit not in _UNITS:
        raise OohmgError(f"unit must be one of {sorted(_UNITS)}, got {unit!r}")
    s = _UNITS[unit]
    off = torch.round(REST_OFFSETS.double() * 1e6) / 1e6  # float32 -> the micrometre values it stands for
    kids = _children(PARENTS)
    order: list[int] = []  # depth-first joint order: the order of the MOTION columns
    lines = ["HIERARCHY"]

    def num(v):
        return " ".join(f"{float(x) * s:.6f}" for x in v)

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        order.append(j)
        lines.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {num(off[j])}")
        rot = " ".join(f"{a}rotation" for a in EULER_ORDER)
        lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {rot}" if j == 0 else f"{ind}  CHANNELS 3 {rot}")
        for c in kids[j]:
            emit(c, depth + 1)
        if not kids[j]:
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET {num(_end_site(j, off))}", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    emit(0, 0)
    # The root's OFFSET is written too, so the channels carry trans only: world pelvis = OFFSET + position.
    eul = torch.rad2deg(matrix_to_euler_zxy(axis_angle_to_matrix(pose)))[:, order]  # (T, 24, 3) degrees
    lines += ["MOTION", f"Frames: {pose.shape[0]}", f"Frame Time: {1.0 / fps:.10g}"]
    for t in range(pose.shape[0]):
        vals = [f"{float(x) * s:.6f}" for x in trans[t]] + [f"{float(a):.6f}" for a in eul[t].reshape(-1)]
        lines.append(" ".join(vals))
    text = "\n".join(lines) + "\n"
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def read_bvh(path, unit: str = "m", names=JOINT_NAMES):
    """Parse a BVH file (a small reader for files like :func:`write_bvh`'s and most mocap files).

    Returns ``(names, parents, offsets (J, 3) metres, fps, pose (T, J, 3) axis-angle, trans (T, 3) metres)``
    as float32 tensors. ``trans`` is the root's position channels (zeros if it has none), so that
    ``skeleton.forward_kinematics(pose, trans, offsets)`` reproduces the file. Joints come in file
    (depth-first) order, except when the file's joint names are exactly ``names`` (the kit's 24 by
    default): then they come in that order, as the kit's arrays expect. ``unit`` is the file's unit.
    """
    path = Path(path)
    if unit not in _UNITS:
        raise OohmgError(f"unit must be one of {sorted(_UNITS)}, got {unit!r}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise OohmgError(f"cannot read BVH file {path}: {e}") from None
    tok = _Tokens(path, text)
    jnames, parents, offsets, channels = _read_hierarchy(tok)
    frame_time, data = _read_motion(tok, sum(len(c) for c in channels))
    s = _UNITS[unit]
    R, trans = _channels_to_rotations(tok, jnames, channels, data, s)
    offsets = torch.tensor(offsets, dtype=torch.float64) / s
    pose = matrix_to_axis_angle(R)
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) < 1e-6 * fps:  # Frame Time is written rounded; 1 / 0.0333333333 is 30
        fps = float(round(fps))
    if sorted(jnames) == sorted(names) and list(jnames) != list(names):
        jnames, parents, offsets, pose = _in_order(names, jnames, parents, offsets, pose)
    return jnames, parents, offsets.float(), fps, pose.float(), trans.float()


class _Tokens:
    """A BVH file's whitespace-separated tokens, taken front to back; ``bad`` is the error naming the file."""

    def __init__(self, path: Path, text: str):
        self.path, self.tok, self.i = path, text.split(), 0

    def bad(self, msg: str) -> OohmgError:
        return OohmgError(f"{self.path} is not a valid BVH file: {msg}")

    def take(self) -> str:
        if self.i >= len(self.tok):
            raise self.bad("unexpected end of file")
        self.i += 1
        return self.tok[self.i - 1]

    def floats(self, n: int) -> list[float]:
        try:
            return [float(self.take()) for _ in range(n)]
        except ValueError:
            raise self.bad(f"expected {n} numbers near token {self.i}") from None


def _read_hierarchy(tok: _Tokens) -> tuple[list[str], list[int], list[list[float]], list[list[str]]]:
    """The ``HIERARCHY`` section: joint names, parents, offsets and channel lists, depth first."""
    if tok.take() != "HIERARCHY":
        raise tok.bad("it must start with HIERARCHY")
    jnames, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    if tok.take() != "ROOT":
        raise tok.bad("expected ROOT")
    pending = ("joint", tok.take())
    while True:
        if pending is not None:
            what, name = pending
            pending = None
            if tok.take() != "{":
                raise tok.bad(f"expected '{{' after {name}")
            if what == "end":
                _read_end_site(tok)
                continue
            offset, chans = _read_joint(tok, name)
            parents.append(stack[-1] if stack else -1)
            stack.append(len(jnames))
            jnames.append(name)
            offsets.append(offset)
            channels.append(chans)
            continue
        t = tok.take()
        if t == "JOINT":
            pending = ("joint", tok.take())
        elif t == "End":
            tok.take()  # "Site"
            pending = ("end", None)
        elif t == "}":
            if not stack:
                raise tok.bad("unbalanced '}'")
            stack.pop()
            if not stack:
                break
        else:
            raise tok.bad(f"unexpected token {t!r} in HIERARCHY")
    return jnames, parents, offsets, channels


def _read_joint(tok: _Tokens, name: str) -> tuple[list[float], list[str]]:
    """A ``ROOT`` / ``JOINT`` block's head, after its ``{``: ``OFFSET x y z`` and ``CHANNELS n ...``."""
    if tok.take() != "OFFSET":
        raise tok.bad(f"joint {name} has no OFFSET")
    offset = tok.floats(3)
    if tok.take() != "CHANNELS":
        raise tok.bad(f"joint {name} has no CHANNELS")
    try:
        n = int(tok.take())
    except ValueError:
        raise tok.bad(f"joint {name}: channel count is not a number") from None
    return offset, [tok.take() for _ in range(n)]


def _read_end_site(tok: _Tokens) -> None:
    """An ``End Site`` block, after its ``{``: its OFFSET is read and dropped (the leaf has no channels)."""
    if tok.take() != "OFFSET":
        raise tok.bad("End Site without OFFSET")
    tok.floats(3)
    if tok.take() != "}":
        raise tok.bad("End Site not closed")


def _read_motion(tok: _Tokens, width: int) -> tuple[float, torch.Tensor]:
    """The ``MOTION`` section: ``(Frame Time, (T, width) channel values)``."""
    if tok.take() != "MOTION" or tok.take() != "Frames:":
        raise tok.bad("expected 'MOTION' and 'Frames:' after the hierarchy")
    try:
        T = int(tok.take())
        if tok.take() != "Frame" or tok.take() != "Time:":
            raise tok.bad("expected 'Frame Time:'")
        frame_time = float(tok.take())
    except ValueError:
        raise tok.bad("Frames / Frame Time are not numbers") from None
    if frame_time <= 0:
        raise tok.bad(f"Frame Time must be positive, got {frame_time}")
    data = np.array(tok.tok[tok.i:tok.i + T * width], dtype=np.float64) if T * width else np.zeros(0)
    if data.size != T * width:
        raise tok.bad(f"MOTION holds {data.size} numbers, expected {T} frames x {width} channels")
    return frame_time, torch.from_numpy(data.reshape(T, width))


def _channels_to_rotations(tok: _Tokens, jnames: list[str], channels: list[list[str]], data: torch.Tensor,
                           s: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``(T, J, 3, 3)`` joint rotations from each joint's Euler channels (in its own order) and ``(T, 3)``
    root translation from the root's position channels, in metres (``s`` file units per metre)."""
    T, J = data.shape[0], len(jnames)
    R = torch.eye(3, dtype=torch.float64).repeat(T, J, 1, 1)
    trans = torch.zeros(T, 3, dtype=torch.float64)
    col = 0
    for j, ch in enumerate(channels):
        rot_axes, rot_cols = "", []
        for c in ch:
            if c.endswith("position"):
                if j != 0:
                    raise tok.bad(f"position channels on non-root joint {jnames[j]} are not supported")
                trans[:, "XYZ".index(c[0].upper())] = data[:, col] / s
            elif c.endswith("rotation"):
                rot_axes += c[0].upper()
                rot_cols.append(col)
            else:
                raise tok.bad(f"unknown channel {c!r}")
            col += 1
        if rot_axes:
            if len(rot_axes) != 3 or set(rot_axes) != set("XYZ"):
                raise tok.bad(f"joint {jnames[j]} must have 3 rotation channels X, Y, Z, got {rot_axes}")
            R[:, j] = euler_to_matrix(torch.deg2rad(data[:, rot_cols]), rot_axes)
    return R, trans


def _in_order(names, jnames, parents, offsets, pose):
    """The file's joints put in the order of ``names`` (the same set): names, parents, offsets, pose."""
    perm = [jnames.index(n) for n in names]  # file order -> requested order
    inv = {old: new for new, old in enumerate(perm)}
    parents = [inv[parents[old]] if parents[old] >= 0 else -1 for old in perm]
    return list(names), parents, offsets[perm], pose[:, perm]


# -------------------------------------------------------------------------------------------------- GLB
# glTF 2.0 constants (spec Sec. 3.6 "Accessors", 3.7 "Meshes"); a GLB is a 12-byte header and two chunks.
_GLB_MAGIC, _GLB_VERSION = 0x46546C67, 2  # b"glTF"
_CHUNK_JSON, _CHUNK_BIN = 0x4E4F534A, 0x004E4942
_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_NP_OF = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16, _UINT: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class _Buffer:
    """Collects arrays into one binary buffer, one bufferView and accessor per array, 4-byte aligned."""

    def __init__(self):
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, arr: np.ndarray, kind: str, ctype: int, target: int | None = None, minmax: bool = False,
            normalized: bool = False) -> int:
        arr = np.ascontiguousarray(arr, dtype=_NP_OF[ctype])
        self.blob += b"\0" * (-len(self.blob) % 4)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": arr.nbytes}
        if target is not None:
            view["target"] = target
        self.blob += arr.tobytes()
        self.views.append(view)
        acc = {"bufferView": len(self.views) - 1, "componentType": ctype, "count": int(arr.shape[0]), "type": kind}
        if normalized:
            acc["normalized"] = True
        if minmax:  # required for POSITION and for animation sampler inputs
            flat = arr.reshape(arr.shape[0], -1)
            acc["min"] = [float(x) for x in flat.min(0)]
            acc["max"] = [float(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _skin_weights(body, V: int):
    """``(V, 4)`` joint indices and ``(V, 4)`` weights (rows sum to 1) of a body's linear blend skinning."""
    if hasattr(body, "vertex_joint"):  # the mannequin: every vertex rigidly follows one joint
        idx = np.zeros((V, 4), np.uint8)
        idx[:, 0] = np.asarray(body.vertex_joint)
        w = np.zeros((V, 4), np.float32)
        w[:, 0] = 1.0
        return idx, w
    lbs = getattr(getattr(body, "_model", None), "lbs_weights", None)
    if lbs is None:
        raise OohmgError(f"body {getattr(body, 'name', body)!r} has no skinning weights; use mode='frames'")
    lbs = torch.as_tensor(lbs).float()
    w, idx = lbs.topk(4, dim=-1)  # glTF's JOINTS_0/WEIGHTS_0 carry 4 influences per vertex
    w = w / w.sum(-1, keepdim=True)
    return idx.numpy().astype(np.uint8), w.numpy().astype(np.float32)


def _xyzw(R: torch.Tensor) -> np.ndarray:
    """``(..., 3, 3)`` -> ``(..., 4)`` glTF quaternions, ``(x, y, z, w)`` order (the kit's are ``(w, x, y, z)``)."""
    q = matrix_to_quaternion(R)
    return q[..., [1, 2, 3, 0]].numpy().astype(np.float32)


def write_glb(path, pose, trans=None, fps: float = 30.0, body=None, mode: str = "animation",
              names=JOINT_NAMES) -> Path:
    """Write the body's motion as a glTF binary (``.glb``).

    pose ``(T, 24, 3)`` axis-angle, trans ``(T, 3)`` pelvis position, fps frames per second, body a
    ``body.Body`` (default ``body.load_body()``, the mannequin). ``mode="animation"`` (default): one
    mesh skinned to a 24-node joint hierarchy in the rest pose, and one animation whose LINEAR samplers
    hold a rotation per joint and the root translation at times ``t / fps``; Blender imports it as an
    armature with an action. ``mode="frames"``: one static mesh node per frame, written by trimesh, for
    viewers without skinning. The fps is kept in ``asset.extras.fps`` (glTF itself has no frame rate).
    """
    pose, trans, fps = _motion(pose, trans, fps)
    names = _check_names(names)
    if mode not in ("animation", "frames"):
        raise OohmgError(f"mode must be 'animation' or 'frames', got {mode!r}")
    if body is None:
        from .body import load_body  # body is a lower layer; imported here so BVH export needs no mesh
        body = load_body()
    if mode == "frames":
        data = _frames_glb(pose, trans, fps, body)
        return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))

    with torch.no_grad():
        rest = body.forward(torch.zeros(NUM_JOINTS, 3, dtype=torch.float64))
    rest_j = rest.joints.double()                    # (24, 3) rest joints: the bind pose, pelvis at its origin
    offsets = rest_j.clone()
    offsets[1:] = rest_j[1:] - rest_j[PARENTS[1:]]
    buf = _Buffer()                                  # the accessors below are added in the file's order
    primitive = _skinned_primitive(buf, body, rest.vertices.double().numpy())
    skin = _skin(buf, rest_j)
    samplers, channels = _animation(buf, pose, trans, offsets, fps)
    gltf = {
        "asset": {"version": "2.0", "generator": "oohmg_lite.export", "extras": {"fps": fps, "frames": pose.shape[0]}},
        "scene": 0,
        "scenes": [{"nodes": [0, NUM_JOINTS]}],
        "nodes": _joint_nodes(names, offsets) + [{"name": getattr(body, "name", "body"), "mesh": 0, "skin": 0}],
        "meshes": [{"name": getattr(body, "name", "body"), "primitives": [primitive]}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1],
                                                                "metallicFactor": 0.0, "roughnessFactor": 0.8}}],
        "skins": [skin],
        "animations": [{"name": "motion", "samplers": samplers, "channels": channels}],
        "accessors": buf.accessors,
        "bufferViews": buf.views,
        "buffers": [{"byteLength": len(buf.blob) + (-len(buf.blob) % 4)}],
    }
    data = _pack_glb(gltf, bytes(buf.blob))
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def _frames_glb(pose: torch.Tensor, trans: torch.Tensor, fps: float, body) -> bytes:
    """``mode="frames"``: a GLB of one static mesh node per frame, written by trimesh."""
    import trimesh
    scene = trimesh.Scene()
    for t in range(pose.shape[0]):
        scene.add_geometry(body.mesh(pose[t].float(), trans[t].float()), geom_name=f"frame_{t:04d}",
                           node_name=f"frame_{t:04d}")
    scene.metadata["fps"] = fps
    return scene.export(file_type="glb")


def _skinned_primitive(buf: _Buffer, body, rest_v: np.ndarray) -> dict:
    """The mesh primitive in the rest pose: positions, normals, 4 joint influences per vertex, colours
    (when the body has them) and triangle indices."""
    import trimesh  # only for the rest mesh's vertex normals
    normals = trimesh.Trimesh(rest_v, body.faces, process=False).vertex_normals
    jidx, jw = _skin_weights(body, rest_v.shape[0])
    attrs = {"POSITION": buf.add(rest_v, "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True),
             "NORMAL": buf.add(normals, "VEC3", _FLOAT, _ARRAY_BUFFER),
             "JOINTS_0": buf.add(jidx, "VEC4", _UBYTE, _ARRAY_BUFFER),
             "WEIGHTS_0": buf.add(jw, "VEC4", _FLOAT, _ARRAY_BUFFER)}
    if getattr(body, "vertex_colors", None) is not None:
        attrs["COLOR_0"] = buf.add(np.asarray(body.vertex_colors, np.uint8), "VEC4", _UBYTE, _ARRAY_BUFFER,
                                   normalized=True)
    indices = buf.add(np.asarray(body.faces).reshape(-1), "SCALAR", _UINT, _ELEMENT_ARRAY_BUFFER)
    return {"attributes": attrs, "indices": indices, "material": 0, "mode": 4}


def _skin(buf: _Buffer, rest_j: torch.Tensor) -> dict:
    """The skin: the 24 joint nodes and their inverse bind matrices. The bind pose has identity rotations,
    so each inverse bind matrix only undoes the joint's rest position ``rest_j (24, 3)``."""
    ibm = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -rest_j.numpy()
    ibm_acc = buf.add(ibm.transpose(0, 2, 1).reshape(NUM_JOINTS, 16), "MAT4", _FLOAT)  # column-major
    return {"name": "smpl24", "joints": list(range(NUM_JOINTS)), "skeleton": 0, "inverseBindMatrices": ibm_acc}


def _joint_nodes(names: list[str], offsets: torch.Tensor) -> list[dict]:
    """Nodes 0-23: the joint hierarchy (``skeleton.PARENTS``), each at its rest offset from its parent."""
    kids = _children(PARENTS)
    nodes = []
    for j in range(NUM_JOINTS):
        node = {"name": names[j], "translation": [float(x) for x in offsets[j]]}
        if kids[j]:
            node["children"] = kids[j]
        nodes.append(node)
    return nodes


def _animation(buf: _Buffer, pose: torch.Tensor, trans: torch.Tensor, offsets: torch.Tensor,
               fps: float) -> tuple[list[dict], list[dict]]:
    """The animation's samplers and channels: sampler k drives joint k's rotation, the last one the pelvis
    translation, all keyed at ``t / fps`` seconds."""
    times = buf.add(np.arange(pose.shape[0], dtype=np.float32) / np.float32(fps), "SCALAR", _FLOAT, minmax=True)
    quats = _xyzw(axis_angle_to_matrix(pose))        # (T, 24, 4)
    samplers, channels = [], []
    for j in range(NUM_JOINTS):
        samplers.append({"input": times, "output": buf.add(quats[:, j], "VEC4", _FLOAT), "interpolation": "LINEAR"})
        channels.append({"sampler": j, "target": {"node": j, "path": "rotation"}})
    root_t = (trans + offsets[0]).numpy()
    samplers.append({"input": times, "output": buf.add(root_t, "VEC3", _FLOAT), "interpolation": "LINEAR"})
    channels.append({"sampler": NUM_JOINTS, "target": {"node": 0, "path": "translation"}})
    return samplers, channels


def _pack_glb(gltf: dict, blob: bytes) -> bytes:
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)      # the JSON chunk is padded with spaces, the BIN chunk with zeros
    blob += b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (struct.pack("<III", _GLB_MAGIC, _GLB_VERSION, total) + struct.pack("<II", len(js), _CHUNK_JSON) + js
            + struct.pack("<II", len(blob), _CHUNK_BIN) + blob)


# ------------------------------------------------------------------------------------------- GLB reader
def read_glb(path) -> tuple[dict, bytes]:
    """Parse a ``.glb`` into ``(gltf JSON dict, BIN chunk bytes)``, checking the container: magic,
    version 2, total length = file size, chunk types and lengths, 4-byte alignment."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise OohmgError(f"cannot read {path}: {e.strerror}") from None

    def bad(msg):
        return OohmgError(f"{path} is not a valid GLB file: {msg}")

    if len(data) < 20:
        raise bad("shorter than a GLB header")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC:
        raise bad("wrong magic (expected b'glTF')")
    if version != _GLB_VERSION:
        raise bad(f"version {version}, expected 2")
    if length != len(data):
        raise bad(f"header says {length} bytes, the file has {len(data)}")
    chunks, pos = [], 12
    while pos < length:
        if pos + 8 > length:
            raise bad("truncated chunk header")
        clen, ctype = struct.unpack_from("<II", data, pos)
        if clen % 4 or pos + 8 + clen > length:
            raise bad(f"chunk at byte {pos} has a bad length {clen}")
        chunks.append((ctype, data[pos + 8:pos + 8 + clen]))
        pos += 8 + clen
    if not chunks or chunks[0][0] != _CHUNK_JSON:
        raise bad("the first chunk must be JSON")
    try:
        gltf = json.loads(chunks[0][1].decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise bad(f"JSON chunk does not parse: {e}") from None
    blob = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _CHUNK_BIN else b""
    if gltf.get("asset", {}).get("version") != "2.0":
        raise bad("asset.version must be '2.0'")
    return gltf, blob


def accessor_array(gltf: dict, blob: bytes, index: int) -> np.ndarray:
    """Accessor ``index`` as an ``(count, width)`` array (``(count,)`` for SCALAR), tightly packed views only."""
    acc = gltf["accessors"][index]
    view = gltf["bufferViews"][acc["bufferView"]]
    width = _WIDTH[acc["type"]]
    dtype = np.dtype(_NP_OF[acc["componentType"]])
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    n = acc["count"] * width
    if start + n * dtype.itemsize > view.get("byteOffset", 0) + view["byteLength"] or "byteStride" in view:
        raise OohmgError(f"accessor {index} does not fit its bufferView (or is interleaved: not supported)")
    arr = np.frombuffer(blob, dtype=dtype, count=n, offset=start)
    return arr.reshape(acc["count"], width) if width > 1 else arr.copy()


def _sample(times: np.ndarray, values: np.ndarray, t: float, rotation: bool) -> np.ndarray:
    """LINEAR sampler at time ``t`` (spec: lerp for translations, slerp for rotations), clamped at the ends."""
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))
    if k == len(times) - 1 or t <= times[0]:
        return values[k if t > times[0] else 0].astype(np.float64)
    a = (t - times[k]) / (times[k + 1] - times[k])
    v0, v1 = values[k].astype(np.float64), values[k + 1].astype(np.float64)
    if not rotation:
        return (1 - a) * v0 + a * v1
    if v0 @ v1 < 0:
        v1 = -v1
    om = math.acos(min(1.0, float(v0 @ v1)))
    if om < 1e-8:
        return v0
    return (math.sin((1 - a) * om) * v0 + math.sin(a * om) * v1) / math.sin(om)


def _trs_matrix(node: dict, rot=None, tr=None) -> np.ndarray:
    M = np.eye(4)
    if "matrix" in node:
        return np.asarray(node["matrix"], float).reshape(4, 4).T
    x, y, z, w = node.get("rotation", [0, 0, 0, 1]) if rot is None else rot
    M[:3, :3] = quaternion_to_matrix(torch.tensor([w, x, y, z], dtype=torch.float64)).numpy()
    M[:3, :3] *= np.asarray(node.get("scale", [1, 1, 1]))[None, :]
    M[:3, 3] = node.get("translation", [0, 0, 0]) if tr is None else tr
    return M


def glb_world_transforms(gltf: dict, blob: bytes, time: float, animation: int = 0) -> np.ndarray:
    """``(N, 4, 4)`` world matrix of every node at ``time`` seconds of an animation (node TRS + channels)."""
    anim = gltf.get("animations", [])
    over = {}
    if anim:
        a = anim[animation]
        for ch in a["channels"]:
            s = a["samplers"][ch["sampler"]]
            if s.get("interpolation", "LINEAR") != "LINEAR":
                raise OohmgError("only LINEAR animation samplers are supported")
            path = ch["target"]["path"]
            val = _sample(accessor_array(gltf, blob, s["input"]), accessor_array(gltf, blob, s["output"]),
                          time, path == "rotation")
            over.setdefault(ch["target"]["node"], {})[path] = val
    nodes = gltf["nodes"]
    world = np.tile(np.eye(4), (len(nodes), 1, 1))

    def visit(i, parent):
        o = over.get(i, {})
        world[i] = parent @ _trs_matrix(nodes[i], o.get("rotation"), o.get("translation"))
        for c in nodes[i].get("children", []):
            visit(c, world[i])

    for root in gltf["scenes"][gltf.get("scene", 0)]["nodes"]:
        visit(root, np.eye(4))
    return world


def glb_joint_positions(path, frames) -> torch.Tensor:
    """``(F, J, 3)`` positions of the skin's joints at the given frames of a GLB written by :func:`write_glb`
    (frame ``t`` is at ``t / asset.extras.fps`` seconds), recomputed from the file alone."""
    gltf, blob = read_glb(path)
    fps = float(gltf["asset"].get("extras", {}).get("fps", 30.0))
    joints = gltf["skins"][0]["joints"]
    out = [glb_world_transforms(gltf, blob, t / fps)[joints, :3, 3] for t in frames]
    return torch.tensor(np.stack(out), dtype=torch.float32)


def glb_skinned_vertices(path, frame: int) -> torch.Tensor:
    """``(V, 3)`` vertices of the skinned mesh at a frame: linear blend skinning as a glTF viewer does it,
    ``v = sum_k w_k  world[joint_k] @ inverseBind[joint_k] @ v_rest``."""
    gltf, blob = read_glb(path)
    fps = float(gltf["asset"].get("extras", {}).get("fps", 30.0))
    skin, prim = gltf["skins"][0], gltf["meshes"][0]["primitives"][0]
    world = glb_world_transforms(gltf, blob, frame / fps)[skin["joints"]]
    ibm = accessor_array(gltf, blob, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    skin_m = world @ ibm                                          # (J, 4, 4)
    v = accessor_array(gltf, blob, prim["attributes"]["POSITION"]).astype(np.float64)
    jidx = accessor_array(gltf, blob, prim["attributes"]["JOINTS_0"]).astype(np.int64)
    w = accessor_array(gltf, blob, prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
    vh = np.c_[v, np.ones(len(v))]
    M = (w[..., None, None] * skin_m[jidx]).sum(1)                # (V, 4, 4)
    return torch.tensor((M @ vh[..., None])[:, :3, 0], dtype=torch.float32)
