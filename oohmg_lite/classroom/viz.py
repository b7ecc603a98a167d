"""Static pictures of poses and motions with matplotlib: skeletons, meshes, camera strips, GIFs.

These figures are what the notebooks show when they are read without a kernel (on a code host, in CI),
and what the widgets (``oohmg_lite.classroom.widgets``) fall back to. Every function returns a
``matplotlib.figure.Figure`` built without pyplot, so nothing depends on a display and no figure leaks
into a global list; a notebook displays the returned object once.

Frame (as in ``skeleton``): metres, y up, the body facing +z, +x the body's left. Views:

- ``"front"``: seen from in front of the body (camera on +z): the body's left is on the picture's right.
- ``"side"``: seen from the body's right (camera on -x): the body faces the picture's right, so a
  motion that walks forward moves to the right.
- ``"top"``: seen from above with the body's forward pointing up the picture.
- ``"3d"``: a matplotlib 3D axis with y drawn upwards.

Left and right are always the body's own (``LEFT_COLOUR`` / ``RIGHT_COLOUR``, shared with the widgets).
"""
from __future__ import annotations

import io
import os
import textwrap
from pathlib import Path

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from ..assets import atomic_write
from ..body import SKIN_RGB
from ..errors import OohmgError
from ..skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, forward_kinematics

LEFT_COLOUR = "#1f6fd1"      # the body's left side
RIGHT_COLOUR = "#d62f2f"     # the body's right side
CENTRE_COLOUR = "#4a4a4a"    # spine, neck, head
MANNEQUIN_COLOUR = "#%02x%02x%02x" % SKIN_RGB  # the mannequin's wood tone (body.SKIN_RGB)
GROUND_COLOUR = "#9a9a9a"

# Bones (parent, child) grouped by the side of the child joint.
BONES = [(PARENTS[j], j) for j in range(1, NUM_JOINTS)]
SIDE = ["left" if n.startswith("left_") else "right" if n.startswith("right_") else "centre"
        for n in JOINT_NAMES]
SIDE_COLOURS = {"left": LEFT_COLOUR, "right": RIGHT_COLOUR, "centre": CENTRE_COLOUR}

# View bases: (right, up, towards the camera) in world coordinates; right x up = towards the camera.
_VIEWS = {
    "front": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "side": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
    "top": ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
}
VIEWS = tuple(_VIEWS) + ("3d",)


# ----------------------------------------------------------------------------------------------------
# input checks and geometry helpers

def to_numpy(x, name: str) -> np.ndarray:
    """float64 numpy from a tensor, array or nested list, else an ``OohmgError`` naming ``name``."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise OohmgError(f"{name} must be an array of numbers, got {type(x).__name__}") from None
    return a


def as_joints(joints, name: str = "joints", batched: bool | None = None) -> np.ndarray:
    """Check and convert joints to float64 numpy: ``(24, 3)`` (``batched=False``), ``(N, 24, 3)``
    (``batched=True``) or either (``None``). Raises ``OohmgError`` for a wrong shape or NaN."""
    if isinstance(joints, (list, tuple)) and len(joints) and not np.isscalar(joints[0]):
        joints = np.stack([to_numpy(j, name) for j in joints])
    a = to_numpy(joints, name)
    ok = {False: a.ndim == 2, True: a.ndim == 3, None: a.ndim in (2, 3)}[batched]
    if not ok or a.shape[-2:] != (NUM_JOINTS, 3) or (a.ndim == 3 and a.shape[0] == 0):
        want = {False: "(24, 3)", True: "(N, 24, 3)", None: "(24, 3) or (N, 24, 3)"}[batched]
        raise OohmgError(f"{name} must have shape {want}, got {tuple(a.shape)}")
    if not np.isfinite(a).all():
        raise OohmgError(f"{name} contains NaN or infinite values")
    return a


def _check_view(view: str) -> str:
    if view not in VIEWS:
        raise OohmgError(f"view must be one of {VIEWS}, got {view!r}")
    return view


def project(points, view: str = "front") -> np.ndarray:
    """``(..., 3)`` world points -> ``(..., 2)`` picture coordinates (right, up) of a 2D view."""
    if _check_view(view) == "3d":
        raise OohmgError("project() is for the 2D views 'front', 'side' and 'top'")
    right, up, _ = (np.asarray(v, dtype=np.float64) for v in _VIEWS[view])
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p @ right, p @ up], -1)


def _depth(points, view: str) -> np.ndarray:
    """Distance towards the camera (larger = nearer) for painter's ordering."""
    return np.asarray(points) @ np.asarray(_VIEWS[view][2], dtype=np.float64)


