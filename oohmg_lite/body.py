"""The body: a posable 3D mesh on the SMPL-24 skeleton (the "SMPL mesh" step of the original pipeline).

Paper, supplementary Sec. 1, original pipeline: "the 3D pose representation is first used to generate
the 3D meshes by SMPL". SMPL itself is licensed and cannot ship, so the kit has two bodies behind one
interface:

* ``Mannequin`` (the default, no file needed): an artist's ball-jointed mannequin built once with trimesh
  in the rest pose (capsules for the limb bones, ellipsoids for pelvis, belly, chest and head, a nose so
  that front and back read in renders). Every vertex is rigidly attached to one joint and follows that
  joint's global transform from ``skeleton.forward_kinematics``; the spheres that close each capsule are
  centred on the joints, so the parts stay joined however the joints turn.
* ``SMPLBody``: the real SMPL model through the ``smplx`` package, for users who have the model file
  (``load_body("smpl", model_path=...)`` or the environment variable ``OOHMG_SMPL_MODEL``).

Both take ``(..., 24, 3)`` axis-angle poses in the kit's frame (metres, y up, facing +z, +x the body's
left) and return differentiable ``(..., V, 3)`` vertices and ``(..., 24, 3)`` joints. With ``trans=None``
the pelvis joint sits at the origin, with ``trans`` it sits at ``trans``, as in ``forward_kinematics``.
"""
from __future__ import annotations

import contextlib
import io
import os
import pickle
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
import trimesh

from . import skeleton
from .errors import OohmgError

SMPL_ENV = "OOHMG_SMPL_MODEL"
SMPL_URL = "https://smpl.is.tue.mpg.de"
# One warm wood tone for the whole mannequin; the nose a little darker so the face reads at 64 px.
SKIN_RGB = (196, 150, 108)
NOSE_RGB = (150, 105, 75)


class BodyOutput(NamedTuple):
    vertices: torch.Tensor  # (..., V, 3)
    joints: torch.Tensor    # (..., 24, 3)


def _check_pose(pose, trans):
    if not isinstance(pose, torch.Tensor):
        raise OohmgError(f"pose must be a torch.Tensor of shape (..., 24, 3), got {type(pose).__name__}")
    skeleton.check_poses(pose, "pose", lead="...")
    if trans is not None:
        if not isinstance(trans, torch.Tensor):
            trans = torch.as_tensor(trans, dtype=pose.dtype)
        if trans.shape[-1:] != (3,):
            raise OohmgError(f"trans must have shape (..., 3), got {tuple(trans.shape)}")
        if not torch.isfinite(trans).all():
            raise OohmgError("trans contains NaN or infinite values")
    return trans


class Body:
    """What every body offers. Subclasses set ``faces``, ``vertex_colors`` and implement ``forward``.

    name: str; faces: ``(F, 3)`` int64; vertex_colors: ``(V, 4)`` uint8 RGBA; num_vertices: V.
    """

    name: str = "body"
    faces: np.ndarray
    vertex_colors: np.ndarray

    @property
    def num_vertices(self) -> int:
        return int(self.vertex_colors.shape[0])

    def forward(self, pose: torch.Tensor, trans: torch.Tensor | None = None) -> BodyOutput:
        """``pose (..., 24, 3)`` axis-angle, ``trans (..., 3)`` pelvis position -> ``BodyOutput``."""
        raise NotImplementedError

    def __call__(self, pose: torch.Tensor, trans: torch.Tensor | None = None) -> BodyOutput:
        return self.forward(pose, trans)

    def mesh(self, pose, trans=None) -> trimesh.Trimesh:
        """One posed ``trimesh.Trimesh`` (with the vertex colours) from a ``(24, 3)`` pose."""
        pose = torch.as_tensor(pose, dtype=torch.float32)
        if pose.shape != (skeleton.NUM_JOINTS, 3):
            raise OohmgError(f"mesh() takes one pose of shape (24, 3), got {tuple(pose.shape)}")
        trans = None if trans is None else torch.as_tensor(trans, dtype=torch.float32)
        with torch.no_grad():
            v = self.forward(pose, trans).vertices.numpy()
        # process=False: merging coincident vertices of touching parts would break their watertightness.
        return trimesh.Trimesh(v, self.faces, vertex_colors=self.vertex_colors, process=False)

    @staticmethod
    def skeleton_segments(joints: torch.Tensor) -> torch.Tensor:
        """``(..., 24, 3)`` joints -> ``(..., 23, 2, 3)`` bone segments (parent, child) for line drawings."""
        if joints.shape[-2:] != (skeleton.NUM_JOINTS, 3):
            raise OohmgError(f"joints must have shape (..., 24, 3), got {tuple(joints.shape)}")
        child = list(range(1, skeleton.NUM_JOINTS))
        parent = [skeleton.PARENTS[j] for j in child]
        return torch.stack([joints[..., parent, :], joints[..., child, :]], -2)


