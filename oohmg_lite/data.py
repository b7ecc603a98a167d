"""Real motion data: the shipped DeepMimic clips, AMASS files, and the pose bank built from them.

The paper trains on AMASS (supplementary Sec. 1: "poses sampled from AMASS") and evaluates motions on
BABEL/HumanML3D, none of which may be redistributed. The kit therefore ships the 15 DeepMimic clips that
pybullet carries (zlib licence; mocap from CMU and SFU), retargeted once to the kit's SMPL-24 skeleton by
``scripts/retarget_deepmimic.py`` into ``assets/motions/deepmimic_smpl.npz``, and reads a real AMASS
``.npz`` with :func:`load_amass` when a user has one.

A clip is SMPL-style: ``pose (T, 24, 3)`` axis-angle, each joint relative to its parent (the root relative
to the world), and ``trans (T, 3)`` the pelvis position, in the kit's frame (metres, y up, body facing +z
at an identity root, +x the body's left; feet on y = 0 with ``skeleton.PELVIS_HEIGHT``).
This module never imports pybullet.
"""
from __future__ import annotations

import functools
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .assets import asset_path
from .errors import OohmgError
from .rotations import axis_angle_to_matrix, matrix_to_axis_angle, slerp_matrix
from .skeleton import NUM_JOINTS, PELVIS_HEIGHT, check_poses, forward_kinematics, mirror_pose

MOTIONS_ASSET = "motions/deepmimic_smpl.npz"


@dataclass
class Clip:
    """One motion clip. ``pose``: ``(T, 24, 3)`` float32 axis-angle; ``trans``: ``(T, 3)`` float32 pelvis
    position; ``fps``: frames per second."""

    name: str
    fps: float
    pose: torch.Tensor
    trans: torch.Tensor

    def __post_init__(self):
        if not isinstance(self.pose, torch.Tensor):
            raise OohmgError(f"clip {self.name!r}: pose must be a (T, 24, 3) tensor, got {type(self.pose).__name__}")
        check_poses(self.pose, f"clip {self.name!r}: pose", lead="T")
        if not (isinstance(self.trans, torch.Tensor) and self.trans.shape == (self.pose.shape[0], 3)):
            raise OohmgError(f"clip {self.name!r}: trans must be a ({self.pose.shape[0]}, 3) tensor, got "
                             f"{tuple(getattr(self.trans, 'shape', ())) or type(self.trans).__name__}")
        if not float(self.fps) > 0:
            raise OohmgError(f"clip {self.name!r}: fps must be positive, got {self.fps}")
        self.fps = float(self.fps)

    def __len__(self) -> int:
        return self.pose.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (len(self) - 1) / self.fps

    def joints(self) -> torch.Tensor:
        """``(T, 24, 3)`` world joint positions by forward kinematics."""
        return forward_kinematics(self.pose, self.trans)


