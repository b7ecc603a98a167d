"""The original pipeline's camera rig: five look-at views of the posed body.

Paper, supplementary Sec. 1 (the "original pipeline", after AvatarCLIP): "5 look-at cameras, with azimuth
angles [120, 150, 180, 210, 240] and fixed elevation, render the mesh into 5 images". The teacher encodes
each image and the mean of the 5 features is the pose's feature.

Convention: the body faces +z, y is up, +x is the body's left. A camera at azimuth ``az`` and elevation
``el`` sits at ``centre + d * (-sin(az) cos(el), sin(el), -cos(az) cos(el))`` and looks at ``centre``:
azimuth 180 is straight in front of the body, 120 front-right (the body's right), 240 front-left, so the
five views sweep +-60 degrees around the front. The fixed elevation is ``ELEVATION_DEG = 10``: slightly
from above, so that poses lying on the floor are not seen exactly edge-on (AvatarCLIP samples elevations
around 0; pass ``elevation_deg=0`` for that).

Framing: every pose's mesh is centred (its bounding-box centre on the look-at point) and seen from a
fixed distance and field of view that frame 2.3 m, so a standing 1.8 m body fills ~3/4 of the height and
sizes stay comparable between poses. Only a pose that would leave the frame (a lying body with its arms
stretched out, pointing at a camera) pulls the cameras back, just enough to fit.

Rendering is headless OpenGL through pyrender: EGL (GPU or Mesa's software rasteriser), else OSMesa.
One GL context serves the whole process and one scene a whole batch; per pose only the mesh is swapped.
Measured with the mannequin (3256 faces) on Mesa llvmpipe, one CPU core's worth of time: 16 ms per pose
for the five views at 64 px (~60 poses/s), 41 ms at 224 px (~24 poses/s); on a busy 2-core machine
the wall-clock rates were about 24 and 10 poses/s.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import math
import os
import sys
from pathlib import Path

import numpy as np
import torch

from .body import SKIN_RGB, Body, load_body
from .errors import OohmgError
from .skeleton import check_poses

AZIMUTHS = (120.0, 150.0, 180.0, 210.0, 240.0)
NUM_VIEWS = len(AZIMUTHS)
ELEVATION_DEG = 10.0
CAMERA_DISTANCE = 3.0   # metres from the look-at point
FRAME_HEIGHT = 2.3      # metres framed vertically at the look-at point
BACKGROUND = (255, 255, 255)
# Lighting, shared with the torch backend (render_torch.py): one directional light from the camera's side
# raised LIGHT_RAISE_DEG above it, an ambient term, and a matte (rough, non-metallic) white material that the
# vertex colours multiply.
LIGHT_INTENSITY = 2.6
LIGHT_RAISE_DEG = 35.0
AMBIENT = 0.22
ROUGHNESS = 0.85
# The colour of the body's left limbs with ``tint_left=True``: a cool blue-grey against the warm wood, so
# that students can tell left from right in figures. Off by default, and kept out of the teacher's renders
# on purpose (issue 9): the kit's teacher stands in for CLIP, and a user who swaps in real CLIP renders a
# plain body, so a colour cue would teach the mini teacher (and TPA and the generators after it) a way to
# tell left from right that the real pipeline does not have. Left and right are learnt from the geometry
# instead, with mirrored poses as hard negatives (``teacher_train.TeacherConfig.mirror_pairs``).
LEFT_TINT_RGB = (112, 140, 196)
_FIT_MARGIN = 0.96      # the farthest vertex stays inside 96% of the half-frame
_PACKAGES = "libegl1 libgl1 libegl-mesa0 (EGL) or libosmesa6 (OSMesa)"

_backend: str | None = None


# ---------------------------------------------------------------------------------------------------
# Headless OpenGL
# ---------------------------------------------------------------------------------------------------

def _egl_usable() -> bool:
    """Whether an EGL display can be initialised the way pyrender does it (first EGL device, else the
    default display), probed with ctypes so that PyOpenGL stays unimported: its platform is fixed when
    it is first imported and cannot be changed later in the process."""
    try:
        egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        vp, c_int = ctypes.c_void_p, ctypes.c_int
        egl.eglGetProcAddress.restype, egl.eglGetProcAddress.argtypes = vp, [ctypes.c_char_p]
        egl.eglGetDisplay.restype, egl.eglGetDisplay.argtypes = vp, [vp]
        egl.eglInitialize.argtypes = [vp, vp, vp]
        egl.eglTerminate.argtypes = [vp]
        query = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
        platform_display = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
        dpy = None
        if query and platform_display:
            query = ctypes.CFUNCTYPE(c_int, c_int, vp, ctypes.POINTER(c_int))(query)
            platform_display = ctypes.CFUNCTYPE(vp, c_int, vp, vp)(platform_display)
            devices, n = (vp * 1)(), c_int(0)
            if query(1, devices, ctypes.byref(n)) and n.value > 0:
                dpy = platform_display(0x313F, devices[0], None)  # EGL_PLATFORM_DEVICE_EXT
        else:
            dpy = egl.eglGetDisplay(None)
        if not dpy:
            return False
        major, minor = c_int(), c_int()
        ok = bool(egl.eglInitialize(dpy, ctypes.byref(major), ctypes.byref(minor)))
        if ok:
            egl.eglTerminate(dpy)
        return ok
    except (OSError, AttributeError):
        return False


def _osmesa_usable() -> bool:
    try:
        ctypes.CDLL(ctypes.util.find_library("OSMesa") or "libOSMesa.so.8")
        return True
    except OSError:
        return False


def opengl_backend() -> str:
    """Choose (once) and return the headless OpenGL platform: ``"egl"``, ``"osmesa"`` (or ``"pyglet"``
    when OpenGL was already imported in a process with a display).

    A ``PYOPENGL_PLATFORM`` set by the user is respected. This must run before anything imports PyOpenGL;
    ``oohmg_lite.render`` calls it before importing pyrender.
    """
    global _backend
    if _backend is not None:
        return _backend
    user = os.environ.get("PYOPENGL_PLATFORM")
    if user is not None and user not in ("egl", "osmesa"):
        raise OohmgError(f"PYOPENGL_PLATFORM={user!r} is not one pyrender can render offscreen with: "
                         "set it to 'egl' or 'osmesa' (or unset it)")
    if "OpenGL.platform" in sys.modules and user is None:
        # PyOpenGL was imported before us and picked its default (GLX on Linux); it cannot be switched.
        loaded = type(sys.modules["OpenGL.platform"].PLATFORM).__name__
        if os.environ.get("DISPLAY"):
            _backend = "pyglet"  # a desktop session: pyrender's on-screen-context path can still work
            return _backend
        raise OohmgError(f"OpenGL was already imported in this process with its default platform ({loaded}), "
                         "which cannot render headless, and it cannot be switched afterwards: restart Python "
                         "and import oohmg_lite.render before anything that imports OpenGL/pyrender, or set "
                         "PYOPENGL_PLATFORM=egl (or osmesa) before starting it")
    if user is None:
        if _egl_usable():
            user = "egl"
        elif _osmesa_usable():
            user = "osmesa"
        else:
            raise OohmgError(f"no headless OpenGL found: install {_PACKAGES} (Debian/Ubuntu: apt-get install "
                             "libegl1 libgl1 libegl-mesa0), or set PYOPENGL_PLATFORM to a working platform")
        os.environ["PYOPENGL_PLATFORM"] = user  # pyrender reads it when it creates a context
    _backend = user
    return _backend


def _pyrender():
    opengl_backend()
    if not hasattr(np, "infty"):
        # numpy 2 removed the np.infty alias, which pyrender 0.1.45 (its last release) uses in Mesh.bounds.
        np.infty = np.inf
    import pyrender  # noqa: E402  (imported late: the platform must be chosen first)
    return pyrender


_GL = None  # the process's one OpenGL context (a pyrender.OffscreenRenderer), shared by all Renderers


def _offscreen(width: int, height: int):
    """The shared offscreen context, resized to ``width`` x ``height``.

    One context per process on purpose: pyrender's EGL teardown calls eglTerminate on the display, which
    every context on the device shares, so deleting one renderer would break all the others. Resizing is
    cheap (pyrender renders into framebuffers it reallocates when the size changes).
    """
    global _GL
    if _GL is None:
        pyrender = _pyrender()
        try:
            _GL = pyrender.OffscreenRenderer(width, height)
        except Exception as e:
            raise OohmgError(f"could not create an OpenGL context with PYOPENGL_PLATFORM={opengl_backend()} "
                             f"({type(e).__name__}: {e}); install {_PACKAGES} or try PYOPENGL_PLATFORM=osmesa "
                             "in a fresh process (OSMesa needs PyOpenGL >= 3.1.5)") from None
    _GL.viewport_width, _GL.viewport_height = width, height
    return _GL


def check_opengl() -> str:
    """Render a tiny test image; return ``"<backend>: <GL renderer>, OpenGL <version>"`` or raise
    ``OohmgError`` with the fix."""
    r = Renderer(image_size=16)
    img = r.render(np.zeros((24, 3), np.float32))
    if not (img < 250).any():
        raise OohmgError(f"OpenGL ({opengl_backend()}) rendered an empty image")
    from OpenGL import GL
    info = f"{opengl_backend()}: {GL.glGetString(GL.GL_RENDERER).decode()}, OpenGL " \
           f"{GL.glGetString(GL.GL_VERSION).decode()}"
    return info


# ---------------------------------------------------------------------------------------------------
# Cameras
# ---------------------------------------------------------------------------------------------------

def camera_direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector from the look-at point to the camera (see the module docstring)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([-math.sin(az) * math.cos(el), math.sin(el), -math.cos(az) * math.cos(el)])


def look_at_rotation(direction: np.ndarray) -> np.ndarray:
    """``(3, 3)`` camera-to-world rotation (OpenGL: the camera looks down its -z, y up) for a camera
    sitting at ``direction`` from its target."""
    z = direction / np.linalg.norm(direction)
    x = np.cross([0.0, 1.0, 0.0], z)
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


def is_left_joint(joint: int) -> bool:
    """Whether SMPL joint ``joint`` belongs to the body's left limbs (what ``tint_left`` colours)."""
    from .skeleton import JOINT_NAMES
    return JOINT_NAMES[int(joint)].startswith("left_")