# ---------------------------------------------------------------------------------------------------
# The mannequin: geometry in the rest pose (pelvis at the origin, T-pose, facing +z)
# ---------------------------------------------------------------------------------------------------

def _frame(axis: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Rotation whose z column is ``axis`` and whose x column is ``side`` made orthogonal to it."""
    z = axis / np.linalg.norm(axis)
    x = side - z * (side @ z)
    if np.linalg.norm(x) < 1e-6:  # side parallel to the bone: any perpendicular will do
        x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


def _limb(p0, p1, r0, r1, side=(0.0, 0.0, 1.0), squash=1.0, sections=10, cap=3) -> trimesh.Trimesh:
    """A tapered capsule from ``p0`` (radius ``r0``) to ``p1`` (radius ``r1``): a closed surface of
    revolution. Its end caps are spheres centred on ``p0`` and ``p1``, so a part centred on a joint keeps
    touching its neighbour at any joint angle. ``squash`` scales the cross-section along the axis
    perpendicular to ``side`` (flat hands and feet)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = np.linalg.norm(p1 - p0)
    t = np.linspace(-np.pi / 2, 0.0, cap + 1)
    bottom = np.c_[r0 * np.cos(t), r0 * np.sin(t)]
    top = np.c_[r1 * np.cos(-t[::-1]), length + r1 * np.sin(-t[::-1])]
    profile = np.concatenate([bottom, top])
    profile[[0, -1], 0] = 0.0  # poles exactly on the axis so the surface closes
    m = trimesh.creation.revolve(profile, sections=sections)
    v = m.vertices * np.array([1.0, squash, 1.0])
    return trimesh.Trimesh(v @ _frame(p1 - p0, np.asarray(side, float)).T + p0, m.faces, process=False)


def _ellipsoid(centre, radii, subdivisions=2) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return trimesh.Trimesh(m.vertices * np.asarray(radii) + np.asarray(centre), m.faces, process=False)


def _mannequin_parts(J: np.ndarray) -> list[tuple[int, trimesh.Trimesh, tuple]]:
    """``(joint, part, rgb)`` for every part; ``J`` are the ``(24, 3)`` rest joints. Sizes in metres, for
    the kit's ~1.78 m skeleton (soles about 6 cm below the foot joints, crown 20 cm above the head joint)."""
    ji = skeleton.JOINT_INDEX
    parts = []

    def add(name, mesh, rgb=SKIN_RGB):
        parts.append((ji[name], mesh, rgb))

    # Trunk: one flattened capsule per spine joint, overlapping, so that bending the spine bends the
    # trunk while it reads as one smooth torso.
    def trunk(a, b, r0, r1, depth=0.7):
        return _limb(a, b, r0, r1, side=(1, 0, 0), squash=depth, sections=12)

    add("pelvis", trunk(J[0] + (0, -0.04, -0.01), J[0] + (0, 0.06, -0.01), 0.15, 0.14))
    add("spine1", trunk(J[3] + (0, -0.02, 0.01), J[6], 0.135, 0.135))
    add("spine2", trunk(J[6], J[9] + (0, 0.03, 0), 0.14, 0.155))
    add("spine3", trunk(J[9] + (0, 0.0, -0.01), J[9] + (0, 0.07, -0.015), 0.165, 0.17, depth=0.68))
    add("neck", _limb(J[12] - (0, 0.04, 0), J[15], 0.055, 0.05))
    head_c = J[15] + (0, 0.085, 0.01)
    add("head", _ellipsoid(head_c, (0.085, 0.115, 0.1), subdivisions=2))
    add("head", _ellipsoid(head_c + (0, -0.01, 0.1), (0.018, 0.028, 0.028), subdivisions=1), NOSE_RGB)
    for s, sign in (("left", 1.0), ("right", -1.0)):
        def j(n):
            return J[ji[f"{s}_{n}"]]
        # Arms (T-pose along +-x): collar bone to the shoulder, upper arm, forearm, flat palm and fingers.
        add(f"{s}_collar", _limb(j("collar") + (0, 0.01, 0), j("shoulder"), 0.055, 0.058))
        add(f"{s}_shoulder", _limb(j("shoulder"), j("elbow"), 0.056, 0.045))
        add(f"{s}_elbow", _limb(j("elbow"), j("wrist"), 0.044, 0.034))
        add(f"{s}_wrist", _limb(j("wrist"), j("hand"), 0.036, 0.042, side=(0, 0, 1), squash=0.5))
        tip = j("hand") + 0.085 * (j("hand") - j("wrist")) / np.linalg.norm(j("hand") - j("wrist"))
        add(f"{s}_hand", _limb(j("hand"), tip, 0.04, 0.028, side=(0, 0, 1), squash=0.45))
        # Legs: thigh, shin, then a foot from the heel to the ball and the toes, flat, soles level.
        add(f"{s}_hip", _limb(j("hip"), j("knee"), 0.085, 0.058))
        add(f"{s}_knee", _limb(j("knee"), j("ankle"), 0.056, 0.04))
        heel = j("ankle") + (0, -0.06, -0.045)
        ball = j("foot")
        add(f"{s}_ankle", _limb(heel, ball, 0.04, 0.046, side=(1, 0, 0), squash=0.6))
        add(f"{s}_foot", _limb(ball, ball + (0.004 * sign, -0.003, 0.035), 0.044, 0.03, side=(1, 0, 0),
                               squash=0.55))
    return parts


class Mannequin(Body):
    """The kit's default body (see the module docstring): 25 closed parts, 3256 faces, 1678 vertices.

    Vertices are stored grouped by joint, so posing is 24 small matrix products:
    ``v = G_j (v_rest - J_j^rest) + J_j`` for the vertices of joint ``j``.
    """

    name = "mannequin"

    def __init__(self):
        J = skeleton.rest_joints().double().numpy()
        parts = sorted(_mannequin_parts(J), key=lambda p: p[0])  # stable: parts of a joint stay in order
        verts, faces, colors, joint_of = [], [], [], []
        offset = 0
        for j, m, rgb in parts:
            verts.append(m.vertices)
            faces.append(m.faces + offset)
            colors.append(np.tile((*rgb, 255), (len(m.vertices), 1)))
            joint_of.append(np.full(len(m.vertices), j))
            offset += len(m.vertices)
        self.rest_vertices = np.concatenate(verts).astype(np.float32)     # (V, 3)
        self.faces = np.concatenate(faces).astype(np.int64)               # (F, 3)
        self.vertex_colors = np.concatenate(colors).astype(np.uint8)      # (V, 4)
        self.vertex_joint = np.concatenate(joint_of).astype(np.int64)     # (V,) joint each vertex follows
        self.num_parts = len(parts)
        counts = np.bincount(self.vertex_joint, minlength=skeleton.NUM_JOINTS)
        self._slices = np.concatenate([[0], np.cumsum(counts)])
        # Vertices in the frame of their joint: posing only rotates and moves them.
        self._local = torch.from_numpy(self.rest_vertices - J[self.vertex_joint].astype(np.float32))

    def forward(self, pose: torch.Tensor, trans: torch.Tensor | None = None) -> BodyOutput:
        """``pose (..., 24, 3)``, ``trans (..., 3)`` -> vertices ``(..., V, 3)``, joints ``(..., 24, 3)``."""
        trans = _check_pose(pose, trans)
        joints, G = skeleton.forward_kinematics(pose, trans, return_transforms=True)
        local = self._local.to(G)
        pieces = []
        for j in range(skeleton.NUM_JOINTS):
            a, b = self._slices[j], self._slices[j + 1]
            pieces.append(local[a:b] @ G[..., j, :, :].transpose(-1, -2) + joints[..., j, None, :])
        return BodyOutput(torch.cat(pieces, -2), joints)


# ---------------------------------------------------------------------------------------------------
# SMPL through smplx
# ---------------------------------------------------------------------------------------------------

_SMPL_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")


def _resolve_smpl_path(model_path) -> Path:
    where = model_path if model_path is not None else os.environ.get(SMPL_ENV)
    hint = (f"download SMPL from {SMPL_URL} (free registration) and pass model_path=... or set "
            f"{SMPL_ENV} to SMPL_NEUTRAL.pkl (or the folder holding it)")
    if not where:
        raise OohmgError(f"the SMPL body needs the SMPL model file, which the kit cannot ship: {hint}")
    p = Path(where).expanduser()
    if p.is_dir():
        for name in ("SMPL_NEUTRAL.pkl", "SMPL_NEUTRAL.npz", "smpl/SMPL_NEUTRAL.pkl", "smpl/SMPL_NEUTRAL.npz"):
            if (p / name).is_file():
                return p / name
        raise OohmgError(f"no SMPL_NEUTRAL.pkl/.npz in folder {p}: {hint}")
    if not p.is_file():
        raise OohmgError(f"SMPL model file {p} does not exist: {hint}")
    return p


def _read_smpl_file(path: Path) -> dict:
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        else:
            with open(path, "rb") as f:
                data = pickle.load(f, encoding="latin1")
    except ModuleNotFoundError as e:  # the original SMPL pickles hold chumpy arrays
        raise OohmgError(f"{path} holds {e.name} objects: `pip install chumpy`, or convert the file to "
                         "plain numpy (smplx's tools/clean_ch.py)") from None
    except Exception as e:
        raise OohmgError(f"could not read SMPL model file {path}: {e}") from None
    missing = [k for k in _SMPL_KEYS if k not in data]
    if missing:
        raise OohmgError(f"{path} is not an SMPL model file: it lacks {missing}")
    return data


class SMPLBody(Body):
    """The real SMPL model (``smplx.SMPL``) behind the ``Body`` interface.

    ``pose[..., 0]`` is SMPL's ``global_orient``, ``pose[..., 1:24]`` its 23-joint ``body_pose``; joints
    are the first 24 of smplx's output (the rest are extra keypoints picked from vertices). To keep the
    kit's convention, the mesh is shifted so that the pelvis sits at ``trans`` (at the origin with
    ``trans=None``); SMPL's own template has its pelvis about 20 cm below the origin.
    """

    name = "smpl"

    def __init__(self, model_path=None, betas=None, num_betas: int = 10):
        try:
            import smplx
            from smplx.utils import Struct
            from smplx.vertex_ids import vertex_ids
        except ImportError as e:
            raise OohmgError(f"the SMPL body needs the smplx package (`pip install smplx`): {e}") from None
        self.model_path = _resolve_smpl_path(model_path)
        data = _read_smpl_file(self.model_path)
        nv = int(np.asarray(data["v_template"]).shape[0])
        num_betas = min(num_betas, int(np.asarray(data["shapedirs"]).shape[-1]))
        # smplx picks extra keypoints (nose, toes, finger tips) by vertex index; the kit uses only the 24
        # joints, so indices are clipped to let smaller SMPL-format meshes (the tests' model) load too.
        vids = {k: min(int(v), nv - 1) for k, v in vertex_ids["smplh"].items()}
        with contextlib.redirect_stdout(io.StringIO()):  # smplx prints a warning for 10-beta models
            self._model = smplx.SMPL(str(self.model_path), data_struct=Struct(**data), vertex_ids=vids,
                                     num_betas=num_betas, batch_size=1)
        self._model.requires_grad_(False)
        self.faces = np.asarray(data["f"], dtype=np.int64)
        self.vertex_colors = np.tile((*SKIN_RGB, 255), (nv, 1)).astype(np.uint8)
        b = torch.zeros(num_betas) if betas is None else torch.as_tensor(betas, dtype=torch.float32)
        if b.shape != (num_betas,):
            raise OohmgError(f"betas must have shape ({num_betas},), got {tuple(b.shape)}")
        self.betas = b
        # As the mannequin has them: the rest mesh (pelvis at the origin), and the joint that moves each
        # vertex most (SMPL blends up to 4).
        with torch.no_grad():
            self.rest_vertices = self.forward(torch.zeros(24, 3)).vertices.numpy()
        self.vertex_joint = np.asarray(data["weights"]).argmax(1).astype(np.int64)

    def forward(self, pose: torch.Tensor, trans: torch.Tensor | None = None) -> BodyOutput:
        """``pose (..., 24, 3)``, ``trans (..., 3)`` -> vertices ``(..., 6890, 3)``, joints ``(..., 24, 3)``."""
        trans = _check_pose(pose, trans)
        batch = pose.shape[:-2]
        p = pose.reshape(-1, 24 * 3).float()
        n = p.shape[0]
        out = self._model(betas=self.betas.to(p).expand(n, -1), global_orient=p[:, :3], body_pose=p[:, 3:],
                          transl=torch.zeros(n, 3, dtype=p.dtype))
        joints = out.joints[:, :24]
        shift = -joints[:, :1]  # rest pelvis position (rotations turn about it, so it is pose-independent)
        if trans is not None:
            shift = shift + trans.to(p).expand(batch + (3,)).reshape(-1, 1, 3)
        v, j = out.vertices + shift, joints + shift
        return BodyOutput(v.reshape(batch + v.shape[-2:]).to(pose.dtype),
                          j.reshape(batch + (24, 3)).to(pose.dtype))


# ---------------------------------------------------------------------------------------------------

BODIES = ("mannequin", "smpl")
_CACHE: dict = {}


def load_body(name: str | None = None, model_path=None) -> Body:
    """The body called ``name`` ("mannequin", the default, or "smpl"), built once and cached.

    For "smpl", ``model_path`` (a file or folder) or the environment variable ``OOHMG_SMPL_MODEL`` names
    the model file; without either, ``OohmgError`` says where to get it.
    """
    name = "mannequin" if name is None else str(name).lower()
    if name not in BODIES:
        raise OohmgError(f"unknown body {name!r}; choose one of {BODIES}")
    key = (name, None if name == "mannequin" else str(_resolve_smpl_path(model_path).resolve()))
    if key not in _CACHE:
        _CACHE[key] = Mannequin() if name == "mannequin" else SMPLBody(key[1])
    return _CACHE[key]
