"""Live 3D viewers for notebooks: ``PoseViewer`` (one pose) and ``MotionPlayer`` (a clip), with pythreejs.

The viewers show what the kit's generators make (text -> pose, prompts -> motion) on the body of
``oohmg_lite.body``, in the kit's frame (y up, facing +z). Both are ipywidgets ``VBox`` es, so they sit in
any layout. Three rules shape the code:

- **Update in place.** Changing ``viewer.pose`` recomputes the vertices in Python and assigns the new
  arrays to the *existing* ``BufferAttribute.array`` s; the renderer, scene, geometry and attribute widgets
  are made once, so the browser keeps its WebGL context and the camera the user has orbited to.
- **Send a motion once.** ``MotionPlayer`` poses every frame once and sends the whole motion to the browser
  as a three.js animation clip (24 rigid joint groups of the mannequin, a keyframe track each for position
  and rotation), which the browser plays at the motion's fps while the kernel does other work.
- **A picture for readers without a front end.** ``_repr_mimebundle_`` carries the widget view *and* a
  static ``image/png`` (``oohmg_lite.classroom.viz``) *and* a one-line ``text/plain``, so a notebook read on a code
  host, converted by nbconvert, or checked by nbval still shows the pose or a filmstrip of the motion.
"""
from __future__ import annotations

import base64

import ipywidgets as W
import numpy as np
import pythreejs as three
import torch

from . import viz
from ..errors import OohmgError
from ..skeleton import NUM_JOINTS

MODES = ("mesh", "skeleton", "both")
BACKGROUND = "#f3f0ea"
_BONE_RGB = {s: np.array([int(c[i:i + 2], 16) / 255 for i in (1, 3, 5)], dtype=np.float32)
             for s, c in viz.SIDE_COLOURS.items()}


def _as_array(x, name: str, shape: tuple) -> np.ndarray:
    """float32 numpy of exactly ``shape`` (``-1`` = any length >= 1), finite, else ``OohmgError``."""
    a = viz.to_numpy(x, name).astype(np.float32)
    if a.ndim != len(shape) or any(s != -1 and s != d for s, d in zip(shape, a.shape)) or a.size == 0:
        want = "(" + ", ".join("T" if s == -1 else str(s) for s in shape) + ")"
        raise OohmgError(f"{name} must have shape {want}, got {tuple(a.shape)}")
    if not np.isfinite(a).all():
        raise OohmgError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(a)