def _pose_matrix(R: np.ndarray, position: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, position
    return T


def _as_poses(poses, name: str = "poses") -> tuple[torch.Tensor, bool]:
    poses = check_poses(poses, name, lead="N?")
    single = poses.dim() == 2
    return (poses[None] if single else poses).detach().float().cpu(), single


class Renderer:
    """Renders poses from the paper's five views with one reused OpenGL context.

    image_size: square images of ``image_size`` pixels; body: a ``Body`` (default: ``load_body()``);
    azimuths / elevation_deg: the rig (defaults ``AZIMUTHS``, ``ELEVATION_DEG``); center: put each pose's
    bounding-box centre on the look-at point (False: look at the rest pose's centre, so ``trans`` shows);
    tint_left: colour the vertices of the body's left limbs ``LEFT_TINT_RGB`` (for figures and widgets).

    Speed on a CPU (Mesa's llvmpipe): the cost is set by the triangles drawn (5 views x the body's faces)
    and, at larger sizes, the pixels; per-pass overheads are small, so drawing the five views in one
    wide pass (tried) gains nothing. See the module docstring for measured rates.
    """

    def __init__(self, image_size: int = 224, body: Body | None = None, azimuths=AZIMUTHS,
                 elevation_deg: float = ELEVATION_DEG, distance: float = CAMERA_DISTANCE,
                 frame_height: float = FRAME_HEIGHT, center: bool = True, background=BACKGROUND,
                 tint_left: bool = False):
        if not isinstance(image_size, (int, np.integer)) or not 8 <= image_size <= 4096:
            raise OohmgError(f"image_size must be an integer in [8, 4096], got {image_size!r}")
        pyrender = _pyrender()
        self.image_size = int(image_size)
        self.body = load_body() if body is None else body
        self.azimuths = tuple(float(a) for a in azimuths)
        self.elevation_deg = float(elevation_deg)
        self.distance = float(distance)
        self.center = bool(center)
        self.yfov = 2.0 * math.atan(frame_height / 2.0 / self.distance)
        self._tan = math.tan(self.yfov / 2.0)
        # Camera-to-world rotations. The light comes from the camera's side, raised 35 degrees, so that
        # shapes read by shading and mirror-symmetric views stay mirror-symmetric.
        self._dirs = [camera_direction(a, self.elevation_deg) for a in self.azimuths]
        self._R = np.stack([look_at_rotation(d) for d in self._dirs])                # (K, 3, 3)
        self._light = [look_at_rotation(camera_direction(a, self.elevation_deg + LIGHT_RAISE_DEG))
                       for a in self.azimuths]
        with torch.no_grad():
            rest = self.body.forward(torch.zeros(24, 3)).vertices.numpy()
        self._rest_centre = (rest.min(0) + rest.max(0)) / 2.0
        self._incidence = _vertex_face_incidence(self.body.faces, self.body.num_vertices)
        self._faces = np.ascontiguousarray(self.body.faces.astype(np.uint32))
        self._colors = self.body.vertex_colors.astype(np.float32) / 255.0
        if tint_left:
            skin = (self.body.vertex_colors[:, :3] == SKIN_RGB).all(1)  # the nose keeps its colour
            left = np.array([is_left_joint(j) for j in range(24)])[self.body.vertex_joint] & skin
            self._colors[left, :3] = np.array(LEFT_TINT_RGB, np.float32) / 255.0

        self._pyrender = pyrender
        bg = np.array([*background, 255], np.float32) / 255.0
        self.scene = pyrender.Scene(bg_color=bg, ambient_light=np.full(3, AMBIENT))
        self._material = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0),
                                                            metallicFactor=0.0, roughnessFactor=ROUGHNESS)
        self._sun = self.scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=LIGHT_INTENSITY))
        self._cam = self.scene.add(pyrender.PerspectiveCamera(yfov=self.yfov, znear=0.05, zfar=100.0))
        self._mesh_node = None
        _offscreen(self.image_size, self.image_size)  # fail here, not at the first render, if no OpenGL

    # -- one pose -------------------------------------------------------------------------------------
    def _set_mesh(self, positions: np.ndarray, normals: np.ndarray) -> None:
        prim = self._pyrender.Primitive(positions=positions.astype(np.float32), normals=normals,
                                        color_0=self._colors, indices=self._faces, material=self._material)
        if self._mesh_node is not None:
            self.scene.remove_node(self._mesh_node)
        self._mesh_node = self.scene.add(self._pyrender.Mesh([prim]))

    def _draw(self, v: np.ndarray, color_out: np.ndarray, depth_out: np.ndarray | None) -> None:
        """Render ``v (V, 3)`` world vertices into ``color_out (K, S, S, 3)`` and ``depth_out (K, S, S)``."""
        centre = (v.min(0) + v.max(0)) / 2.0 if self.center else self._rest_centre
        v = v - centre
        cam = np.einsum("vi,kij->kvj", v, self._R)  # (K, V, 3) in each camera's frame (camera at +d z)
        # The fixed distance, or the smallest larger one at which every vertex is inside every view.
        lateral = np.abs(cam[..., :2]).max(-1)
        d = max(self.distance, float((lateral / (_FIT_MARGIN * self._tan) + cam[..., 2]).max()))
        self._set_mesh(v, _vertex_normals(v, self.body.faces, self._incidence))
        gl = _offscreen(self.image_size, self.image_size)
        for k in range(len(self.azimuths)):
            self.scene.set_pose(self._cam, _pose_matrix(self._R[k], d * self._dirs[k]))
            self.scene.set_pose(self._sun, _pose_matrix(self._light[k], np.zeros(3)))
            color, depth = gl.render(self.scene)
            color_out[k] = color
            if depth_out is not None:
                depth_out[k] = depth

    # -- batches --------------------------------------------------------------------------------------
    def render(self, poses, trans=None, depth: bool = False, progress: bool | None = None,
               chunk: int = 128):
        """Five views of each pose.

        poses: ``(N, 24, 3)`` or ``(24, 3)`` axis-angle (torch or numpy); trans: ``(N, 3)`` / ``(3,)``
        (only visible with ``center=False``). Returns uint8 ``(N, 5, H, W, 3)`` (``(5, H, W, 3)`` for one
        ``(24, 3)`` pose), and with ``depth=True`` also float32 ``(N, 5, H, W)`` camera depth in metres
        (0 = background). A progress bar shows for N > 64 unless ``progress=False``.
        """
        P, single = _as_poses(poses)
        T = None
        if trans is not None:
            T = _as_trans(trans, len(P))
        n, k, s = len(P), len(self.azimuths), self.image_size
        colors = np.empty((n, k, s, s, 3), np.uint8)
        depths = np.empty((n, k, s, s), np.float32) if depth else None
        bar = None
        if progress or (progress is None and n > 64):
            from tqdm.auto import tqdm
            bar = tqdm(total=n, desc=f"rendering {k} views", unit="pose")
        try:
            for a in range(0, n, chunk):
                with torch.no_grad():
                    verts = self.body.forward(P[a:a + chunk], None if T is None else T[a:a + chunk]).vertices
                for i, v in enumerate(verts.numpy().astype(np.float64)):
                    self._draw(v, colors[a + i], None if depths is None else depths[a + i])
                if bar is not None:
                    bar.update(len(verts))
        finally:
            if bar is not None:
                bar.close()
        if single:
            colors = colors[0]
            depths = None if depths is None else depths[0]
        return (colors, depths) if depth else colors

    __call__ = render

    def close(self) -> None:
        """Drop this renderer's mesh from the scene (the shared OpenGL context stays for other renderers)."""
        if self._mesh_node is not None:
            self.scene.remove_node(self._mesh_node)
            self._mesh_node = None