# ----------------------------------------------------------------------------------------------- shipped clips
@functools.lru_cache(maxsize=2)
def _read_npz(path: str, stamp: float) -> dict:
    """Whole file into memory once (``stamp`` = mtime, so a regenerated file is re-read)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise OohmgError(f"cannot read motion file {path}: {e}") from None


def _bank() -> dict:
    p = asset_path(MOTIONS_ASSET)
    return _read_npz(str(p), p.stat().st_mtime)


def list_clips() -> list[str]:
    """Names of the shipped clips, e.g. ``["backflip", ..., "walk"]``."""
    return [str(n) for n in _bank()["names"]]


def load_clip(name: str) -> Clip:
    """A shipped clip by name; an unknown name raises :class:`OohmgError` listing the known ones."""
    z = _bank()
    names = [str(n) for n in z["names"]]
    if name not in names:
        raise OohmgError(f"unknown motion clip {name!r}; known clips: {', '.join(names)}")
    trans = torch.from_numpy(z[f"{name}/trans"].astype(np.float32))
    # The file stood the feet on y = 0 with the PELVIS_HEIGHT of its day; follow the skeleton if it moved.
    trans[:, 1] += PELVIS_HEIGHT - float(z["pelvis_height"])
    return Clip(name=name, fps=float(z[f"{name}/fps"]),
                pose=torch.from_numpy(z[f"{name}/pose"].astype(np.float32)), trans=trans)


def load_clips(names: list[str] | None = None) -> list[Clip]:
    """All shipped clips (or the named ones), in :func:`list_clips` order."""
    return [load_clip(n) for n in (list_clips() if names is None else names)]


# ------------------------------------------------------------------------------------------ clip operations
def mirror_clip(clip: Clip) -> Clip:
    """Left/right mirror (reflect x): partners swapped by ``skeleton.mirror_pose``, ``trans.x`` negated.

    Doubles the data for free, as motion papers commonly do; named ``<name>_mirror``."""
    trans = clip.trans.clone()
    trans[:, 0] = -trans[:, 0]
    return Clip(name=clip.name + "_mirror", fps=clip.fps, pose=mirror_pose(clip.pose), trans=trans)


def reverse_clip(clip: Clip) -> Clip:
    """The clip played backwards, named ``<name>_reversed``: the same poses and path in the opposite order
    (a get-up is a fall reversed; the velocities change sign, gravity's timing does not reverse)."""
    return Clip(name=clip.name + "_reversed", fps=clip.fps, pose=clip.pose.flip(0), trans=clip.trans.flip(0))


def interpolate_frames(pose: torch.Tensor, trans: torch.Tensor, times: torch.Tensor,
                       new_times: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample a motion at ``new_times``: slerp of every joint's rotation, lerp of the translation.

    pose ``(T, 24, 3)``, trans ``(T, 3)``, times ``(T,)`` increasing seconds, new_times ``(T',)`` inside
    ``[times[0], times[-1]]``. Returns ``(T', 24, 3)``, ``(T', 3)``.
    """
    times = torch.as_tensor(times, dtype=torch.float64)
    new_times = torch.as_tensor(new_times, dtype=torch.float64).clamp(times[0], times[-1])
    i1 = torch.searchsorted(times, new_times, right=True).clamp(1, len(times) - 1)
    i0 = i1 - 1
    t = ((new_times - times[i0]) / (times[i1] - times[i0]).clamp(min=1e-12)).clamp(0, 1).to(pose.dtype)
    R = axis_angle_to_matrix(pose)
    Rn = slerp_matrix(R[i0], R[i1], t[:, None, None].expand(-1, NUM_JOINTS, 1))
    tr = trans[i0] + t[:, None].to(trans.dtype) * (trans[i1] - trans[i0])
    return matrix_to_axis_angle(Rn).to(pose.dtype), tr


def resampled_length(clip: Clip, fps: float) -> int:
    """How many frames :func:`resample` gives: ``round((T - 1) * fps / clip.fps) + 1``, at least 2 from 2."""
    T = len(clip)
    return max(int(round((T - 1) * fps / clip.fps)) + 1, 2 if T > 1 else 1)


def resample(clip: Clip, fps: float) -> Clip:
    """The clip at another frame rate, first and last frames kept: ``T' = round((T - 1) * fps / clip.fps) + 1``."""
    if not float(fps) > 0:
        raise OohmgError(f"fps must be positive, got {fps}")
    T = len(clip)
    n = resampled_length(clip, fps)
    if T == 1:
        return Clip(clip.name, fps, clip.pose.clone(), clip.trans.clone())
    times = torch.arange(T, dtype=torch.float64) / clip.fps
    new_times = torch.linspace(0, float(times[-1]), n, dtype=torch.float64)
    pose, trans = interpolate_frames(clip.pose, clip.trans, times, new_times)
    # The exact end frames, not their slerp round trip through matrices.
    pose[0], pose[-1], trans[0], trans[-1] = clip.pose[0], clip.pose[-1], clip.trans[0], clip.trans[-1]
    return Clip(clip.name, float(fps), pose, trans)


def windows(clip: Clip, length: int, stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Overlapping fixed-length windows for the motion model: ``(W, length, 24, 3)`` poses and
    ``(W, length, 3)`` translations, ``W = (T - length) // stride + 1``; trans is left in world coordinates."""
    if int(length) < 1 or int(stride) < 1:
        raise OohmgError(f"window length and stride must be >= 1, got length={length}, stride={stride}")
    if len(clip) < length:
        raise OohmgError(f"clip {clip.name!r} has {len(clip)} frames, fewer than the window length {length}")
    starts = torch.arange(0, len(clip) - length + 1, stride)
    idx = starts[:, None] + torch.arange(length)[None]
    return clip.pose[idx], clip.trans[idx]


def mocap_poses(clips: list[Clip] | None = None, mirror: bool = True, fps: float | None = None) -> torch.Tensor:
    """All frames of all clips (default: the shipped ones, plus their mirrors) as ``(N, 24, 3)`` with the
    root orientation zeroed, the form the pose-level stages (TPA, text-to-pose) sample from, like the
    paper's "poses sampled from AMASS". ``fps`` resamples each clip first so no clip counts more for
    being recorded at a higher rate."""
    clips = load_clips() if clips is None else list(clips)
    if not clips:
        raise OohmgError("mocap_poses needs at least one clip")
    if mirror:
        clips = clips + [mirror_clip(c) for c in clips]
    if fps is not None:
        clips = [resample(c, fps) for c in clips]
    poses = torch.cat([c.pose for c in clips]).clone()
    poses[:, 0] = 0
    return poses


pose_bank = mocap_poses  # its first name; "bank" is the teacher's (teacher.Bank: poses with their features)


# --------------------------------------------------------------------------------------------------- AMASS
# Pelvis joint of SMPL's neutral template (its J_regressor on v_template), metres, in the body frame. SMPL
# rotates the root about this point and adds ``trans`` after, so the pelvis sits at ``trans + J0`` in AMASS's
# world; the kit's skeleton has its pelvis at ``trans``. Shape (betas) moves J0 by a few centimetres.
SMPL_NEUTRAL_PELVIS = (-0.0018, -0.2233, 0.0282)
# AMASS is z-up; the kit is y-up: rotate -90 degrees about x, so z -> y and y -> -z.
ZUP_TO_YUP = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def load_amass(path: str | Path, name: str | None = None,
               pelvis_offset: tuple[float, float, float] = SMPL_NEUTRAL_PELVIS) -> Clip:
    """Read an AMASS ``.npz`` (SMPL+H ``poses (T, 156)``; SMPL-X ``(T, 165)`` and SMPL ``(T, 72)`` also
    accepted) with ``trans (T, 3)`` and ``mocap_framerate`` into a kit :class:`Clip`.

    SMPL+H body joints 0..21 are SMPL's 0..21; SMPL's hands (22, 23) are set to identity. The z-up world
    is turned y-up by ``ZUP_TO_YUP`` applied to the root orientation and to the pelvis position
    (``trans + pelvis_offset``), so a standing AMASS body (root about ``(pi/2, 0, 0)``) comes out upright.
    """
    path = Path(path)
    try:
        if path.is_file() and not zipfile.is_zipfile(path):  # numpy would guess "pickled data" (or read a .npy)
            raise ValueError("not a zip archive")
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise OohmgError(f"AMASS file {path} does not exist") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise OohmgError(f"cannot read AMASS file {path}: not a readable .npz ({str(e)[:120]})") from None
    for key in ("poses", "trans"):
        if key not in data:
            raise OohmgError(f"AMASS file {path} has no {key!r} array (keys: {', '.join(sorted(data)) or 'none'})")
    fps_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in data), None)
    if fps_key is None:
        raise OohmgError(f"AMASS file {path} has no 'mocap_framerate' (keys: {', '.join(sorted(data))})")
    poses, trans = np.asarray(data["poses"]), np.asarray(data["trans"])
    if poses.ndim != 2 or poses.shape[1] not in (72, 156, 165) or poses.shape[0] == 0:
        raise OohmgError(f"AMASS file {path}: 'poses' must be (T, 156) (SMPL+H; or 165 SMPL-X, 72 SMPL), "
                         f"got {poses.shape}")
    if trans.shape != (poses.shape[0], 3):
        raise OohmgError(f"AMASS file {path}: 'trans' must be ({poses.shape[0]}, 3), got {trans.shape}")
    if not (np.isfinite(poses).all() and np.isfinite(trans).all()):
        raise OohmgError(f"AMASS file {path} contains NaN or infinite values")
    fps = float(np.asarray(data[fps_key]).reshape(-1)[0])
    if not fps > 0:
        raise OohmgError(f"AMASS file {path}: mocap_framerate must be positive, got {fps}")

    T = poses.shape[0]
    pose = torch.zeros(T, NUM_JOINTS, 3)
    n = NUM_JOINTS if poses.shape[1] == 72 else 22
    pose[:, :n] = torch.from_numpy(poses[:, : 3 * n].astype(np.float32)).reshape(T, n, 3)
    Rw = ZUP_TO_YUP
    pose[:, 0] = matrix_to_axis_angle(Rw @ axis_angle_to_matrix(pose[:, 0]))
    pelvis = torch.from_numpy(trans.astype(np.float32)) + torch.tensor(pelvis_offset)
    return Clip(name=name or path.stem, fps=fps, pose=pose, trans=pelvis @ Rw.T)


AMASS_PREFIX = "amass:"  # names of AMASS clips start with it: none can clash with a shipped clip's


def _amass_files(paths) -> list[tuple[Path, str]]:
    """``(file, clip name)`` of every AMASS ``.npz`` that :func:`load_amass_dir` reads, in its order."""
    found = []
    for given in paths:
        p = Path(given)
        if p.is_dir():
            files = sorted(f for f in p.rglob("*.npz") if f.is_file()
                           and f.name != "shape.npz" and not f.name.endswith("_stagei.npz"))
            if not files:
                raise OohmgError(f"AMASS folder {given} holds no motion .npz file (searched recursively)")
            found += [(f, f.relative_to(p).with_suffix("").as_posix()) for f in files]
        elif p.is_file():
            found.append((p, p.stem))
        else:
            raise OohmgError(f"AMASS path {given} does not exist")
    return found


def load_amass_dir(paths) -> list[Clip]:
    """Every AMASS clip under ``paths``: each an ``.npz`` file, or a folder searched recursively for
    ``*.npz`` (sorted; AMASS's per-subject ``shape.npz`` and SMPL-X ``*_stagei.npz`` hold no motion and are
    skipped), read with :func:`load_amass`. For ``train motion --amass``: the clips are named
    ``amass:<path stem, relative to the folder given>`` so that none clashes with a shipped clip, and keep
    their own frame rate (``motion_train.motion_sequences`` resamples every clip to the model's)."""
    clips, where = [], {}
    for f, stem in _amass_files(paths):
        name = AMASS_PREFIX + stem
        if name in where:
            raise OohmgError(f"AMASS files {where[name]} and {f} would both be clip {name!r}; give only one")
        where[name] = f
        clips.append(load_amass(f, name=name))
    return clips