def _look_quaternion(eye, target, up=(0.0, 1.0, 0.0)) -> tuple:
    """``(x, y, z, w)`` rotation that points a three.js camera (which looks down its -z) from eye at target.

    pythreejs applies ``OrbitControls.target`` to the camera only on the first drag; until then the camera
    looks at the origin and cuts off the head. Setting the orientation ourselves frames the body at once.
    """
    from scipy.spatial.transform import Rotation
    z = np.subtract(eye, target, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return tuple(float(v) for v in Rotation.from_matrix(np.stack([x, np.cross(z, x), z], 1)).as_quat())


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(..., V, 3)`` -> ``(..., V, 3)`` unit normals, area-weighted over the faces around each vertex."""
    from scipy.sparse import csr_matrix
    V, F = verts.shape[-2], len(faces)
    tri = verts[..., faces, :]                                       # (..., F, 3, 3)
    fn = np.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])  # (..., F, 3), |.| = 2 area
    # (V, F) incidence matrix: one sparse product sums the normals of the faces around every vertex
    A = csr_matrix((np.ones(3 * F), (faces.T.reshape(-1), np.tile(np.arange(F), 3))), shape=(V, F))
    flat = np.moveaxis(fn, -2, 0).reshape(F, -1)                     # (F, ... * 3)
    n = np.moveaxis((A @ flat).reshape((V,) + fn.shape[:-2] + (3,)), 0, -2)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    return np.ascontiguousarray(n, dtype=np.float32)


def _bone_arrays(joints: np.ndarray) -> np.ndarray:
    """``(..., 24, 3)`` -> ``(..., 46, 3)`` LineSegments endpoints, two per bone."""
    idx = np.array(viz.BONES).reshape(-1)
    return np.ascontiguousarray(joints[..., idx, :], dtype=np.float32)


_BONE_COLOURS = np.repeat(np.stack([_BONE_RGB[viz.SIDE[c]] for _, c in viz.BONES]), 2, 0)
_JOINT_COLOURS = np.stack([_BONE_RGB[s] for s in viz.SIDE]).astype(np.float32)


class StaticFallback:
    """What a reader without a front end sees of a widget (a notebook on a code host, nbval, a PDF): its
    ``static_figure()`` as a PNG beside the live view, and a one-line ``repr``."""

    def png(self, dpi: int = 80) -> bytes:
        return viz.figure_png(self.static_figure(), dpi=dpi)

    def _repr_mimebundle_(self, include=None, exclude=None, **kwargs):
        return _bundle(self, include, exclude)


def _mesh_colours(body, num_vertices: int) -> np.ndarray:
    """``(V, 3)`` float32 vertex colours in [0, 1]: the body's own (the mannequin's tone when it has none)
    with its left limbs tinted as in the kit's figures (``viz.tint_left``), so that left and right can be
    told apart in 3D too. A body that does not say which joint moves each vertex (SMPL's) stays untinted."""
    colours = getattr(body, "vertex_colors", None)
    base = None if colours is None else np.asarray(colours, dtype=np.float64)[:, :3] / 255  # None: tint_left's tone
    return viz.tint_left(body, np.arange(num_vertices), base).astype(np.float32)


def _bundle(widget, include, exclude) -> dict:
    """The widget view (ipywidgets 8's own bundle) + a static PNG + a one-line text."""
    data = W.VBox._repr_mimebundle_(widget) or {}  # None once the widget is closed
    data["text/plain"] = repr(widget)
    data["image/png"] = base64.b64encode(widget.png()).decode("ascii")
    if include:
        data = {k: v for k, v in data.items() if k in include}
    if exclude:
        data = {k: v for k, v in data.items() if k not in exclude}
    return data


class PoseViewer(StaticFallback, W.VBox):
    """A live 3D view of one pose on the body.

    pose: ``(24, 3)`` axis-angle (tensor or array; default the rest pose); trans: ``(3,)`` pelvis position,
    or ``None`` to stand the body on the floor (its lowest vertex at y = 0). mode: ``"mesh"``,
    ``"skeleton"`` (bones coloured by side as in ``viz``) or ``"both"`` (bones drawn through the mesh).

    Exposed for tests and notebooks: ``renderer``, ``scene``, ``camera``, ``controls``, ``geometry``,
    ``position_attribute``, ``normal_attribute``, ``mesh``, ``skeleton_lines``,
    ``skeleton_position_attribute``, ``joint_points``, ``vertices`` ``(V, 3)``, ``joints`` ``(24, 3)``.
    """

    def __init__(self, pose=None, body=None, mode: str = "mesh", width: int = 400, height: int = 400,
                 background: str = BACKGROUND, trans=None, **kwargs):
        if body is None:
            from ..body import load_body
            body = load_body()
        self.body = body
        self.faces = np.asarray(body.faces, dtype=np.int64)
        V = getattr(body, "num_vertices", None)
        if V is None:
            with torch.no_grad():
                V = body.forward(torch.zeros(NUM_JOINTS, 3)).vertices.shape[-2]
        zeros = np.zeros((V, 3), dtype=np.float32)
        colours = _mesh_colours(body, V)

        # --- the mesh: one BufferGeometry whose position/normal arrays are rewritten on every pose
        self.position_attribute = three.BufferAttribute(array=zeros, normalized=False)
        self.normal_attribute = three.BufferAttribute(array=zeros.copy(), normalized=False)
        index = self.faces.astype(np.uint16 if V < 65536 else np.uint32).reshape(-1)
        self.geometry = three.BufferGeometry(
            attributes={"position": self.position_attribute, "normal": self.normal_attribute,
                        "color": three.BufferAttribute(array=np.ascontiguousarray(colours), normalized=False)},
            index=three.BufferAttribute(array=index, normalized=False))
        self.material = three.MeshStandardMaterial(vertexColors="VertexColors", roughness=0.75, metalness=0.0,
                                                   side="DoubleSide")
        # frustumCulled=False: three.js computes the bounding sphere once, a moved body would be culled
        self.mesh = three.Mesh(geometry=self.geometry, material=self.material, frustumCulled=False)

        # --- the skeleton: bones as LineSegments, joints as Points, coloured left/right like viz
        self.skeleton_position_attribute = three.BufferAttribute(array=np.zeros((46, 3), np.float32), normalized=False)
        self.skeleton_lines = three.LineSegments(
            geometry=three.BufferGeometry(attributes={
                "position": self.skeleton_position_attribute,
                "color": three.BufferAttribute(array=_BONE_COLOURS.astype(np.float32), normalized=False)}),
            material=three.LineBasicMaterial(vertexColors="VertexColors", linewidth=3, depthTest=False),
            frustumCulled=False)
        self.joint_position_attribute = three.BufferAttribute(array=np.zeros((24, 3), np.float32), normalized=False)
        self.joint_points = three.Points(
            geometry=three.BufferGeometry(attributes={
                "position": self.joint_position_attribute,
                "color": three.BufferAttribute(array=_JOINT_COLOURS, normalized=False)}),
            material=three.PointsMaterial(vertexColors="VertexColors", size=0.04, depthTest=False),
            frustumCulled=False)

        # --- scene: floor grid at y = 0, a key light riding on the camera so orbiting never darkens the front
        self.grid = three.GridHelper(4, 20, colorCenterLine="#9a9a9a", colorGrid="#c8c4bc")
        self.camera = three.PerspectiveCamera(
            position=[1.3, 1.3, 3.4], fov=40, aspect=width / height,
            children=[three.DirectionalLight(color="white", position=[2, 4, 3], intensity=0.65)])
        self.scene = three.Scene(children=[self.mesh, self.skeleton_lines, self.joint_points, self.grid,
                                           self.camera, three.AmbientLight(color="white", intensity=0.5)],
                                 background=background)
        self.controls = three.OrbitControls(controlling=self.camera, target=[0.0, 0.9, 0.0])
        self.camera.quaternion = _look_quaternion(self.camera.position, self.controls.target)
        self.renderer = three.Renderer(camera=self.camera, scene=self.scene, controls=[self.controls],
                                       width=int(width), height=int(height), antialias=True,
                                       background=background, background_opacity=1.0)
        super().__init__(children=[self.renderer], **kwargs)

        self._mode = None
        self._pose = np.zeros((NUM_JOINTS, 3), np.float32)
        self._trans = None
        self._mesh_stale = True
        self._normals = None
        self.vertices = np.zeros((V, 3), np.float32)
        self.joints = np.zeros((NUM_JOINTS, 3), np.float32)
        self.mode = mode
        self._trans = None if trans is None else _as_array(trans, "trans", (3,))
        self.pose = self._pose if pose is None else pose
        if self._trans is not None:
            self.look_at(self._trans, extent=1.0)

    # --- state --------------------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """``(24, 3)`` axis-angle shown now (``None`` after ``set_joints``). Setting it updates in place."""
        return self._pose

    @pose.setter
    def pose(self, pose) -> None:
        p = _as_array(pose, "pose", (NUM_JOINTS, 3))
        t = None if self._trans is None else torch.from_numpy(self._trans)
        with torch.no_grad():
            out = self.body.forward(torch.from_numpy(p), t)
        v = out.vertices.numpy().astype(np.float32)
        j = out.joints.numpy().astype(np.float32)
        if self._trans is None:  # no placement given: stand on the floor
            lift = np.array([0, -v[:, 1].min(), 0], np.float32)
            v, j = v + lift, j + lift
        self._pose = p
        self.show(v, j)

    @property
    def trans(self):
        """``(3,)`` pelvis position, or ``None`` (stand on the floor). Setting it re-poses in place."""
        return self._trans

    @trans.setter
    def trans(self, trans) -> None:
        self._trans = None if trans is None else _as_array(trans, "trans", (3,))
        if self._pose is not None:
            self.pose = self._pose

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        if mode not in MODES:
            raise OohmgError(f"mode must be one of {MODES}, got {mode!r}")
        if mode != "skeleton" and self._pose is None:
            raise OohmgError("this viewer shows joints only (set_joints); set .pose to show the mesh")
        self._mode = mode
        self.mesh.visible = mode != "skeleton"
        self.skeleton_lines.visible = self.joint_points.visible = mode != "mesh"
        if mode != "skeleton" and self._mesh_stale:
            self._send_mesh()

    def show(self, vertices: np.ndarray, joints: np.ndarray, normals: np.ndarray | None = None) -> None:
        """Show precomputed world ``(V, 3)`` vertices and ``(24, 3)`` joints (``MotionPlayer``'s fast path)."""
        self.vertices, self.joints, self._normals = vertices, joints, normals
        self.skeleton_position_attribute.array = _bone_arrays(joints)
        self.joint_position_attribute.array = np.ascontiguousarray(joints, dtype=np.float32)
        self._mesh_stale = True
        if self._mode != "skeleton":  # a hidden mesh is sent when it is shown again
            self._send_mesh()

    def _send_mesh(self) -> None:
        n = self._normals if self._normals is not None else vertex_normals(self.vertices, self.faces)
        self.position_attribute.array = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.normal_attribute.array = n
        self._mesh_stale = False

    def set_joints(self, joints) -> None:
        """Show ``(24, 3)`` world joints as a skeleton only (no pose, so no mesh). A skeleton below the
        floor (e.g. pelvis at the origin) is lifted so that its lowest joint stands on it."""
        j = _as_array(joints, "joints", (NUM_JOINTS, 3))
        if j[:, 1].min() < -0.05:
            j = j - np.array([0, j[:, 1].min() - 0.02, 0], np.float32)
        self._pose = None
        self.vertices, self.joints, self._normals = self.vertices, j, None
        self.skeleton_position_attribute.array = _bone_arrays(j)
        self.joint_position_attribute.array = j
        self.mode = "skeleton"

    def look_at(self, centre, extent: float = 1.0) -> None:
        """Aim the orbit at ``centre`` (x, z; y at chest height) and size the floor grid to ``extent``."""
        c = np.asarray(centre, dtype=np.float64).reshape(3)
        self.controls.target = [float(c[0]), 0.9, float(c[2])]
        d = 3.4 + 0.8 * max(0.0, extent - 1.0)
        self.camera.position = [float(c[0]) + 0.38 * d, 1.3, float(c[2]) + d]
        self.camera.quaternion = _look_quaternion(self.camera.position, self.controls.target)
        size = float(2 * np.ceil(max(2.0, extent + 1.0)))
        self.grid.position = [float(c[0]), 0.0, float(c[2])]
        self.grid.scale = [size / 4, 1.0, size / 4]

    # --- output for readers without a front end --------------------------------------------------------
    def static_figure(self):
        """A matplotlib ``Figure`` of what the viewer shows (``viz.pose_grid``, 3D view)."""
        if self._pose is None:
            return viz.pose_grid(self.joints[None], view="3d", panel_size=3.0, legend=True)
        trans = None if self._trans is None else self._trans[None]
        return viz.pose_grid(poses=self._pose[None], trans=trans, body=self.body, view="3d", left_tint=True,
                             mesh=self._mode != "skeleton", skeleton=self._mode != "mesh", panel_size=3.0)

    def __repr__(self) -> str:
        return f"PoseViewer(mode={self._mode!r}, {len(self.faces)} faces)"


def _motion_inputs(motion, trans, joints):
    """-> (pose (T, 24, 3) | None, trans (T, 3) | None, joints (T, 24, 3) | None, fps | None)."""
    fps = None
    if motion is not None and hasattr(motion, "pose"):  # a data.Clip or anything like it
        motion, trans, fps = motion.pose, getattr(motion, "trans", None), getattr(motion, "fps", None)
    elif isinstance(motion, (tuple, list)) and len(motion) == 2 and trans is None:
        motion, trans = motion
    if (motion is None) == (joints is None):
        raise OohmgError("MotionPlayer needs a clip, a pose (T, 24, 3) (with trans=), or joints= (T, 24, 3)")
    if joints is not None:
        return None, None, _as_array(joints, "joints", (-1, NUM_JOINTS, 3)), fps
    p = _as_array(motion, "pose", (-1, NUM_JOINTS, 3))
    t = None if trans is None else _as_array(trans, "trans", (len(p), 3))
    return p, t, None, fps


def _quaternions(R: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotations -> ``(..., 4)`` unit quaternions ``(x, y, z, w)`` (three.js' order), each
    on the side of its predecessor along axis -2 (a track interpolating q then -q would spin the long way)."""
    from scipy.spatial.transform import Rotation
    q = Rotation.from_matrix(R.reshape(-1, 3, 3).astype(np.float64)).as_quat().reshape(R.shape[:-2] + (4,))
    if q.ndim >= 3:  # (T, J, 4): flip frame t to the hemisphere of frame t - 1
        for t in range(1, q.shape[0]):
            q[t] *= np.where((q[t] * q[t - 1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    return np.ascontiguousarray(q, dtype=np.float32)


class _RigidRig:
    """The mannequin as 24 three.js groups, one per joint, each holding the mesh part that joint carries
    and the bones to its children, in the joint's own frame. A pose is then 24 world positions and
    rotations, so a whole motion is 48 keyframe tracks (``(T, 3)`` and ``(T, 4)``) sent once, and the
    browser's ``AnimationMixer`` plays it with no help from the kernel."""

    def __init__(self, body):
        from ..skeleton import PARENTS, rest_joints
        J = rest_joints().numpy().astype(np.float32)
        vj = np.asarray(body.vertex_joint)
        rest = np.asarray(body.rest_vertices, np.float32)
        faces = np.asarray(body.faces, np.int64)
        normals = vertex_normals(rest, faces)
        colours = _mesh_colours(body, len(rest))
        self.material = three.MeshStandardMaterial(vertexColors="VertexColors", roughness=0.75, metalness=0.0,
                                                   side="DoubleSide")
        self.line_material = three.LineBasicMaterial(vertexColors="VertexColors", linewidth=3, depthTest=False)
        self.groups, self.meshes, self.lines = [], [], []
        for j in range(NUM_JOINTS):
            idx = np.flatnonzero(vj == j)
            children = []
            if len(idx):
                remap = np.full(len(rest), -1, np.int64)
                remap[idx] = np.arange(len(idx))
                f = remap[faces[(vj[faces] == j).all(1)]]
                geo = three.BufferGeometry(attributes={
                    "position": three.BufferAttribute(array=np.ascontiguousarray(rest[idx] - J[j]), normalized=False),
                    "normal": three.BufferAttribute(array=np.ascontiguousarray(normals[idx]), normalized=False),
                    "color": three.BufferAttribute(array=np.ascontiguousarray(colours[idx]), normalized=False)},
                    index=three.BufferAttribute(array=f.astype(np.uint16).reshape(-1), normalized=False))
                mesh = three.Mesh(geometry=geo, material=self.material, frustumCulled=False)
                self.meshes.append(mesh)
                children.append(mesh)
            kids = [c for c in range(NUM_JOINTS) if PARENTS[c] == j]
            if kids:  # in the parent's frame a bone is the child's rest offset (forward kinematics)
                ends = np.zeros((2 * len(kids), 3), np.float32)
                ends[1::2] = J[kids] - J[j]
                rgb = np.repeat(np.stack([_BONE_RGB[viz.SIDE[c]] for c in kids]), 2, 0).astype(np.float32)
                line = three.LineSegments(geometry=three.BufferGeometry(attributes={
                    "position": three.BufferAttribute(array=ends, normalized=False),
                    "color": three.BufferAttribute(array=rgb, normalized=False)}),
                    material=self.line_material, frustumCulled=False)
                self.lines.append(line)
                children.append(line)
            self.groups.append(three.Group(name=f"joint{j}", children=children))
        self.root = three.Group(name="motion", children=self.groups)

    def set_mode(self, mode: str) -> None:
        for m in self.meshes:
            m.visible = mode != "skeleton"
        for line in self.lines:
            line.visible = mode != "mesh"

    def pose(self, positions: np.ndarray, quaternions: np.ndarray) -> None:
        """Show one frame: ``(24, 3)`` world joint positions and ``(24, 4)`` rotations."""
        for g, p, q in zip(self.groups, positions.tolist(), quaternions.tolist()):
            g.position, g.quaternion = tuple(p), tuple(q)

    def clip(self, positions: np.ndarray, quaternions: np.ndarray, fps: float) -> three.AnimationClip:
        """The whole motion, ``(T, 24, 3)`` and ``(T, 24, 4)``, as one clip: keyframes every ``1 / fps`` s."""
        times = (np.arange(len(positions)) / fps).astype(np.float32)
        tracks = []
        for j in range(NUM_JOINTS):
            tracks.append(three.VectorKeyframeTrack(name=f"joint{j}.position", times=times,
                                                    values=np.ascontiguousarray(positions[:, j]).reshape(-1)))
            tracks.append(three.QuaternionKeyframeTrack(name=f"joint{j}.quaternion", times=times,
                                                        values=np.ascontiguousarray(quaternions[:, j]).reshape(-1)))
        return three.AnimationClip(name="motion", duration=float(times[-1]), tracks=tracks)


class MotionPlayer(StaticFallback, W.VBox):
    """Play a motion on a ``PoseViewer``: play controls, a frame slider, fps, loop, label.

    motion: a ``data.Clip`` (``.pose``, ``.trans``, ``.fps``), a ``(T, 24, 3)`` pose with ``trans``
    ``(T, 3)`` (or a ``(pose, trans)`` pair), or ``joints=`` ``(T, 24, 3)`` world joints (skeleton only).
    ``fps`` defaults to the clip's, else 30. Without ``trans`` the motion is lifted once so that its
    lowest vertex over all frames touches the floor.

    **Played in the browser** (``browser_playback``, the mannequin's case). The whole motion is sent once,
    as a three.js ``AnimationClip``: each joint's part of the mannequin is rigid, so a frame is 24 world
    positions and rotations and the motion 48 keyframe tracks, one keyframe every ``1 / fps`` s. The
    ``AnimationAction``'s own controls (``play``: play, pause, stop, repeat) run it with the browser's
    clock at the motion's fps, smoothly and however busy the kernel is. The slider scrubs (each move is a
    kernel round trip that poses the 24 groups); ``fps`` sets the speed (``timeScale`` = fps / the
    motion's); ``loop`` repeats or holds the last frame.

    Other bodies (SMPL's skin is not rigid per joint) and ``joints=`` motions are posed from Python: every
    frame's arrays are computed here and an ipywidgets ``Play`` clock, jslinked to the slider, asks the
    kernel for each frame (so they stall while the kernel is busy).
    """

    def __init__(self, motion=None, fps: float | None = None, body=None, mode: str = "mesh", loop: bool = True,
                 *, trans=None, joints=None, width: int = 400, height: int = 400, **kwargs):
        pose, trans, joints, clip_fps = _motion_inputs(motion, trans, joints)
        fps = float(fps if fps is not None else clip_fps or 30)
        if not np.isfinite(fps) or fps <= 0:
            raise OohmgError(f"fps must be positive, got {fps}")
        self.fps = fps
        self.rig = None
        self._syncing = False
        if joints is not None:  # skeleton only
            mode = "skeleton"
            self.viewer = PoseViewer(body=body, mode="skeleton", width=width, height=height)
            low = joints[..., 1].min()
            self.frames_joints = joints - np.array([0, low - 0.02, 0], np.float32) if low < -0.05 else joints
            self.frames_vertices = self.frames_normals = None
        else:
            self.viewer = PoseViewer(body=body, mode=mode, width=width, height=height)
            self._pose_frames(pose, trans)
        self.pose, self.trans = pose, trans
        T = len(self.frames_joints)
        self.num_frames = T
        root = self.frames_joints[:, 0]
        self.viewer.look_at((root.max(0) + root.min(0)) / 2,
                            extent=max(1.0, float(np.ptp(root[:, [0, 2]], axis=0).max())))

        self.slider = W.IntSlider(value=0, min=0, max=T - 1, step=1, description="frame",
                                  continuous_update=True, readout=False)
        self.fps_control = W.BoundedIntText(value=int(round(fps)), min=1, max=240, description="fps",
                                            layout=W.Layout(width="140px"))
        self.loop_control = W.Checkbox(value=bool(loop), description="loop", indent=False,
                                       layout=W.Layout(width="70px"))
        self.label = W.Label()
        if self.rig is not None:
            self._browser_clock(mode, loop)
        else:
            self.play = W.Play(value=0, min=0, max=T - 1, step=1, interval=int(round(1000 / fps)),
                               repeat=bool(loop), show_repeat=False, description="play")
            self._link = W.jslink((self.play, "value"), (self.slider, "value"))  # the clock runs in the browser
            self._loop_link = W.jslink((self.loop_control, "value"), (self.play, "repeat"))
        self.slider.observe(self._on_frame, names="value")
        self.fps_control.observe(self._on_fps, names="value")
        self.loop_control.observe(self._on_loop, names="value")
        controls = W.HBox([self.play, self.slider, self.label])
        options = W.HBox([self.fps_control, self.loop_control])
        super().__init__(children=[self.viewer, controls, options], **kwargs)
        self._show(0)

    @property
    def browser_playback(self) -> bool:
        """True when the motion plays in the browser (a three.js animation clip), not frame by frame."""
        return self.rig is not None

    def _pose_frames(self, pose: np.ndarray, trans) -> None:
        """Every frame's vertices and joints (and, on the mannequin, its joints' world rotations)."""
        from ..body import Mannequin
        from ..skeleton import forward_kinematics
        b = self.viewer.body
        vs, js, rs = [], [], []
        with torch.no_grad():
            for a in range(0, len(pose), 256):  # chunks bound the memory of long clips
                p = torch.from_numpy(pose[a:a + 256])
                t = None if trans is None else torch.from_numpy(trans[a:a + 256])
                out = b.forward(p, t)
                vs.append(out.vertices.numpy().astype(np.float32))
                js.append(out.joints.numpy().astype(np.float32))
                rs.append(forward_kinematics(p, t, return_transforms=True)[1].numpy())
        v, j = np.concatenate(vs), np.concatenate(js)
        if trans is None:
            lift = np.array([0, -v[..., 1].min(), 0], np.float32)
            v, j = v + lift, j + lift
        self.frames_vertices, self.frames_joints = v, j
        if isinstance(b, Mannequin):
            self.frames_normals = None
            self.frames_quaternions = _quaternions(np.concatenate(rs))
            self.rig = _RigidRig(b)
        else:
            self.frames_normals = vertex_normals(v, self.viewer.faces)

    def _browser_clock(self, mode: str, loop: bool) -> None:
        """The rig joins the viewer's scene (the viewer's own mesh hides) and the clip its mixer."""
        v = self.viewer
        v.mesh.visible = v.skeleton_lines.visible = v.joint_points.visible = False
        v.scene.children = tuple(v.scene.children) + (self.rig.root,)
        self.clip = self.rig.clip(self.frames_joints, self.frames_quaternions, self.fps)
        self.mixer = three.AnimationMixer(rootObject=self.rig.root)
        self.action = three.AnimationAction(mixer=self.mixer, clip=self.clip, localRoot=self.rig.root,
                                            loop="LoopRepeat" if loop else "LoopOnce", clampWhenFinished=True)
        self.play = self.action  # its view: play, pause, stop, repeat
        self._mode = None
        self.mode = mode
        self.action.observe(self._on_action_time, names="time")  # synced back on pause and stop

    @property
    def frame(self) -> int:
        return int(self.slider.value)

    @frame.setter
    def frame(self, t: int) -> None:
        if not 0 <= int(t) < self.num_frames:
            raise OohmgError(f"frame must be in [0, {self.num_frames - 1}], got {t}")
        self.slider.value = int(t)

    @property
    def mode(self) -> str:
        return self._mode if self.rig is not None else self.viewer.mode

    @mode.setter
    def mode(self, mode: str) -> None:
        if self.frames_vertices is None and mode != "skeleton":
            raise OohmgError("this player was given joints only: mode must be 'skeleton'")
        if self.rig is None:
            self.viewer.mode = mode
            return
        if mode not in MODES:
            raise OohmgError(f"mode must be one of {MODES}, got {mode!r}")
        self._mode = mode
        self.rig.set_mode(mode)

    def _on_frame(self, change) -> None:
        self._show(int(change["new"]))

    def _on_fps(self, change) -> None:
        new = max(1, int(change["new"]))
        if self.rig is not None:
            self.action.timeScale = new / self.fps
        else:
            self.play.interval = int(round(1000 / new))

    def _on_loop(self, change) -> None:
        if self.rig is not None:
            self.action.loop = "LoopRepeat" if change["new"] else "LoopOnce"
        else:
            self.play.repeat = bool(change["new"])

    def _on_action_time(self, change) -> None:
        """Paused or stopped in the browser: the slider and label show where."""
        t = int(np.clip(round(float(change["new"]) * self.fps), 0, self.num_frames - 1))
        self._syncing = True
        try:
            self.slider.value = t
        finally:
            self._syncing = False

    def _show(self, t: int) -> None:
        if self.rig is not None:
            self.rig.pose(self.frames_joints[t], self.frames_quaternions[t])
            if not self._syncing:
                self.action.time = t / self.fps
            self.viewer._pose = None if self.pose is None else self.pose[t]
            self.viewer._trans = None if self.trans is None else self.trans[t]
        elif self.frames_vertices is None:
            self.viewer.set_joints(self.frames_joints[t])
        else:
            self.viewer.show(self.frames_vertices[t], self.frames_joints[t], self.frames_normals[t])
            if self.pose is not None:
                self.viewer._pose = self.pose[t]
                self.viewer._trans = None if self.trans is None else self.trans[t]
        self.label.value = f"{t} / {self.num_frames - 1}   {t / self.fps:.2f} s"

    # --- output for readers without a front end --------------------------------------------------------
    def static_figure(self):
        """A filmstrip of the motion (``viz.motion_filmstrip``)."""
        return viz.motion_filmstrip(self.frames_joints, n=8, fps=self.fps)

    def __repr__(self) -> str:
        return (f"MotionPlayer({self.num_frames} frames at {self.fps:g} fps, mode={self.mode!r}, "
                f"{len(self.viewer.faces)} faces)")