def _as_trans(trans, n: int) -> torch.Tensor:
    try:
        t = trans.detach().float().cpu() if isinstance(trans, torch.Tensor) \
            else torch.as_tensor(np.asarray(trans, dtype=np.float32))
    except (TypeError, ValueError) as e:
        raise OohmgError(f"trans must be numeric, (N, 3) or (3,): {e}") from None
    if t.shape == (3,):
        t = t.expand(n, 3)
    if t.shape != (n, 3):
        raise OohmgError(f"trans must have shape (N, 3) or (3,) for N={n} poses, got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise OohmgError("trans contains NaN or infinite values")
    return t


def _vertex_face_incidence(faces: np.ndarray, num_vertices: int):
    """Sparse ``(V, F)`` matrix summing face normals into vertex normals."""
    from scipy.sparse import csr_matrix
    rows = faces.reshape(-1)
    cols = np.repeat(np.arange(len(faces)), 3)
    return csr_matrix((np.ones(len(rows), np.float32), (rows, cols)), shape=(num_vertices, len(faces)))


def _vertex_normals(v: np.ndarray, faces: np.ndarray, incidence) -> np.ndarray:
    """Area-weighted smooth normals ``(V, 3)`` of the posed vertices."""
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = incidence @ fn
    return (n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)).astype(np.float32)