def _to_plot3d(p: np.ndarray) -> np.ndarray:
    """World (x, y, z) -> matplotlib 3D axes (x, -z, y): y up, still right-handed."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1)


def _bone_polyline(joints: np.ndarray, side: str) -> np.ndarray:
    """The bones of one side as one polyline with NaN breaks (one artist per side)."""
    segs = [np.stack([joints[p], joints[c], np.full(3, np.nan)]) for p, c in BONES if SIDE[c] == side]
    return np.concatenate(segs)


def _face_shading(tris: np.ndarray, light: np.ndarray, base) -> np.ndarray:
    """``(F, 3, 3)`` triangles -> ``(F, 4)`` RGBA: ambient + two-sided Lambert from ``light``.
    ``base``: one colour or ``(F, 3)`` RGB in [0, 1]."""
    from matplotlib.colors import to_rgba
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    lam = np.abs(n @ (light / np.linalg.norm(light)))  # two-sided: winding order does not matter
    if isinstance(base, str):
        rgba = np.tile(np.asarray(to_rgba(base)), (len(tris), 1))
    else:
        rgba = np.concatenate([np.asarray(base, dtype=np.float64), np.ones((len(tris), 1))], 1)
    rgba[:, :3] *= (0.38 + 0.62 * lam)[:, None]
    return rgba


# Vertex clustering (Rossignac & Borrel): snap vertices to a grid, merge each cell, drop collapsed
# triangles. Computed once on the rest pose, where limbs are apart, and reused for every pose. Vertices
# that follow different joints (``body.vertex_joint``, the mannequin's rigid parts) never share a cell, so
# a bent elbow does not average its upper-arm and forearm vertices.
_DECIMATION_CACHE: dict = {}


def decimate(body, max_faces: int = 2000):
    """``(cluster (V,), faces (F', 3), colours (C, 3) or None)`` for ``body``, with ``F' <= max_faces``:
    posed vertices become cluster means (``cluster_vertices``). 2000 shaded triangles keep a matplotlib
    panel well under a second."""
    key = (id(body), int(max_faces))
    hit = _DECIMATION_CACHE.get(key)
    if hit is not None and hit[0] is body:
        return hit[1]
    faces = np.asarray(body.faces, dtype=np.int64)
    with torch.no_grad():
        rest = body.forward(torch.zeros(NUM_JOINTS, 3)).vertices.cpu().numpy().astype(np.float64)
    part = np.asarray(getattr(body, "vertex_joint", np.zeros(len(rest))), dtype=np.int64)
    cluster, f = np.arange(len(rest)), faces
    cell = 0.01
    while len(f) > max_faces:
        keys = np.concatenate([np.floor(rest / cell).astype(np.int64), part[:, None]], 1)
        _, cluster = np.unique(keys, axis=0, return_inverse=True)
        cluster = cluster.reshape(-1)
        f = cluster[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        _, first = np.unique(np.sort(f, 1), axis=0, return_index=True)  # drop duplicate triangles
        f = f[np.sort(first)]
        cell *= 1.2
    colours = getattr(body, "vertex_colors", None)
    if colours is not None:
        colours = cluster_vertices(np.asarray(colours, dtype=np.float64)[:, :3] / 255.0, cluster)
    result = (cluster, f, colours)
    _DECIMATION_CACHE[key] = (body, result)
    return result


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5)])


def _tinted(rgb: np.ndarray, strength: float) -> np.ndarray:
    """``(..., 3)`` RGB in [0, 1] blended towards ``LEFT_COLOUR`` by ``strength``: the left-limb tint."""
    return (1 - strength) * rgb + strength * _rgb(LEFT_COLOUR)


def tint_colour(strength: float = 0.5) -> tuple:
    """The RGB of a left part of the mannequin after ``tint_left`` (before shading), for a legend."""
    return tuple(_tinted(np.array(SKIN_RGB, np.float64) / 255, strength))


def tint_left(body, cluster: np.ndarray, colours, strength: float = 0.5) -> np.ndarray:
    """``(C, 3)`` cluster colours (``decimate``'s; ``None``: the mannequin's tone) with every part that follows
    a joint of the body's **left** side blended towards ``LEFT_COLOUR`` by ``strength``, so that left and right
    limbs can be told apart on a one-colour body. Uses ``body.vertex_joint`` (the mannequin's); a body
    without it (SMPL's mesh) is returned untinted."""
    n = int(cluster.max()) + 1
    base = (np.tile(np.array(SKIN_RGB, np.float64) / 255, (n, 1)) if colours is None
            else np.asarray(colours, dtype=np.float64).copy())
    part = getattr(body, "vertex_joint", None)
    if part is None:
        return base
    left_joint = np.array([s == "left" for s in SIDE])
    share = np.bincount(cluster, weights=left_joint[np.asarray(part, dtype=np.int64)].astype(np.float64),
                        minlength=n) / np.bincount(cluster, minlength=n)
    mask = share > 0.5
    base[mask] = _tinted(base[mask], strength)
    return base


def cluster_vertices(verts: np.ndarray, cluster: np.ndarray) -> np.ndarray:
    """``(V, k)`` -> ``(C, k)`` mean of each cluster (``decimate``'s merged vertices)."""
    n = int(cluster.max()) + 1
    out = np.zeros((n, verts.shape[1]))
    np.add.at(out, cluster, verts)
    return out / np.bincount(cluster, minlength=n)[:, None]


def _load_default_body(body):
    if body is not None:
        return body
    from ..body import load_body

    return load_body()


def _pose_to_world(pose, trans, body=None, need_vertices=False):
    """``(N, 24, 3)`` axis-angle (+ ``(N, 3)`` trans) -> numpy joints ``(N, 24, 3)`` and vertices or None."""
    pose_np = as_joints(pose, "pose", batched=True)
    p = torch.as_tensor(pose_np, dtype=torch.float32)
    t = None
    if trans is not None:
        t_np = to_numpy(trans, "trans")
        if t_np.shape != (len(p), 3) or not np.isfinite(t_np).all():
            raise OohmgError(f"trans must be a finite ({len(p)}, 3) array, got {tuple(t_np.shape)}")
        t = torch.as_tensor(t_np, dtype=torch.float32)
    if body is None and not need_vertices:
        return forward_kinematics(p, t).numpy().astype(np.float64), None
    body = _load_default_body(body)
    with torch.no_grad():
        out = body.forward(p, t)
    return (out.joints.cpu().numpy().astype(np.float64), out.vertices.cpu().numpy().astype(np.float64))


class KitFigure(Figure):
    """A ``Figure`` that a notebook shows by itself: without pyplot, IPython's inline backend is never
    switched on, so the figure brings its own ``_repr_png_`` (where pyplot's formatter is active it wins,
    and the figure still shows once)."""

    def _repr_png_(self) -> bytes:
        buf = io.BytesIO()
        self.savefig(buf, format="png", dpi=80, bbox_inches="tight")
        return buf.getvalue()


def _new_figure(width: float, height: float) -> Figure:
    fig = KitFigure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


# ----------------------------------------------------------------------------------------------------
# drawing one pose on one axis

def plot_skeleton(ax, joints, view: str | None = None, linewidth: float = 2.2, marker_size: float = 3.0,
                  alpha: float = 1.0, legend: bool = False, colours: dict | None = None):
    """Draw ``(24, 3)`` joints on ``ax``: left bones in ``LEFT_COLOUR``, right in ``RIGHT_COLOUR``.

    ``view`` defaults to ``"3d"`` on a 3D axis and ``"front"`` otherwise. Returns the three line artists
    ``{"left", "right", "centre"}`` (one polyline each) so that an animation can move them in place.
    """
    j = as_joints(joints, batched=False)
    is3d = getattr(ax, "name", "") == "3d"
    view = _check_view(view or ("3d" if is3d else "front"))
    if (view == "3d") != is3d:
        raise OohmgError(f"view {view!r} needs {'a 3D' if view == '3d' else 'a 2D'} axis")
    colours = {**SIDE_COLOURS, **(colours or {})}
    lines = {}
    for side in ("centre", "left", "right"):
        pts = _bone_polyline(j, side)
        label = side if side != "centre" else None
        kw = dict(color=colours[side], lw=linewidth, marker="o", ms=marker_size, alpha=alpha,
                  label=label, solid_capstyle="round")
        if view == "3d":
            q = _to_plot3d(pts)
            lines[side], = ax.plot(q[:, 0], q[:, 1], q[:, 2], **kw)
        else:
            q = project(pts, view)
            lines[side], = ax.plot(q[:, 0], q[:, 1], **kw)
    if legend:
        ax.legend(loc="upper right", fontsize=7, frameon=False)
    return lines


def _update_skeleton(lines: dict, joints: np.ndarray, view: str) -> None:
    for side, line in lines.items():
        pts = _bone_polyline(joints, side)
        if view == "3d":
            q = _to_plot3d(pts)
            line.set_data_3d(q[:, 0], q[:, 1], q[:, 2])
        else:
            q = project(pts, view)
            line.set_data(q[:, 0], q[:, 1])


def plot_mesh(ax, vertices, faces, view: str | None = None, colour: str = MANNEQUIN_COLOUR,
              vertex_colours=None):
    """Draw a ``(V, 3)`` mesh with ``(F, 3)`` faces, shaded, on a 2D view (painter's order) or a 3D axis.
    ``vertex_colours`` ``(V, 3)`` RGB in [0, 1] overrides the single ``colour``."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    is3d = getattr(ax, "name", "") == "3d"
    view = _check_view(view or ("3d" if is3d else "front"))
    tris = v[f]
    if vertex_colours is not None:
        colour = np.asarray(vertex_colours, dtype=np.float64)[f].mean(1)
    if view == "3d":
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection
        colours = _face_shading(tris, np.array([0.4, 0.8, 1.0]), colour)
        coll = Poly3DCollection(_to_plot3d(tris), facecolors=colours, edgecolors="none", linewidths=0)
        ax.add_collection3d(coll)
        return coll
    right, up, toward = (np.asarray(x, dtype=np.float64) for x in _VIEWS[view])
    order = np.argsort(_depth(tris.mean(1), view))  # far first, near last
    tris = tris[order]
    if not isinstance(colour, str):
        colour = colour[order]
    colours = _face_shading(tris, toward + 0.6 * up + 0.3 * right, colour)
    coll = PolyCollection(project(tris, view), facecolors=colours, edgecolors=colours, linewidths=0.2)
    ax.add_collection(coll)
    return coll


def _frame_limits(ax, points: np.ndarray, view: str, centre=None, half: float | None = None,
                  ground: float | None = None) -> None:
    """Equal-aspect limits around ``points`` (``(P, 3)`` world), optionally around a given ``centre``."""
    if view == "3d":
        q = _to_plot3d(points)
        c = q.mean(0) if centre is None else _to_plot3d(np.asarray(centre, dtype=np.float64))
        h = half or 0.55 * float((q.max(0) - q.min(0)).max()) + 0.05
        lo_z = c[2] - h if ground is None else min(ground, c[2] - h)
        ax.set_xlim(c[0] - h, c[0] + h)
        ax.set_ylim(c[1] - h, c[1] + h)
        ax.set_zlim(lo_z, lo_z + 2 * h)
        ax.set_box_aspect((1, 1, 1), zoom=1.25)
        ax.set_axis_off()
        return
    q = project(points, view)
    c = q.mean(0) if centre is None else project(np.asarray(centre, dtype=np.float64), view)
    h = half or 0.55 * float((q.max(0) - q.min(0)).max()) + 0.05
    ax.set_xlim(c[0] - h, c[0] + h)
    lo = c[1] - h if ground is None or view == "top" else ground - 0.06
    ax.set_ylim(lo, lo + 2 * h)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)


def _ground_height(joints: np.ndarray) -> float:
    """Floor under the lowest joint (the foot joints sit about 2 cm above the sole)."""
    return float(joints[..., 1].min()) - 0.02


def _draw_ground(ax, view: str, ground: float, centre=(0.0, 0.0, 0.0), half: float = 1.0) -> None:
    """The floor: a line in the front and side views, a square grid (1 m half-size by default) in 3D."""
    if view in ("front", "side"):
        ax.axhline(ground, color=GROUND_COLOUR, lw=1.2, zorder=0)
    elif view == "3d":
        cx, cz = float(centre[0]), float(centre[2])
        ticks = np.linspace(-half, half, 5)
        for s in ticks:
            for a, b in (((cx + s, cz - half), (cx + s, cz + half)), ((cx - half, cz + s), (cx + half, cz + s))):
                q = _to_plot3d(np.array([[a[0], ground, a[1]], [b[0], ground, b[1]]]))
                ax.plot(q[:, 0], q[:, 1], q[:, 2], color=GROUND_COLOUR, lw=0.6, alpha=0.7)


# ----------------------------------------------------------------------------------------------------
# figures

def pose_grid(joints=None, titles=None, ncols: int | None = None, view: str = "front", mesh: bool = False,
              *, poses=None, trans=None, body=None, skeleton: bool | None = None, max_faces: int = 2000,
              panel_size: float = 2.4, legend: bool = True, left_tint: bool = False, views=None,
              title: str | None = None) -> Figure:
    """A grid of poses, one per panel, all at the same scale.

    joints: ``(N, 24, 3)`` or a list of ``(24, 3)``; or give ``poses`` ``(N, 24, 3)`` axis-angle (and
    ``trans`` ``(N, 3)``) to pose the body. ``mesh=True`` draws the body mesh (needs ``poses``), decimated
    to ``max_faces`` triangles; ``skeleton`` (default: without a mesh) draws the bones.
    ``view``: ``"front"``, ``"side"``, ``"top"`` or ``"3d"``. ``left_tint``: the mesh's left limbs tinted
    blue (``tint_left``), as the skeleton's left bones are. ``title``: one line above the whole figure.

    ``views`` (e.g. ``("front", "side")``, replacing ``view``): each pose from every view, one row of
    panels per view (labelled with its name) under each row of poses, all at one scale, so that depth
    (a squat's knees, a kick's leg, a punch's arm) shows in the side row. ``titles`` go above the first
    view's panel; the left/right legend is drawn once for the figure.
    """
    if views is not None:
        return _multi_view_grid(joints, titles, ncols, views, mesh, poses=poses, trans=trans, body=body,
                                skeleton=skeleton, max_faces=max_faces, panel_size=panel_size, legend=legend,
                                left_tint=left_tint, title=title)
    view = _check_view(view)
    j, verts, mesh_parts = _grid_world(joints, poses, trans, body, mesh, max_faces, left_tint, titles)
    if mesh:
        cluster, faces, vcol = mesh_parts
    n = len(j)
    ncols = max(1, min(n, ncols or 4))
    nrows = -(-n // ncols)
    w, h = _panel_size(view, panel_size)
    fig = _new_figure(w * ncols, h * nrows + (0.25 if titles else 0) + (0.3 if title else 0))
    pts_all = j if verts is None else verts
    # one scale for every panel, so that poses compare
    half = 0.55 * max(float(np.ptp(project(p, view) if view != "3d" else _to_plot3d(p), axis=0).max())
                      for p in pts_all) + 0.05
    for i in range(n):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d" if view == "3d" else None)
        ground = _ground_height(j[i] if verts is None else verts[i] + 0.02)
        if mesh:
            plot_mesh(ax, cluster_vertices(verts[i], cluster), faces, view, vertex_colours=vcol)
        if skeleton or (skeleton is None and not mesh):
            plot_skeleton(ax, j[i], view, linewidth=1.6 if mesh else 2.2, legend=legend and i == 0)
        _draw_ground(ax, view, ground, centre=j[i, 0], half=0.8)
        _frame_limits(ax, pts_all[i], view, centre=pts_all[i].mean(0), half=half, ground=ground)
        if view == "3d":
            ax.view_init(elev=12, azim=-65)
        if titles is not None:
            ax.set_title(str(titles[i]), fontsize=8)
    top = 0.92 if titles else 0.98
    if title:
        top = _title_above(fig, title, top, 0.3)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=top, wspace=0.05, hspace=0.15)
    return fig


def _grid_world(joints, poses, trans, body, mesh, max_faces, left_tint, titles=None):
    """pose_grid's input, checked -> (joints (N, 24, 3), vertices or None, (cluster, faces, colours) or None)."""
    if (joints is None) == (poses is None):
        raise OohmgError("pose_grid needs exactly one of joints or poses")
    verts, parts = None, None
    if poses is not None:
        j, verts = _pose_to_world(poses, trans, body, need_vertices=mesh)
        if mesh:
            body = _load_default_body(body)
            cluster, faces, vcol = decimate(body, max_faces)
            if left_tint:
                vcol = tint_left(body, cluster, vcol)
            parts = (cluster, faces, vcol)
    else:
        if mesh:
            raise OohmgError("mesh=True needs poses (axis-angle), not joints")
        j = as_joints(joints, batched=None)
        if j.ndim == 2:
            j = j[None]
    if titles is not None and len(titles) != len(j):
        raise OohmgError(f"got {len(titles)} titles for {len(j)} poses")
    return j, verts, parts


def _panel_size(view: str, panel_size: float) -> tuple[float, float]:
    """(width, height) in inches of one pose panel: square from above and in 3D, narrower upright."""
    return (panel_size, panel_size) if view in ("3d", "top") else (panel_size * 0.8, panel_size)


def _multi_view_grid(joints, titles, ncols, views, mesh, *, poses, trans, body, skeleton, max_faces,
                     panel_size, legend, left_tint, title) -> Figure:
    """``pose_grid(..., views=...)``: for each row of poses, one row of panels per view."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    views = (views,) if isinstance(views, str) else tuple(views)
    if not views:
        raise OohmgError("views must name at least one view, e.g. ('front', 'side')")
    views = tuple(_check_view(v) for v in views)
    j, verts, mesh_parts = _grid_world(joints, poses, trans, body, mesh, max_faces, left_tint, titles)
    if mesh:
        cluster, faces, vcol = mesh_parts
    n, nv = len(j), len(views)
    ncols = max(1, min(n, ncols or 4))
    pose_rows = -(-n // ncols)
    # every panel's limits are a square of one size, so square cells waste no height between the rows
    w = max(_panel_size(v, panel_size)[0] for v in views)
    draw_bones = bool(skeleton or (skeleton is None and not mesh))
    has_legend = legend and (draw_bones or (mesh and left_tint))
    # the header: the title wrapped to the figure's width (about 14 characters an inch at 9 pt), the
    # legend on its own line under it
    title_lines = textwrap.wrap(title, max(20, int(14 * w * ncols))) if title else []
    header = 0.05 + 0.2 * len(title_lines) + (0.25 if has_legend else 0)
    # room for the panel titles above the first view's row: 0.25 in for one line, 0.13 in for each more
    title_h = (0.12 + 0.13 * max(str(t).count("\n") + 1 for t in titles)) if titles is not None else 0.0
    row_h = [w + (title_h if k == 0 else 0) for k in range(nv)]
    fig = _new_figure(w * ncols, sum(row_h) * pose_rows + header)
    H = fig.get_figheight()
    gs = fig.add_gridspec(pose_rows * nv, ncols, height_ratios=row_h * pose_rows,
                          left=0.01, right=0.99, bottom=0.01, top=1 - header / fig.get_figheight(),
                          wspace=0.04, hspace=0.04)
    pts_all = j if verts is None else verts
    # one scale for every panel of every view, so that a pose's front and side (and two poses) compare
    half = 0.55 * max(float(np.ptp(project(p, v) if v != "3d" else _to_plot3d(p), axis=0).max())
                      for p in pts_all for v in views) + 0.05
    for i in range(n):
        r, c = divmod(i, ncols)
        ground = _ground_height(j[i] if verts is None else verts[i] + 0.02)
        # framed on the middle of the pose's box, not its mean, so an outstretched limb stays in the panel
        centre = (pts_all[i].max(0) + pts_all[i].min(0)) / 2
        for k, view in enumerate(views):
            ax = fig.add_subplot(gs[r * nv + k, c], projection="3d" if view == "3d" else None)
            if mesh:
                plot_mesh(ax, cluster_vertices(verts[i], cluster), faces, view, vertex_colours=vcol)
            if draw_bones:
                plot_skeleton(ax, j[i], view, linewidth=1.6 if mesh else 2.2)
            _draw_ground(ax, view, ground, centre=j[i, 0], half=0.8)
            _frame_limits(ax, pts_all[i], view, centre=centre, half=half, ground=ground)
            if view == "3d":
                ax.view_init(elev=12, azim=-65)
            (ax.text2D if view == "3d" else ax.text)(0.03, 0.97, view, transform=ax.transAxes, fontsize=7,
                                                    color="#666666", ha="left", va="top")
            if titles is not None and k == 0:
                ax.set_title(str(titles[i]), fontsize=8)
            ax.set_anchor("S")   # the square panel at the bottom of its cell: the free space above is the title's
    if title_lines:
        fig.suptitle("\n".join(title_lines), fontsize=9, x=0.01, ha="left", y=1 - 0.04 / H, va="top")
    if has_legend:
        handles = []
        if draw_bones:
            handles += [Line2D([], [], color=LEFT_COLOUR, lw=2, label="left"),
                        Line2D([], [], color=RIGHT_COLOUR, lw=2, label="right")]
        if mesh and left_tint:
            handles.append(Patch(color=tint_colour(), label="body's left (tinted)"))
        fig.legend(handles=handles, loc="upper right", ncol=len(handles), fontsize=7, frameon=False,
                   bbox_to_anchor=(0.99, 1 - (0.02 + 0.2 * len(title_lines)) / H), borderaxespad=0)
    return fig


def view_strip(images, azimuths=None, titles=None, panel_size: float = 1.8, title: str | None = None) -> Figure:
    """The original pipeline's camera images side by side: ``(V, H, W, 3)`` (one row) or
    ``(N, V, H, W, 3)`` (N rows), uint8 or floats in [0, 1]; each column titled with its azimuth.
    ``titles`` (N) label the rows; ``title`` is one line above the whole strip."""
    im = images.detach().cpu().numpy() if isinstance(images, torch.Tensor) else np.asarray(images)
    if im.ndim == 4:
        im = im[None]
    if im.ndim != 5 or im.shape[-1] not in (3, 4) or 0 in im.shape:
        raise OohmgError(f"images must have shape (V, H, W, 3) or (N, V, H, W, 3), got {tuple(np.shape(images))}")
    n, v = im.shape[:2]
    if azimuths is None:
        from ..render import AZIMUTHS as azimuths
        if len(azimuths) != v:
            azimuths = None
    if azimuths is not None and len(azimuths) != v:
        raise OohmgError(f"got {len(azimuths)} azimuths for {v} views")
    if titles is not None and len(titles) != n:
        raise OohmgError(f"got {len(titles)} row titles for {n} rows")
    aspect = im.shape[2] / im.shape[3]
    extra = 0.3 if title else 0.0
    fig = _new_figure(panel_size * v, panel_size * aspect * n + 0.3 + extra)
    for r in range(n):
        for c in range(v):
            ax = fig.add_subplot(n, v, r * v + c + 1)
            ax.imshow(im[r, c])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0 and azimuths is not None:
                ax.set_title(f"azimuth {float(azimuths[c]):g}\N{DEGREE SIGN}", fontsize=8)
            if c == 0 and titles is not None:
                ax.set_ylabel(str(titles[r]), fontsize=8)
    top = 0.9
    if title:
        top = _title_above(fig, title, top, extra)
    fig.subplots_adjust(left=0.03 if titles is None else 0.08, right=0.99, bottom=0.01, top=top,
                        wspace=0.03, hspace=0.05)
    return fig


def _title_above(fig: Figure, title: str, top: float, extra: float, fontsize: float = 9) -> float:
    """Put ``title`` over the panels and return the new ``top`` for subplots_adjust: the panels keep the
    header they had (``1 - top`` of the figure before it grew by ``extra`` inches); the title sits just
    above the panels' own titles (0.25 in), and what stays empty above it is cropped by a tight save."""
    h = fig.get_figheight()
    new_top = 1 - ((1 - top) * (h - extra) + extra) / h
    fig.suptitle(title, fontsize=fontsize, y=new_top + 0.25 / h, va="bottom")
    return new_top


def motion_filmstrip(joints, n: int = 8, view: str = "side", fps: float | None = None, titles: bool = True,
                     trajectory: bool = True, panel_size: float = 1.6, title: str | None = None) -> Figure:
    """``n`` evenly spaced frames of a ``(T, 24, 3)`` motion side by side, each panel centred on its
    frame at one common scale, with the ground line and the pelvis path through the whole motion
    (the dotted line); with ``trajectory`` a last panel shows the path from above, the sampled frames
    marked (black square: the start; dots from dark to light: the sampled frames in order).
    ``title``: one line above the whole strip."""
    j = as_joints(joints, batched=True)
    view = _check_view(view)
    if view == "3d":
        raise OohmgError("motion_filmstrip draws 2D views: 'front', 'side' or 'top'")
    T = len(j)
    n = max(1, min(int(n), T))
    idx = np.unique(np.linspace(0, T - 1, n).round().astype(int))
    ground = _ground_height(j)
    half = 0.55 * max(float(np.ptp(project(j[t], view), axis=0).max()) for t in idx) + 0.08
    path = project(j[:, 0], view)
    panels = len(idx) + int(trajectory)
    extra = 0.3 if title else 0.0
    fig = _new_figure(panel_size * 0.75 * len(idx) + (panel_size if trajectory else 0), panel_size + 0.3 + extra)
    widths = [0.75] * len(idx) + ([1.0] if trajectory else [])
    gs = fig.add_gridspec(1, panels, width_ratios=widths)
    for k, t in enumerate(idx):
        ax = fig.add_subplot(gs[0, k])
        ax.plot(path[:, 0], path[:, 1], ":", color=GROUND_COLOUR, lw=1)
        plot_skeleton(ax, j[t], view, linewidth=1.8, marker_size=2, legend=False)
        _draw_ground(ax, view, ground)
        _frame_limits(ax, j[t], view, centre=j[t, 0], half=half, ground=ground)
        if titles:
            ax.set_title(f"t={t / fps:.2f}s" if fps else f"frame {t}", fontsize=7)
    if trajectory:
        ax = fig.add_subplot(gs[0, -1])
        top = project(j[:, 0], "top")
        ax.plot(top[:, 0], top[:, 1], color=CENTRE_COLOUR, lw=1.2)
        ax.scatter(top[idx, 0], top[idx, 1], c=np.linspace(0.15, 0.9, len(idx)), cmap="viridis", s=10, zorder=3)
        ax.scatter(top[:1, 0], top[:1, 1], marker="s", color="k", s=12, zorder=4)
        ext = max(0.5, 0.6 * float(np.ptp(top, axis=0).max()))
        c = (top.max(0) + top.min(0)) / 2
        ax.set_xlim(c[0] - ext, c[0] + ext)
        ax.set_ylim(c[1] - ext, c[1] + ext)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title("path (top)", fontsize=7)
    top = 0.85
    if title:
        top = _title_above(fig, title, top, extra, fontsize=8)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=top, wspace=0.04)
    return fig


def prompt_timeline(prompt, ax=None, view: str = "front"):
    """A timeline of a :class:`~oohmg_lite.prompts.PosePrompt`: frames on the x axis, a small skeleton at
    each key.

    Returns the matplotlib axis (a new figure's when ``ax`` is None).
    """
    if ax is None:
        ax = _new_figure(max(4.0, 0.9 * len(prompt.keys) + 3.0), 1.9).add_subplot(1, 1, 1)
    T = prompt.length
    ax.axhline(0, color=GROUND_COLOUR, lw=1)
    ax.scatter(range(T), [0] * T, s=4, color=GROUND_COLOUR, zorder=2)
    ax.set_xlim(-0.08 * T, 1.08 * T)
    ax.set_ylim(-0.35, 1.25)
    ax.set_yticks([])
    ax.set_xlabel("frame")
    for s in ("left", "right", "top"):
        ax.spines[s].set_visible(False)
    width = 0.16 * T  # thumbnail width in frames (data units)
    for f, k in prompt.keys.items():
        joints = forward_kinematics(k.pose[None])[0]
        ax.scatter([f], [0], s=30, color="k", zorder=3)
        inset = ax.inset_axes([f - width / 2, 0.08, width, 0.95], transform=ax.transData)
        plot_skeleton(inset, joints, view, linewidth=1.2, marker_size=1.2)
        p = project(joints.numpy(), view)
        c, half = (p.max(0) + p.min(0)) / 2, 0.55 * float((p.max(0) - p.min(0)).max()) + 0.05
        inset.set_xlim(c[0] - half, c[0] + half)
        inset.set_ylim(c[1] - half, c[1] + half)
        inset.set_aspect("equal")
        inset.axis("off")
        ax.text(f, -0.12, k.label, ha="center", va="top", fontsize=7)
    ax.set_title(f"pose prompt: {len(prompt.keys)} known of {T} frames", fontsize=8)
    return ax


def heatmap(matrix, row_labels=None, col_labels=None, title: str | None = None, cmap: str = "viridis",
            annotate: bool | None = None, fmt: str = "{:.2f}", vmin=None, vmax=None,
            cbar_label: str | None = None, xlabel: str | None = None, ylabel: str | None = None) -> Figure:
    """A labelled ``(R, C)`` matrix (similarities, confusion, metric tables) with a colour bar; the
    values are written in the cells when the matrix is small (``annotate=None``: up to 12 x 12).
    ``xlabel`` / ``ylabel`` name what the columns and rows are."""
    m = to_numpy(matrix, "matrix")
    if m.ndim != 2 or 0 in m.shape:
        raise OohmgError(f"matrix must be 2D and non-empty, got shape {tuple(m.shape)}")
    R, C = m.shape
    for labels, k, what in ((row_labels, R, "row"), (col_labels, C, "column")):
        if labels is not None and len(labels) != k:
            raise OohmgError(f"got {len(labels)} {what} labels for {k} {what}s")
    fig = _new_figure(min(12, 1.5 + 0.55 * C), min(12, 1.0 + 0.45 * R))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(np.ma.masked_invalid(m), cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    cb = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.03)
    if cbar_label:
        cb.set_label(cbar_label, fontsize=8)
    ax.set_xticks(range(C), [str(s) for s in col_labels] if col_labels is not None else range(C),
                  rotation=45 if col_labels is not None else 0, ha="right" if col_labels is not None else "center",
                  fontsize=7)
    ax.set_yticks(range(R), [str(s) for s in row_labels] if row_labels is not None else range(R), fontsize=7)
    if annotate or (annotate is None and R <= 12 and C <= 12):
        lo, hi = im.get_clim()
        for r in range(R):
            for c in range(C):
                if np.isfinite(m[r, c]):
                    bright = (m[r, c] - lo) / (hi - lo + 1e-12) > 0.6
                    ax.text(c, r, fmt.format(m[r, c]), ha="center", va="center", fontsize=6,
                            color="black" if bright else "white")
    if title:
        ax.set_title(title, fontsize=9)
    if xlabel:
        ax.set_xlabel(xlabel, fontsize=8)
    if ylabel:
        ax.set_ylabel(ylabel, fontsize=8)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------------
# files

def save_png(fig: Figure, path: str | os.PathLike, dpi: int = 100) -> Path:
    """Write ``fig`` as a PNG through a temporary file (no half-written picture on error)."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))


def save_image(image, path: str | os.PathLike) -> Path:
    """Write a ``(H, W, 3)`` uint8 array (e.g. ``render.contact_sheet``) as a PNG, atomically."""
    from PIL import Image
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[-1] not in (3, 4) or arr.dtype != np.uint8:
        raise OohmgError(f"image must be a (H, W, 3) uint8 array, got {arr.shape} {arr.dtype}")
    return atomic_write(path, lambda tmp: Image.fromarray(arr).save(tmp, format="PNG"))


def figure_png(fig: Figure, dpi: int = 80) -> bytes:
    """The PNG bytes of ``fig`` (for a notebook's static fallback)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _motion_world(motion, pose, trans, body, mesh):
    """(joints (T, 24, 3), vertices or None, fps or None) from a Clip-like, joints or pose + trans."""
    fps = None
    if motion is not None and hasattr(motion, "pose"):
        if pose is not None:
            raise OohmgError("give a clip or pose, not both")
        pose, trans, fps = motion.pose, getattr(motion, "trans", None), getattr(motion, "fps", None)
        motion = None
    if (motion is None) == (pose is None):
        raise OohmgError("give the motion as joints (T, 24, 3), a clip, or pose= (T, 24, 3) with trans=")
    if pose is not None:
        j, v = _pose_to_world(pose, trans, body, need_vertices=mesh)
        return j, v, fps
    if mesh:
        raise OohmgError("mesh=True needs pose= (axis-angle), not joints")
    return as_joints(motion, batched=True), None, fps


def animate_gif(motion=None, path: str | os.PathLike | None = None, fps: float | None = None, *, pose=None,
                trans=None, view: str = "side", mesh: bool = False, body=None, size: float = 3.0,
                dpi: int = 80, stride: int = 1, follow: bool | None = None, max_faces: int = 1500) -> Path:
    """Write a looping GIF of a motion to ``path`` atomically and return the path.

    motion: joints ``(T, 24, 3)`` or a ``Clip``-like (``.pose``, ``.trans``, ``.fps``); or ``pose=``
    ``(T, 24, 3)`` axis-angle with ``trans=`` ``(T, 3)``. ``fps`` defaults to the clip's, else 20; every
    ``stride``-th frame is drawn (the GIF keeps real time). ``follow`` keeps the body centred (default:
    when the pelvis travels more than 1.5 m). Every frame is drawn in place on one figure, so a 100-frame
    skeleton GIF takes a few seconds.
    """
    from PIL import Image

    if path is None:
        raise OohmgError("animate_gif needs a path")
    view = _check_view(view)
    j, verts, clip_fps = _motion_world(motion, pose, trans, body, mesh)
    fps = float(fps if fps is not None else clip_fps or 20)
    if not fps > 0 or int(stride) < 1:
        raise OohmgError(f"fps must be positive and stride >= 1, got fps={fps}, stride={stride}")
    idx = np.arange(0, len(j), int(stride))
    if mesh:
        cluster, faces, vcol = decimate(_load_default_body(body), max_faces)
    travel = float(np.ptp(j[:, 0, [0, 2]], axis=0).max())
    follow = travel > 1.5 if follow is None else follow
    ground = _ground_height(j)
    pts = j if verts is None else verts
    fig = _new_figure(size, size)
    ax = fig.add_subplot(1, 1, 1, projection="3d" if view == "3d" else None)
    if view == "3d":
        ax.view_init(elev=12, azim=-65)
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.93)
    half = 0.55 * max(float(np.ptp(project(p, view) if view != "3d" else _to_plot3d(p), axis=0).max())
                      for p in pts[idx]) + 0.08
    whole = pts.reshape(-1, 3)
    lines, coll = None, None
    frames = []
    for t in idx:
        if mesh:
            if coll is not None:
                coll.remove()
            coll = plot_mesh(ax, cluster_vertices(verts[t], cluster), faces, view, vertex_colours=vcol)
        if lines is None:
            lines = plot_skeleton(ax, j[t], view, linewidth=1.6 if mesh else 2.2)
            if mesh and view != "3d":
                for line in lines.values():
                    line.set_alpha(0.5)  # the bones stay readable without hiding the body
            _draw_ground(ax, view, ground, centre=(whole.max(0) + whole.min(0)) / 2,
                         half=max(0.8, 0.5 * float(np.ptp(whole[:, [0, 2]], axis=0).max())))
            if view == "3d":
                _frame_limits(ax, whole, view, ground=ground)
            text = ax.set_title("", fontsize=8)
        else:
            _update_skeleton(lines, j[t], view)
        if view != "3d":
            c = j[t, 0] if follow else (whole.max(0) + whole.min(0)) / 2
            h = half if follow else max(half, 0.55 * float(np.ptp(project(whole, view), axis=0).max()) + 0.08)
            _frame_limits(ax, whole if not follow else pts[t], view, centre=c, half=h, ground=ground)
        text.set_text(f"t = {t / fps:.2f} s")  # also keeps identical poses from merging into one GIF frame
        fig.canvas.draw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        frames.append(Image.fromarray(rgb).quantize(colors=96, method=Image.Quantize.FASTOCTREE))
    duration = int(round(1000 * int(stride) / fps))

    def write(tmp):
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=duration,
                       loop=0, disposal=1)
    return atomic_write(path, write)