_RENDERERS: dict = {}


def render_views(poses, image_size: int = 224, depth: bool = False, progress: bool | None = None):
    """``Renderer(image_size).render(poses)`` with one cached renderer (default body) per image size."""
    if image_size not in _RENDERERS:
        _RENDERERS[image_size] = Renderer(image_size=image_size)
    return _RENDERERS[image_size].render(poses, depth=depth, progress=progress)


def contact_sheet(images) -> np.ndarray:
    """``(K, H, W, 3)`` views (e.g. one pose's 5) -> one ``(H, K*W, 3)`` image, left to right."""
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] not in (3, 4):
        raise OohmgError(f"contact_sheet takes (K, H, W, 3) images, got shape {images.shape}")
    return np.concatenate(list(images), axis=1)


def poses_key(poses: torch.Tensor, image_size: int) -> str:
    """A short hash of the poses and the render size: the render cache's file name."""
    h = hashlib.sha256(poses.float().contiguous().numpy().tobytes())
    h.update(f"size={image_size}".encode())
    return h.hexdigest()[:16]


def render_cached(poses: torch.Tensor, image_size: int, cache_dir,
                  chunk: int = 256, backend: str = "pyrender") -> np.ndarray:
    """uint8 ``(N, 5, S, S, 3)`` renders of ``poses`` by :class:`Renderer` (``backend="pyrender"``) or
    ``render_torch.TorchRenderer`` (``"torch"``, ~20x faster, no OpenGL), from ``cache_dir`` (a folder)
    when rendered before (the teacher's and TPA's training data).

    Rendered in chunks into a ``.npy`` memmap beside the final name, renamed when complete, so an
    interrupted run leaves no half file that looks finished.
    """
    from tqdm.auto import tqdm

    if backend not in ("pyrender", "torch"):
        raise OohmgError(f"unknown renderer {backend!r}: choose 'pyrender' or 'torch'")
    tag = "" if backend == "pyrender" else f"_{backend}"
    path = Path(cache_dir) / f"renders_{poses_key(poses, image_size)}_{image_size}px{tag}.npy"
    if path.exists():
        arr = np.load(path, mmap_mode="r")
        if arr.shape[0] == len(poses):
            return arr
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".partial.npy")
    if backend == "torch":
        from .render_torch import TorchRenderer
        torch_renderer = TorchRenderer(image_size)
        render, close = (lambda p: torch_renderer.render(p).numpy()), (lambda: None)
    else:
        gl_renderer = Renderer(image_size)
        render, close = (lambda p: gl_renderer.render(p, progress=False)), gl_renderer.close
    shape = (len(poses), NUM_VIEWS, image_size, image_size, 3)
    out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8, shape=shape)
    with tqdm(total=len(poses), desc=f"rendering {len(poses)} poses x {NUM_VIEWS} views at {image_size}px",
              unit="pose") as bar:
        for s in range(0, len(poses), chunk):
            out[s:s + chunk] = render(poses[s:s + chunk])
            bar.update(len(poses[s:s + chunk]))
    out.flush()
    del out
    close()
    tmp.replace(path)
    return np.load(path, mmap_mode="r")
