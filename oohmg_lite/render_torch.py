"""The original pipeline's 5-camera rig in plain torch: the mannequin ray-cast analytically, batched.

The pyrender backend (``render.py``) rasterises the mannequin's triangle mesh one pose at a time through
OpenGL; at 64 px that is ~50 poses/s on a CPU core and it is what kept the kit's datasets small (issue 9).
The mannequin is made of 25 simple solids (``body._mannequin_parts``): tapered capsules, some flattened,
and two ellipsoids. Each is an affine image of a *round cone* (two spheres, radii ``r0`` and ``r1``,
``L`` apart, and the cone tangent to both; an ellipsoid is one with ``L = 0``), and a ray meets a round
cone in closed form. So this backend renders N poses x 5 views in one call, on whatever device the poses
are on:

1. pose the solids (``skeleton.forward_kinematics``) and frame each pose exactly as ``render.Renderer``
   does (the mesh's bounding-box centre on the look-at point, the camera pulled back only when a pose
   would leave the frame);
2. cull: each solid's projection is bounded by the hull of its end spheres' projected discs; the pixels
   whose centre lies near that hull form one run per image row, found in closed form (``_fast_runs``), so
   that the flattened list of (pose, view, solid, pixel) pairs is made row by row, each pair once;
3. cover: for each pair, the exact signed distance from the pixel centre's ray to the solid (closed form,
   in the solid's canonical frame) and its gradient across the pixel give the distance at each of the 4
   samples of OpenGL's 4x multisampling, which pyrender uses (to first order: exact on straight edges, a
   few hundredths of a pixel off on the tightest curves); a sample is covered where it is <= 0;
4. z-buffer: ``scatter_reduce("amin")`` of one int32 key per sample, the depth where the ray enters the
   sphere around the solid's nearest axis point (exact side-on, only used to order solids) above the
   solid's index, so that the nearest solid wins and tells which one it was;
5. resolve as OpenGL does: each sample takes its solid's shading at the pixel centre (the exact entry of
   the centre ray), with pyrender's own shading (the metallic-roughness BRDF of its ``mesh.frag``, same
   light, ambient term, vertex colour and gamma; the mesh's interpolated vertex normals,
   ``_ring_normals``), the background where no solid covers it; a pixel is the mean of its 4 samples. So
   each pair that won a sample is shaded once and weighted by the samples it won.

What remains different from pyrender is the mesh's faceting: its limbs are 10-sided (the solids take the
polygon's width across each line of sight) and its edges fall on other pixels by a fraction of a sample.
Measured on 106 varied poses (``tests/test_render_torch.py``): silhouette IoU min 0.985 / mean 0.991; the
mini teacher's features, cosine min 0.992 / mean 0.998 (all >= 0.98). Speed on one CPU thread, 256 poses,
5 views at 64 px: ~800-950 poses/s on a shared 2-core machine, 18-22x pyrender's rate in the bench. The
work is ~5k (pixel, solid) pairs per pose at ~60 tensor operations each and ~2.2k shaded pairs at ~130;
the poses are posed, framed and tabulated 256 at a time, the pixel work done 8 poses at a time so that its
tensors stay in the cache. The fast path avoids what is slow on CPU next to arithmetic: ``torch.where``,
comparisons, advanced indexing and ``take`` (``index_select`` instead), ``pow`` (``exp`` of ``log``) and
the square root of 0 (arguments are clamped to 1e-30).

``differentiable=True`` renders soft float images with gradients w.r.t. the pose, also at the silhouette:
each solid covers the pixel centre's ray with ``sigmoid(signed distance / sigma)`` (ray to the solid, in
pixels; ``sigma = 0.15`` px), the covering solids are blended by a soft z-buffer (SoftRas, Liu et al.
2019) and the body over the background by the probability that any solid covers the ray.
"""
from __future__ import annotations

import inspect
import math

import numpy as np
import torch

from . import body as body_module
from . import skeleton
from .body import Body, load_body
from .errors import OohmgError
from .render import (AMBIENT, AZIMUTHS, BACKGROUND, CAMERA_DISTANCE, ELEVATION_DEG, FRAME_HEIGHT,
                     LEFT_TINT_RGB, LIGHT_INTENSITY, LIGHT_RAISE_DEG, ROUGHNESS, _FIT_MARGIN,
                     camera_direction, is_left_joint, look_at_rotation)

# OpenGL's standard 4x multisample positions inside a pixel (x right, y down from the pixel's top left).
SAMPLES_4X = ((0.375, 0.875), (0.875, 0.625), (0.125, 0.375), (0.625, 0.125))
_LIMB_SECTIONS = inspect.signature(body_module._limb).parameters["sections"].default
_LIMB_CAP = inspect.signature(body_module._limb).parameters["cap"].default
_SOLID_BITS = 5  # solid index in the low bits of a fast z-buffer key (32 solids at most)
_COVER_ROWS, _SHADE_ROW = 15, 10  # the rows of the fast mode's table (TorchRenderer._table) that its
#                                   coverage needs (the first ones) and its shading (from _SHADE_ROW on)
_FAST_BATCH = 256  # poses that the fast mode poses, frames and tabulates at once (then culls and renders by chunk)
_FAST_REACH = 0.5  # px beyond a solid's discs that a pixel centre may lie and a sample (0.4 px off) be covered
_FAST_MISS = 1 << 30                 # fast z-buffer: flag of a sample that its solid does not cover
_FAST_EMPTY = torch.iinfo(torch.int32).max
_TINY = 1e-30  # what the fast mode clamps a square root's argument to, not 0: sqrt(0) takes a slow path on CPU


# ---------------------------------------------------------------------------------------------------
# The mannequin's solids
# ---------------------------------------------------------------------------------------------------

def _record_solids(J: np.ndarray) -> list[tuple[int, str, tuple, dict, tuple, object]]:
    """``(joint, kind, args, kwargs, rgb, mesh)`` of every part of the mannequin: ``body._mannequin_parts`` run
    with its two shape builders wrapped so that their arguments are kept. One source of truth for the
    body's shape: the mesh and these solids cannot drift apart."""
    made = {}
    limb, ellipsoid = body_module._limb, body_module._ellipsoid

    def record(kind, fn):
        def wrapped(*args, **kwargs):
            mesh = fn(*args, **kwargs)
            made[id(mesh)] = (kind, args, kwargs)
            return mesh
        return wrapped

    body_module._limb, body_module._ellipsoid = record("limb", limb), record("ellipsoid", ellipsoid)
    try:
        parts = body_module._mannequin_parts(J)
    finally:
        body_module._limb, body_module._ellipsoid = limb, ellipsoid
    return [(j, *made[id(mesh)], rgb, mesh) for j, mesh, rgb in parts]


def _ring_normals(mesh, M: np.ndarray, p0: np.ndarray, L: float, cap: int) -> np.ndarray:
    """The shading normals pyrender interpolates on a limb's mesh, as a table ``(2, 2 cap + 2)``: for each
    ring of the surface of revolution (bottom pole to top pole), its profile parameter ``tau`` (see
    ``_profile_tau``) and the angle of its vertex normal above the radial direction (canonical frame).
    The mesh is coarse (``cap`` segments per quarter circle), so these differ from the smooth solid's by
    up to ~15 degrees; the teacher, trained on pyrender's images, sees that banding."""
    from .render import _vertex_face_incidence, _vertex_normals
    v = np.asarray(mesh.vertices, float)
    n = _vertex_normals(v, mesh.faces, _vertex_face_incidence(mesh.faces, len(v))).astype(float)
    u = (v - p0) @ np.linalg.inv(M).T
    nc = n @ M  # normals transform by the inverse transpose of the canonical -> world map
    rho = np.linalg.norm(u[:, :2], axis=1)
    radial = np.where(rho[:, None] > 1e-9, u[:, :2] / np.maximum(rho, 1e-9)[:, None], 0.0)
    phi = np.arctan2(nc[:, 2], (nc[:, :2] * radial).sum(1))
    tau = _profile_tau(rho, u[:, 2], L, np)
    nodes = np.linspace(0.0, 1.0, 2 * cap + 2)
    ring = np.abs(tau[:, None] - nodes).argmin(1)
    return np.stack([nodes, [phi[ring == i].mean() for i in range(len(nodes))]])


def _profile_tau(rho, z, L, xp=torch):
    """Where a point of a limb lies along its profile, in [0, 1]: the bottom cap's quarter circle (by
    angle), the straight part (by height), the top cap, with ``2 cap + 2`` rings evenly spaced in it."""
    half = 0.5 / (1 + 1 / (2 * _LIMB_CAP))  # share of tau per cap: cap segments out of 2 cap + 1
    seg = half / _LIMB_CAP                     # tau per segment
    below = (xp.arctan2(z, rho) + math.pi / 2) / (math.pi / 2) * half
    above = 1 - (math.pi / 2 - xp.arctan2(z - L, rho)) / (math.pi / 2) * half
    middle = half + seg * z / xp.maximum(L, 1e-9) if xp is np else half + seg * z / L.clamp(min=1e-9)
    return xp.where(z < 0, below, xp.where(z > L, above, middle))


class Solids:
    """The mannequin as P round cones in canonical form, each attached to one joint.

    A point ``u`` of solid p's canonical round cone (axis along z from 0 to ``L[p]``, radii ``r0[p]`` and
    ``r1[p]``) sits at ``offset[p] + M[p] @ u`` in the rest frame of joint ``joint[p]`` (relative to the
    rest joint). ``rgb (P, 3)`` in [0, 1]; ``left (P,)``: the solid belongs to a left limb.
    """

    def __init__(self):
        J = skeleton.rest_joints().double().numpy()
        rows = _record_solids(J)
        P = len(rows)
        if P > 2 ** _SOLID_BITS:
            raise OohmgError(f"the torch renderer handles at most {2 ** _SOLID_BITS} solids, got {P}")
        M, off, r0, r1, L = np.zeros((P, 3, 3)), np.zeros((P, 3)), np.zeros(P), np.zeros(P), np.zeros(P)
        sections = np.zeros(P)
        profile = np.zeros((P, 2, 2 * _LIMB_CAP + 2))  # (tau, normal angle) at each ring, see _mesh_normal
        profile[:, 0] = np.linspace(0.0, 1.0, 2 * _LIMB_CAP + 2)
        for p, (j, kind, args, kw, _, mesh) in enumerate(rows):
            if kind == "limb":
                a = dict(zip(("p0", "p1", "r0", "r1", "side", "squash"), args), **kw)
                p0, p1 = np.asarray(a["p0"], float), np.asarray(a["p1"], float)
                frame = body_module._frame(p1 - p0, np.asarray(a.get("side", (0.0, 0.0, 1.0)), float))
                M[p] = frame @ np.diag([1.0, a.get("squash", 1.0), 1.0])
                sections[p] = a.get("sections", _LIMB_SECTIONS)
                off[p], L[p] = p0 - J[j], np.linalg.norm(p1 - p0)
                r0[p], r1[p] = a["r0"], a["r1"]
                profile[p] = _ring_normals(mesh, M[p], p0, L[p], a.get("cap", _LIMB_CAP))
            else:
                a = dict(zip(("centre", "radii"), args), **kw)
                M[p] = np.diag(np.asarray(a["radii"], float))
                off[p], r0[p], r1[p] = np.asarray(a["centre"], float) - J[j], 1.0, 1.0
                # The unit sphere's rings at the profile's nodes: interpolated, their normal angle is the
                # point's own elevation (both are linear in tau on each cap), so the fast mode's mesh
                # normal of an ellipsoid is its exact normal.
                profile[p, 1] = np.r_[np.linspace(-np.pi / 2, 0, _LIMB_CAP + 1), np.linspace(0, np.pi / 2, _LIMB_CAP + 1)]
        self.joint = torch.tensor([r[0] for r in rows])
        self.profile = torch.from_numpy(profile).float()
        self.sections = torch.from_numpy(sections).float()  # of each limb's cross-section (0: ellipsoid)
        self.smooth = torch.from_numpy(L == 0)  # ellipsoids: analytic normals (the fast mode: by their profile)
        self.M = torch.from_numpy(M).float()
        self.M_inv = torch.from_numpy(np.linalg.inv(M)).float()
        self.offset = torch.from_numpy(off).float()
        self.r0, self.r1, self.L = (torch.from_numpy(x).float() for x in (r0, r1, L))
        # Tangent cone of the two spheres: sin of its half-angle (0 for straight capsules and ellipsoids).
        self.sin = torch.from_numpy(np.where(L > 0, (r0 - r1) / np.maximum(L, 1e-9), 0.0)).float()
        self.rgb = torch.tensor([r[4] for r in rows], dtype=torch.float32) / 255.0
        self.left = torch.tensor([is_left_joint(r[0]) and r[4] == body_module.SKIN_RGB for r in rows])
        # Radius of a bounding sphere around each end, in metres (canonical radius x the largest stretch).
        stretch = np.linalg.svd(M, compute_uv=False).max(1)
        self.scale = torch.from_numpy(stretch).float()  # metres per canonical unit, for soft edges
        self.shrink = torch.from_numpy(np.linalg.svd(M, compute_uv=False).min(1)).float()  # the least stretch
        self.num = P
        # The fast mode culls each solid by the hull of its two end spheres (bounding its end ellipsoids).
        self.end_axis = torch.from_numpy(np.stack([np.zeros((P, 3)), np.c_[np.zeros((P, 2)), L]], 1)).float()
        self.end_bound = torch.from_numpy(np.stack([r0, r1], 1) * stretch[:, None]).float()  # (P, 2) metres
        # For the differentiable mode's boxes, long solids are cut into pieces about as long as they are
        # thick, each bounded by the spheres at its two ends: diagonal limbs then cover far fewer pixels.
        cuts = np.clip(np.ceil(L / (2 * np.maximum(r0, r1))), 1, 4).astype(int)
        self.piece_solid = torch.from_numpy(np.repeat(np.arange(P), cuts))
        a = np.concatenate([np.arange(c) / c for c in cuts])
        b = np.concatenate([np.arange(1, c + 1) / c for c in cuts])
        self.piece_span = torch.from_numpy(np.stack([a, b], 1)).float()                # (Q, 2) of L
        q = self.piece_solid.numpy()
        rmax = np.maximum(r0[q] + (r1[q] - r0[q]) * a, r0[q] + (r1[q] - r0[q]) * b)
        self.piece_bound = torch.from_numpy(rmax * stretch[q]).float()


# ---------------------------------------------------------------------------------------------------
# Ray versus round cone, in canonical coordinates
# ---------------------------------------------------------------------------------------------------

def _sphere_entry(od, c, dd):
    """Entry parameter of rays ``o + t d`` into a sphere (``od = (o - centre).d``, ``c = |o - centre|^2 -
    r^2``, ``dd = |d|^2``); ``inf`` where the ray misses."""
    h = od * od - dd * c
    t = -(od + h.clamp(min=1e-30).sqrt()) / dd  # clamped above 0: sqrt has no gradient at 0
    return torch.where(h >= 0, t, torch.inf)


def _cone_entry(o, d, dd, ra, rb, L, s):
    """Entry parameter of rays into a round cone (see ``Solids``), ``inf`` on a miss.

    The surface is sphere A (centre 0, ``ra``), sphere B (centre ``(0, 0, L)``, ``rb``) and the cone tangent
    to both: points with ``rho cos(a) + z sin(a) = ra`` (``s = sin(a)``), between the tangent circles
    ``z = ra s`` and ``z = L + rb s``. The solid is convex, so its entry is the nearest of the three entries.
    Written for speed: terms that do not depend on the ray are formed on the small per-solid tensors.
    """
    (ox, oy, oz), (dx, dy, dz) = o, d
    oxy = ox * ox + oy * oy
    od_xy = ox * dx + oy * dy
    od = od_xy + oz * dz
    dz2 = dz * dz
    t = torch.minimum(_sphere_entry(od, oxy + oz * oz - ra * ra, dd),
                      _sphere_entry(od - L * dz, oxy + (oz - L) ** 2 - rb * rb, dd))
    # The cone: a t^2 + 2 b t + c = 0 with cos^2 = 1 - s^2.
    c2 = 1.0 - s * s
    q = ra - s * oz
    a = c2 * dd - dz2
    b = c2 * od_xy + (s * q) * dz
    h = b * b - a * (c2 * oxy - q * q)
    tc = -(b + h.clamp(min=1e-30).sqrt()) / a  # the nearer root; a < 0 (a ray along the axis) enters by a cap
    z = oz + tc * dz
    ok = (h >= 0) & (z >= ra * s) & (z <= L + rb * s)
    return torch.where(ok, torch.minimum(t, tc), t)


def _cone_normal(u, ra, rb, L, s):
    """Outward unit normal (canonical) at points ``u (..., 3)`` on a round cone's surface."""
    rho = (u[..., 0] ** 2 + u[..., 1] ** 2 + 1e-20).sqrt()
    zc = u[..., 2] - rho * s / (1.0 - s * s).sqrt()  # centre, on the axis, of the sphere touching u
    zc = torch.minimum(zc.clamp(min=0), L)
    return torch.nn.functional.normalize(torch.stack([u[..., 0], u[..., 1], u[..., 2] - zc], -1), dim=-1)


def _mesh_normal(u, L, table, p):
    """pyrender's interpolated vertex normal (canonical) at points ``u (M, 3)`` of limbs ``p (M,)``, whose
    profiles are ``table (P, 2, R)`` (``_ring_normals``): the ring normals' angle, linearly interpolated."""
    rho = (u[..., 0] ** 2 + u[..., 1] ** 2 + 1e-20).sqrt()
    tau = _profile_tau(rho, u[..., 2], L) * (table.shape[-1] - 1)
    i = tau.detach().floor().clamp(0, table.shape[-1] - 2).long()
    phi0, phi1 = table[p, 1, i], table[p, 1, i + 1]
    phi = phi0 + (tau - i).clamp(0, 1) * (phi1 - phi0)
    c = phi.cos() / rho
    return torch.stack([u[..., 0] * c, u[..., 1] * c, phi.sin()], -1)


def _cone_entry_fast(o, d, dd, ra, rb, L, s):
    """``_cone_entry`` without ``torch.where`` (slow on CPU): a miss of a part of the surface adds a
    penalty of ``1e9`` times how far it missed, so that the nearest entry is still the minimum; a ray that
    misses the solid gets a parameter of order 1e9 x its miss or more, not ``inf``."""
    (ox, oy, oz), (dx, dy, dz) = o, d
    big = 1e9
    oxy = (ox * ox).addcmul_(oy, oy)
    od_xy = (ox * dx).addcmul_(oy, dy)
    od = torch.addcmul(od_xy, oz, dz)
    nidd = dd.reciprocal().neg_()

    def sphere(odc, c):
        h = (odc * odc).addcmul_(dd, c, value=-1.0)
        return h.clamp(min=_TINY).sqrt_().add_(odc).mul_(nidd).add_(h.mul_(-big).clamp_(min=0))

    t = torch.minimum(sphere(od, (oz * oz).add_(oxy).sub_(ra * ra)),
                      sphere(torch.addcmul(od, L, dz, value=-1.0), (oz - L).square_().add_(oxy).sub_(rb * rb)))
    c2 = 1.0 - s * s
    q = ra - s * oz
    a = (c2 * dd).addcmul_(dz, dz, value=-1.0)
    b = (c2 * od_xy).addcmul_(s * q, dz)
    h = (b * b).addcmul_(a, (c2 * oxy).addcmul_(q, q, value=-1.0), value=-1.0)
    tc = h.clamp(min=_TINY).sqrt_().add_(b).div_(a).neg_()          # the nearer root
    z = torch.addcmul(oz, tc, dz)
    pen = h.neg_().clamp_(min=0).add_((ra * s - z).clamp_(min=0)).add_(z.sub_(L).sub_(rb * s).clamp_(min=0))
    return torch.minimum(t, tc.add_(pen.mul_(big)))


def _profile_tau_fast(rho, z, L):
    """``_profile_tau`` without ``torch.where``: one angle serves both caps (the height below ``z = 0``,
    or above ``z = L``, is 0 elsewhere) and the straight part's share is clamped to its range."""
    half = 0.5 / (1 + 1 / (2 * _LIMB_CAP))
    seg = half / _LIMB_CAP
    cap = z.clamp(max=0.0).add_((z - L).clamp_(min=0.0))
    middle = (z.clamp(min=0.0) / L.clamp(min=1e-9)).clamp_(max=1.0).mul_(seg)
    return torch.atan2(cap, rho).mul_(half / (math.pi / 2)).add_(middle).add_(half)


def _fresnel(vh):
    """pyrender's Schlick Fresnel term of its dielectric material, from ``v.h`` (clamped to [0, 1])."""
    f0 = 0.04
    return f0 + (1 - f0) * (1 - vh.clamp(0.0, 1.0)) ** 5


def _shade_parts(nx, ny, nz, view, rgb_gamma):
    """``TorchRenderer._shade`` for the fast mode, the same arithmetic in fewer passes: the normal n (3
    tensors (M,), of any length), ``view (8, M)``: the unit directions to the camera v and to the light l,
    ``1 / |l + v|`` and the Fresnel term (``TorchRenderer._view_light``), and the colours with gamma
    applied, ``rgb ** (1 / 2.2) (3, M)`` (positive: the gamma of a product is the product of gammas) ->
    ``(3, M)``."""
    vx, vy, vz, lx, ly, lz, hs, F = view
    s = (nx * nx).addcmul_(ny, ny).addcmul_(nz, nz).clamp_(min=1e-24).rsqrt_()
    nl = (nx * lx).addcmul_(ny, ly).addcmul_(nz, lz).mul_(s)
    nv = (nx * vx).addcmul_(ny, vy).addcmul_(nz, vz).mul_(s)
    nh = (nl + nv).mul_(hs).clamp_(0.0, 1.0)                   # n.h with h = (l + v) / |l + v|
    nl.clamp_(0.001, 1.0)
    nv.abs_().clamp_(0.001, 1.0)
    kk = (ROUGHNESS + 1) ** 2 / 8
    G = (nv * nl).div_(nv.mul(1 - kk).add_(kk).mul_(nl.mul(1 - kk).add_(kk)))
    a2r = ROUGHNESS ** 4
    q = nh.mul_(nh).mul_(a2r - 1).add_(1)
    D = q.mul_(q).mul_(math.pi).reciprocal_().mul_(a2r)
    spec = G.mul_(D).mul_(F).div_((nl * nv).mul_(4).add_(0.001))
    light = (1 - F).mul_(0.96 / math.pi).add_(spec).mul_(nl).mul_(LIGHT_INTENSITY).add_(AMBIENT)
    # Gamma 2.2 as exp(log(x) / 2.2): several times faster than pow on CPU.
    return (rgb_gamma * light.clamp_(min=1e-8).log_().mul_(1 / 2.2).exp_()).clamp_(max=1.0)


def _mesh_normal_parts(u, L, phis, p):
    """``_mesh_normal`` for the fast mode: components ``u`` (3 tensors (M,)), the profiles' normal angles
    ``phis (P, R)``, gathered flat; returns the 3 components (an ellipsoid's profile gives the unit
    sphere's own normal, see ``Solids``)."""
    ux, uy, uz = u
    rho = (ux * ux + uy * uy + 1e-20).sqrt_()
    n = phis.shape[-1]
    tau = _profile_tau_fast(rho, uz, L) * (n - 1)
    i = tau.floor().clamp_(0, n - 2)
    flat = p * n + i.long()
    phi0, phi1 = phis.view(-1).index_select(0, flat), phis.view(-1).index_select(0, flat + 1)
    phi = phi0 + (tau - i).clamp_(0, 1) * (phi1 - phi0)
    c = phi.cos() / rho
    return ux * c, uy * c, phi.sin_()


def _closest_to_axis(o, d, dd, ra, rb, L):
    """Where rays pass closest to a round cone's axis segment: the ray parameter ``t``, the radius ``r``
    there (``ra`` to ``rb`` along the segment, clamped to it), and ``r`` minus the ray's distance: a signed
    distance to the solid's silhouette in canonical units (positive inside)."""
    (ox, oy, oz), (dx, dy, dz) = o, d
    od = ox * dx + oy * dy + oz * dz
    z = ((dd * oz - dz * od) / (dd - dz * dz).clamp(min=1e-12)).clamp(min=0)
    z = torch.minimum(z, L)
    t = (z * dz - od) / dd
    gap2 = (ox + t * dx) ** 2 + (oy + t * dy) ** 2 + (oz + t * dz - z) ** 2
    r = ra + (rb - ra) * z / L.clamp(min=1e-12)
    return t, r, r - (gap2 + 1e-12).sqrt()


# ---------------------------------------------------------------------------------------------------
# The renderer
# ---------------------------------------------------------------------------------------------------

class TorchRenderer:
    """``render.Renderer``'s rig and look for the mannequin, in torch (see the module docstring).

    image_size, azimuths, elevation_deg, distance, frame_height, center, background: as ``Renderer``;
    tint_left: colour the body's left limbs ``render.LEFT_TINT_RGB`` (for figures; the teacher is trained
    on untinted renders); samples: rays per pixel, 4 (OpenGL's 4x multisampling, pyrender's look) or 1;
    chunk: poses per inner batch (memory); sigma (pixels), gamma (metres): the differentiable mode's edge
    softness and soft z-buffer depth scale. Its images' teacher features agree with the exact mode's at
    cosine ~0.986 with sigma = 0.15 px (0.87 at 0.5 px: the mini teacher is sensitive to blurred edges).
    """

    def __init__(self, image_size: int = 64, body: Body | None = None, azimuths=AZIMUTHS,
                 elevation_deg: float = ELEVATION_DEG, distance: float = CAMERA_DISTANCE,
                 frame_height: float = FRAME_HEIGHT, center: bool = True, background=BACKGROUND,
                 tint_left: bool = False, samples: int = 4, chunk: int = 8, sigma: float = 0.15,
                 gamma: float = 0.01):
        if not isinstance(image_size, (int, np.integer)) or not 8 <= image_size <= 4096:
            raise OohmgError(f"image_size must be an integer in [8, 4096], got {image_size!r}")
        if samples not in (1, 4):
            raise OohmgError(f"samples must be 1 or 4 rays per pixel, got {samples!r}")
        self.body = load_body() if body is None else body
        if self.body.name != "mannequin":
            raise OohmgError(f"the torch renderer draws the mannequin's solids; body {self.body.name!r} "
                             "has a mesh only: render it with render.Renderer (pyrender)")
        self.image_size, self.samples, self.chunk = int(image_size), samples, int(chunk)
        self.sigma, self.gamma = float(sigma), float(gamma)
        self.azimuths = tuple(float(a) for a in azimuths)
        self.elevation_deg, self.distance, self.center = float(elevation_deg), float(distance), bool(center)
        self._tan = frame_height / 2.0 / self.distance
        self.background = torch.tensor(background, dtype=torch.float32) / 255.0
        dirs = np.stack([camera_direction(a, self.elevation_deg) for a in self.azimuths])
        self._dirs = torch.from_numpy(dirs).float()                                            # (K, 3)
        self._R = torch.from_numpy(np.stack([look_at_rotation(d) for d in dirs])).float()      # (K, 3, 3)
        lateral = self._R[:, :, :2].transpose(1, 2) / (_FIT_MARGIN * self._tan)               # (K, 2, 3)
        self._reach = torch.cat([lateral, -lateral], 1).add(self._R[:, None, :, 2]).reshape(-1, 3)  # see _setup
        self._light = torch.from_numpy(np.stack([camera_direction(a, self.elevation_deg + LIGHT_RAISE_DEG)
                                                 for a in self.azimuths])).float()             # (K, 3)
        # For the fast mode's shading, per view and pixel (K S S): the unit direction to the camera v and to
        # the light l (camera frame), 1 / |l + v| and the Fresnel term, which depend on them alone.
        light_cam = torch.einsum("kj,kji->ki", self._light, self._R)                        # (K, 3)
        step = 2 * self._tan / self.image_size
        c = (torch.arange(self.image_size, dtype=torch.float32) + 0.5) * step - self._tan
        view = torch.nn.functional.normalize(torch.stack(
            [-c.expand(self.image_size, -1), c[:, None].expand(-1, self.image_size),
             torch.ones(self.image_size, self.image_size)], -1).reshape(-1, 3), dim=-1)        # (S S, 3)
        v, l = view.expand(len(light_cam), -1, -1), light_cam[:, None].expand_as(view.expand(len(light_cam), -1, -1))
        hs = (l + v).norm(dim=-1).reciprocal()
        self._view_light = torch.cat([v, l, hs[..., None], _fresnel((v * l).sum(-1) * hs + hs)[..., None]],
                                     -1).reshape(-1, 8).T.contiguous()                        # (8, K S S)
        with torch.no_grad():
            rest = self.body.forward(torch.zeros(24, 3)).vertices
        self._rest_centre = (rest.min(0).values + rest.max(0).values) / 2.0
        self._vertex_joint = torch.from_numpy(self.body.vertex_joint)
        self._vertex_local = torch.from_numpy(self.body.rest_vertices) - skeleton.rest_joints()[self._vertex_joint]
        self._vertex_blocks = [(j, self._vertex_local[self._vertex_joint == j].T.float().contiguous())
                               for j in range(24) if (self._vertex_joint == j).any()]      # (3, V_j) each
        self.solids = Solids()
        self._profile_flat = self.solids.profile[:, 1].contiguous()                  # (P, rings)
        rgb = self.solids.rgb.clone()
        if tint_left:
            rgb[self.solids.left] = torch.tensor(LEFT_TINT_RGB, dtype=torch.float32) / 255.0
        self._rgb = rgb
        self._rgb_gamma = rgb.clamp(min=1e-8).pow(1 / 2.2).T.contiguous()           # (3, P), for _shade_parts
        # A view of the background alone, uint8, from which the fast mode's images start.
        self._background_view = (self.background * 255).round().to(torch.uint8).repeat(self.image_size ** 2)
        offs = torch.tensor(SAMPLES_4X if samples == 4 else ((0.5, 0.5),), dtype=torch.float32)
        self._sample_offsets = offs                                                             # (R, 2)

    # -- geometry shared by both modes -----------------------------------------------------------------
    def _setup(self, P, T, differentiable: bool):
        """Posed solids and cameras for a chunk of poses: canonical ray origins ``o (N, K, P, 3)``, the
        camera-to-canonical maps ``B (N, K, P, 3, 3)``, world-to-canonical ``Q (N, P, 3, 3)`` and, for
        culling, the pieces' projected boxes ``box (N, K, Q, 4)`` (x0, y0, x1, y1 in pixels) for the
        differentiable mode, or else the solids' projected end spheres ``discs (N, K, P, 2, 3)`` (x, y and
        a bounding radius in pixels)."""
        sol, dev = self.solids, P.device

        def f(x):
            return x.to(device=dev, dtype=P.dtype)

        joints, G = skeleton.forward_kinematics(P, T, return_transforms=True)   # (N, 24, 3), (N, 24, 3, 3)
        # The mesh's vertices (what pyrender frames), posed as Mannequin.forward does, joint by joint.
        verts = torch.cat([G[:, j] @ f(local) + joints[:, j, :, None] for j, local in self._vertex_blocks], 2)
        if self.center:                                                              # verts: (N, 3, V)
            centre = (verts.amin(2) + verts.amax(2)) / 2.0
        else:
            centre = f(self._rest_centre).expand(len(P), 3)
        R, dirs, tan = f(self._R), f(self._dirs), self._tan
        # The camera distance that keeps every vertex in every view's frame: the most, over the vertices,
        # of max(|x|, |y|) / (margin tan) + z in camera coordinates, i.e. of 4 linear functionals per view.
        F = f(self._reach)                                                             # (4 K, 3)
        d = ((F @ verts).amax(2) - centre @ F.T).amax(1).clamp(min=self.distance)      # (N,)
        eye = d[:, None, None] * dirs                                                  # (N, K, 3)
        j = sol.joint.to(dev)
        Gp = G[:, j]                                                                   # (N, P, 3, 3)
        origin = torch.einsum("npij,pj->npi", Gp, f(sol.offset)) + joints[:, j] - centre[:, None]
        Q = f(sol.M_inv) @ Gp.transpose(-1, -2)                                        # world -> canonical
        o = torch.einsum("npij,nkpj->nkpi", Q, eye[:, :, None] - origin[:, None])      # (N, K, P, 3)
        B = torch.einsum("npij,kjl->nkpil", Q, R)                                      # camera -> canonical
        # The mesh's cross-sections are regular polygons inscribed in the solids' circles: seen from the
        # camera, a limb is as wide as its polygon across the line of sight, cos(angle to the nearest
        # vertex) times the circle's width. The solids take that radius, per pose and view.
        n_sides = f(sol.sections)
        look = torch.atan2(-o[..., 1], -o[..., 0]) + math.pi / 2                         # (N, K, P)
        period = 2 * math.pi / n_sides.clamp(min=1)
        m = torch.remainder(look, period)
        fit = torch.where(n_sides > 0, torch.cos(torch.minimum(m, period - m)), 1.0)
        # For culling, spheres through the pinhole: each piece's (see Solids) two end spheres, bounded by
        # its box, or each solid's.
        geo = dict(o=o, B=B, Q=Q, fit=fit)
        with torch.no_grad():
            GM = Gp @ f(sol.M)
            fpx = self.image_size / (2 * tan)

            def discs_of(centres, rad):  # (N, X, 2, 3) world centres, (X, 2) radii -> (N, K, X, 2, 3)
                ce = torch.einsum("nkxei,kij->nkxej", centres[:, None] - eye[:, :, None, None], R)
                depth = (-ce[..., 2]).clamp(min=1e-3)
                return torch.stack([fpx * ce[..., 0] / depth + self.image_size / 2,
                                    self.image_size / 2 - fpx * ce[..., 1] / depth,
                                    fpx * rad / (depth - rad).clamp(min=1e-3)], -1)

            if differentiable:
                q = sol.piece_solid.to(dev)
                axis = torch.nn.functional.pad((f(sol.L)[q, None] * f(sol.piece_span))[..., None], (2, 0))
                px, py, pr = discs_of(origin[:, q, None] + torch.einsum("nqij,qej->nqei", GM[:, q], axis),
                                      f(sol.piece_bound)[:, None].expand(-1, 2)).unbind(-1)
                geo["box"] = torch.stack([(px - pr).amin(-1), (py - pr).amin(-1), (px + pr).amax(-1),
                                          (py + pr).amax(-1)], -1)
            else:
                geo["discs"] = discs_of(origin[:, :, None] + torch.einsum("npij,pej->npei", GM, f(sol.end_axis)),
                                        f(sol.end_bound))
        return geo

    def _pairs(self, geo, margin: float = 0.25):
        """Every (pose, view, solid, pixel) whose pixel meets the solid's projected box (the union of its
        pieces' boxes), for the differentiable mode, flattened: ``inst (T,)`` the index into ``(N, K, P)``,
        ``x, y (T,)`` the pixel."""
        S, box = self.image_size, geo["box"]
        q = self.solids.piece_solid.to(box.device)
        n, k = box.shape[:2]
        whole = torch.empty(n, k, self.solids.num, 4, dtype=box.dtype, device=box.device)
        whole[..., :2] = box[..., :2].new_full((n, k, self.solids.num, 2), torch.inf).scatter_reduce(
            2, q[:, None].expand(len(q), 2).expand(n, k, -1, -1), box[..., :2], "amin")
        whole[..., 2:] = box[..., 2:].new_full((n, k, self.solids.num, 2), -torch.inf).scatter_reduce(
            2, q[:, None].expand(len(q), 2).expand(n, k, -1, -1), box[..., 2:], "amax")
        box = whole
        lo = (box[..., :2] - margin).floor().clamp(0, S - 1)
        hi = (box[..., 2:] + margin).floor().clamp(0, S - 1)
        wh = (hi - lo + 1).long().reshape(-1, 2)
        counts = wh[:, 0] * wh[:, 1]
        inst = torch.repeat_interleave(torch.arange(len(counts), device=box.device), counts)
        local = torch.arange(len(inst), device=box.device) - (counts.cumsum(0) - counts)[inst]
        w = wh[inst, 0]
        row = local // w
        lo = lo.reshape(-1, 2).long()[inst]
        return inst, lo[:, 0] + local - row * w, lo[:, 1] + row

    def _ray_dirs(self, geo, inst, x, y, offsets):
        """Canonical directions ``3 x (T, R)`` of the rays through pixels ``(x, y)`` at sample
        ``offsets (R, 2)``: camera direction ``(X tan', Y tan', -1)`` mapped by the pair's ``B``."""
        step, tan = 2 * self._tan / self.image_size, self._tan
        B = geo["B"].reshape(-1, 3, 3)[inst].transpose(0, 1)                       # (3, T, 3)
        corner = torch.stack([x * step - tan, tan - y * step, -torch.ones_like(x, dtype=B.dtype)], -1).to(B)
        base = torch.einsum("itj,tj->it", B, corner).reshape(-1, 1)                  # (3 T, 1)
        within = (offsets * torch.tensor([step, -step]).to(offsets)).T.to(B)         # (2, R)
        d = torch.addmm(base, B[..., :2].reshape(-1, 2), within)                     # one product for all rays
        return list(d.reshape(3, len(inst), -1))

    # -- the fast mode ---------------------------------------------------------------------------------
    def _table(self, geo):
        """Per (pose, view, solid) rows ``(26, N K P)`` for the fast mode: the radius' slope ``k`` (0), the
        canonical direction through pixel (0, 0)'s centre (1-3) and its steps per pixel in x and y (4-6,
        7-9), so that the ray through pixel ``(x, y)`` is ``d0 + x dX + y dY``, the canonical ray origin
        (10-12), the radius ``ra`` (fitted, 13) and ``L`` (14): all that the coverage needs (its first
        ``_COVER_ROWS``); then ``rb`` and ``sin`` (fitted, 15-16) and the camera -> canonical map ``B``
        (17-25, row-major), which the shading needs with 10-14 (``_SHADE_ROW`` on)."""
        sol, B, o, fit = self.solids, geo["B"], geo["o"], geo["fit"]
        step, tan = 2 * self._tan / self.image_size, self._tan
        c = torch.tensor([0.5 * step - tan, tan - 0.5 * step, -1.0]).to(B)
        d0 = B @ c
        ra, rb, L, sn = (v.to(B) for v in (sol.r0, sol.r1, sol.L, sol.sin))
        ra, rb, sn = ra * fit, rb * fit, sn * fit
        k = (rb - ra) / L.clamp(min=1e-9)
        rows = torch.cat([k[..., None], d0, B[..., 0] * step, B[..., 1] * -step, o,
                          torch.stack([ra, L.expand_as(ra), rb, sn], -1), B.flatten(-2)], -1)
        return rows.reshape(-1, 26).T.contiguous()

    def _fast_runs(self, disc, tab, a):
        """The runs of candidate pixels of the fast mode, one per (pose, view, solid, image row), for the
        poses from ``a`` on whose solids' discs are ``disc (N, K, P, 2, 3)`` (``_setup``): the pixels whose
        centre lies within reach (``_FAST_REACH`` px) of the hull of the solid's projected end spheres'
        discs (which bounds the solid's projection). That region is convex, so it is one run of pixels on
        each row: found row by row in closed form, never pixel by pixel. Returns, per run, ``cover``
        (``tab``'s first ``_COVER_ROWS`` rows of the run's solid, with the direction through the row's
        pixel x = 0 in 1-3), the first pixel ``x0`` (float), the length ``W``, ``base`` (the first pixel's
        index into these poses' ``(N, K, S, S)``), the solid ``p`` (int32), ``inst`` (the pose, view and
        solid, into all poses' ``(N, K, P)``), ``y`` (float) and ``ky``, the index of the row's pixel x = 0
        into ``(K, S, S)`` (float)."""
        S, dev = self.image_size, tab.device
        N, K, Pn = disc.shape[:3]
        ax, ay, ra, bx, by, rb = disc.reshape(-1, 6).T
        ra, rb = ra + _FAST_REACH, rb + _FAST_REACH
        y0 = torch.minimum(ay - ra, by - rb).sub_(0.5).ceil_().clamp_(0, S)
        y1 = torch.maximum(ay + ra, by + rb).sub_(0.5).floor_().clamp_(-1, S - 1)
        H = (y1 - y0 + 1).clamp_(min=0).long()
        inst = torch.repeat_interleave(H)                                           # one entry per row
        yc = (y0 - (H.cumsum(0) - H).to(y0) + 0.5).index_select(0, inst)
        yc += torch.arange(len(inst), device=dev).to(yc)
        ax, ay, bx, by, ra, rb = torch.stack([ax, ay, bx, by, ra, rb]).index_select(1, inst)
        ex, ey = bx - ax, by - ay
        ee = (ex * ex + ey * ey).clamp_(min=1e-12)
        il = ee.rsqrt()
        ux, uy = ex * il, ey * il                                                   # the unit axis u
        big = 1e6

        def run(a, b, lo, hi):  # the x with lo <= a x + b <= hi (torch.where is slow on CPU: arithmetic)
            a = torch.copysign(a.abs().clamp_(min=1e-9), a)
            u, v = (lo - b) / a, (hi - b) / a
            return torch.minimum(u, v), torch.maximum(u, v)

        dy = yc - ay
        # The hull: its two discs' runs and the run of the quadrilateral between their outer tangents; a
        # run that is empty is turned inside out by ``big`` so that it drops out of the hull.
        hA = ra * ra - dy * dy
        hB = rb * rb - (yc - by) ** 2
        sA = hA.clamp(min=_TINY).sqrt_() - (-hA).clamp_(min=0) * big
        sB = hB.clamp(min=_TINY).sqrt_() - (-hB).clamp_(min=0) * big
        lo, hi = torch.minimum(ax - sA, bx - sB), torch.maximum(ax + sA, bx + sB)
        # The tangents touch the discs where their outward normal is m = sin u +- cos n (n = u turned a
        # quarter), sin = (ra - rb) / |e|; the quadrilateral: ra sin <= w.u <= |e| + rb sin and w.m <= ra
        # for both m, with w = c - A and c = (x, yc), so that w.u = x ux + wu and w.n = -x uy + wn.
        sn = ((ra - rb) * il).clamp_(-1.0, 1.0)
        cs = (1.0 - sn * sn).clamp_(min=_TINY).sqrt_()
        wu, wn = dy * uy - ax * ux, ax * uy + dy * ux
        lb, hb = run(ux, wu, ra * sn, ee * il + rb * sn)
        for side in (cs, -cs):
            l2, h2 = run(sn * ux - side * uy, sn * wu + side * wn, -big, ra)
            lb, hb = torch.maximum(lb, l2), torch.minimum(hb, h2)
        # A segment seen (nearly) end-on, and an ellipsoid's, has no quadrilateral: its inequalities
        # degenerate to the whole line (and the discs cover it to within ~1e-3 px).
        empty = (lb - hb).clamp_(min=0).add_((0.05 ** 2 - ee).clamp_(min=0).mul_(1e4)).mul_(big)
        lo, hi = torch.minimum(lo, lb + empty), torch.maximum(hi, hb - empty)
        x0 = (lo - 0.5).ceil_().clamp_(0, S)
        x1 = (hi - 0.5).floor_().clamp_(-1, S - 1)
        W = (x1 - x0 + 1).clamp_(min=0).long()
        keep = W.nonzero().squeeze(1)                                              # rows with pixels
        inst, W = inst.index_select(0, keep), W.index_select(0, keep)
        x0, y = torch.stack([x0, yc]).index_select(1, keep).sub_(torch.tensor([[0.0], [0.5]], device=dev))
        nk = inst // Pn
        p = (inst - nk * Pn).int()
        inst += a * K * Pn
        cover = tab[:_COVER_ROWS].index_select(1, inst)
        cover[1:4] += y * cover[7:10]                                               # d at (0, y)
        base = nk * (S * S) + (y * S + x0).long()
        ky = (nk % K).to(y).mul_(S * S).add_(y * S)
        return cover, x0, W, base, p, inst, y, ky

    def _fast(self, geo, out):
        """Images of the fast mode, written into ``out (N, K, S, S, 3)`` uint8: the table of all the poses,
        then ``_fast_runs`` and ``_fast_cover`` for ``chunk`` poses at a time (so that their tensors stay
        in the cache)."""
        tab = self._table(geo)
        for a in range(0, len(out), self.chunk):
            b = min(a + self.chunk, len(out))
            self._fast_cover(tab, self._fast_runs(geo["discs"][a:b], tab, a), out[a:b])

    def _fast_cover(self, tab, runs, out):
        """Images ``out (N, K, S, S, 3)`` of some poses from their ``runs`` (``_fast_runs``).
        Each (pixel, solid) pair is judged from its pixel-centre ray: the signed distance from the ray's
        line to the solid, as the spheres along its axis see it, ``min_z |line - (0, 0, z)| - r(z)`` over
        ``z`` in ``[0, L]``, in closed form (the squared distance to the axis point is ``D^2 + A (z - z*)^2``,
        and the minimand is convex in z), and its gradient across the pixel (exact to first order: the
        distance's derivative along the unit vector from the solid's nearest axis point to the ray), give
        the distance at each of the R samples, so that a sample is covered where that is <= 0; its depth
        is where the ray enters the sphere around that axis point (exact for a limb seen side-on, and only
        used to order solids). The multisample z-buffer is a ``scatter_reduce("amin")`` of one int32 key
        per sample: the depth in 2^-20 m above the solid's index, with bit 30 set where the sample is not
        covered. ``_fast_resolve`` then shades each pair that won a sample once, at the pixel centre."""
        S, K, N = self.image_size, len(self.azimuths), len(out)
        cover, x0, W, base, p = runs[:5]
        start = W.cumsum(0) - W
        row = torch.repeat_interleave(W)                                            # each pair's run
        local = torch.arange(len(row), device=row.device)
        x = (x0 - start.to(x0)).index_select(0, row).add_(local.to(x0))
        pix = (base - start).index_select(0, row).add_(local)
        k, dx, dy, dz, Xx, Xy, Xz, Yx, Yy, Yz, ox, oy, oz, ra, L = cover.index_select(1, row)
        k2 = k * k
        dx.addcmul_(x, Xx)
        dy.addcmul_(x, Xy)
        dz.addcmul_(x, Xz)
        od_xy = (ox * dx).addcmul_(oy, dy)
        dxy2 = (dx * dx).addcmul_(dy, dy)
        inv = torch.addcmul(dxy2, dz, dz).reciprocal_()                       # 1 / |d|^2
        A = (dxy2 * inv).clamp_(min=1e-12)                                    # sin^2 (line, axis)
        odi = od_xy / dxy2.clamp_(min=1e-12)
        D2 = (ox * ox).addcmul_(oy, oy).sub_(od_xy * odi).clamp_(min=_TINY)  # line to axis, squared
        zs = torch.addcmul(oz, dz, odi, value=-1.0)                           # the axis' point nearest the line
        z = (D2 / (A * (A - k2)).clamp_(min=1e-12)).sqrt_().mul_(k).add_(zs).clamp_(min=0.0)
        z = torch.minimum(z, L)
        e = z - zs
        dist2 = e.mul_(e).mul_(A).add_(D2)
        dist = dist2.sqrt()
        r = k.mul_(z).add_(ra)
        ts = ((oz - z) * dz).add_(od_xy).mul_(inv).neg_()                     # the line's point nearest c(z)
        wx, wy, wz = ox.addcmul_(ts, dx), oy.addcmul_(ts, dy), oz.addcmul_(ts, dz).sub_(z)
        g = ts / dist.clamp(min=1e-12)
        grad = torch.empty(2, len(g), dtype=g.dtype, device=g.device)
        torch.mul(wx, Xx, out=grad[0]).addcmul_(wy, Xy).addcmul_(wz, Xz)
        torch.mul(wx, Yx, out=grad[1]).addcmul_(wy, Yy).addcmul_(wz, Yz)
        grad *= g
        depth = ts - (r * r - dist2).mul_(inv).clamp_(min=_TINY).sqrt_()
        gap = dist.sub_(r)
        p = p.index_select(0, row)
        key = (depth.clamp_(0.0, 31.0).mul_(2.0 ** 20).int() << _SOLID_BITS) | p
        offs = (self._sample_offsets.to(gap) - 0.5)                           # (R, 2) from the centre
        Rn = len(offs)
        sd = torch.addmm(gap[None].expand(Rn, -1), offs, grad)               # (R, T)
        miss = (sd.view(torch.int32) >> 31).bitwise_not_().bitwise_and_(_FAST_MISS)  # sd >= 0: not covered
        miss.bitwise_or_(key)
        keys = torch.full((Rn, N * K * S * S), _FAST_EMPTY, dtype=torch.int32, device=gap.device)
        for i in range(Rn):
            keys[i].scatter_reduce_(0, pix, miss[i], "amin")
        self._fast_resolve(keys, tab, runs, row, x, p, pix, key, out)

    def _fast_resolve(self, keys, tab, runs, row, x, p, pix, key, out):
        """The multisample resolve of the z-buffer ``keys (R, N K S S)`` of the pairs (``_fast_cover``):
        each sample's colour is its winning pair's shading at the pixel centre (OpenGL shades a triangle
        once per pixel, at the centre, for all the samples it covers), the background's where no solid
        covers it; a pixel is the mean of its samples. So each pair that won any sample is shaded once, and
        weighted by how many it won; the pairs of a pixel are summed in the slot of one of them, which
        each of them then writes to the image."""
        S, K, Rn = self.image_size, len(self.azimuths), keys.shape[0]
        won = torch.full_like(key, Rn)                                            # samples each pair won
        for i in range(Rn):                                                       # (comparisons are slow)
            won -= keys[i].index_select(0, pix).bitwise_xor_(key).clamp_(max=1)
        w = won.nonzero().squeeze(1)
        pix, won, key, x = pix.index_select(0, w), won.index_select(0, w), key.index_select(0, w), x.index_select(0, w)
        p = p.index_select(0, w)
        row = row.index_select(0, w)
        inst, y, ky = (v.index_select(0, row) for v in runs[5:])
        colour = self._fast_colour(tab[_SHADE_ROW:].index_select(1, inst), x, y, p, ky.add_(x).long(), key)
        ids = torch.arange(len(w), dtype=torch.int32, device=pix.device)
        slot = keys[0].index_copy_(0, pix, ids).index_select(0, pix).long()        # one winner per pixel
        bg = self.background.to(colour)[:, None]
        acc = torch.zeros_like(colour).index_add_(1, slot, colour.sub_(bg).mul_(won * (255 / Rn)))
        img = out.view(-1, S * S * 3)
        img.copy_(self._background_view.to(img.device).expand_as(img))
        rgb, at = acc.index_select(1, slot).add_(bg * 255).round_().to(torch.uint8), pix * 3
        for c in range(3):
            img.view(-1).index_copy_(0, at + c, rgb[c])

    def _fast_colour(self, rows, x, y, p, kv, key):
        """Shading at the centres of pixels ``(x, y)`` (float) of solids ``p``, ``kv`` the view and pixel
        (into ``(K, S, S)``) and ``rows`` the solids' columns of ``_table`` from ``_SHADE_ROW`` on, whose
        fast z-buffer key is ``key``: where the centre ray enters the solid (exactly, ``_cone_entry``), or,
        where that ray misses it (a sample on the silhouette did not), at the key's depth, just off its
        outline."""
        t_key = (key >> _SOLID_BITS).float() * 2.0 ** -20
        ox, oy, oz, ra, L, rb, sn, b00, b01, b02, b10, b11, b12, b20, b21, b22 = rows
        step, tan = 2 * self._tan / self.image_size, self._tan
        cx, cy = x.mul(step).add_(0.5 * step - tan), y.mul(-step).add_(tan - 0.5 * step)  # camera ray (cx, cy, -1)
        d = [(b00 * cx).addcmul_(b01, cy).sub_(b02), (b10 * cx).addcmul_(b11, cy).sub_(b12),
             (b20 * cx).addcmul_(b21, cy).sub_(b22)]
        o = [ox, oy, oz]
        dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        t = torch.minimum(_cone_entry_fast(o, d, dd, ra, rb, L, sn), t_key)   # t_key: a miss (or deeper)
        u = [oc.addcmul_(t, dc) for oc, dc in zip(o, d)]                          # canonical, on the surface
        # The normal: the mesh's interpolated vertex normal (an ellipsoid's exact one), canonical.
        nx, ny, nz = _mesh_normal_parts(u, L, self._profile_flat.to(ox), p)
        # In the camera's frame (left unnormalised): normals map from canonical to camera by B^T.
        n = [(b00 * nx).addcmul_(b10, ny).addcmul_(b20, nz), (b01 * nx).addcmul_(b11, ny).addcmul_(b21, nz),
             (b02 * nx).addcmul_(b12, ny).addcmul_(b22, nz)]
        return _shade_parts(*n, self._view_light.to(ox).index_select(1, kv), self._rgb_gamma.to(ox).index_select(1, p))

    def _surface_colour(self, geo, u, n_, k_, p, dcam):
        """Colour of canonical points ``u (M, 3)`` on (or next to) solids ``p`` seen along camera rays
        ``dcam (M, 3)`` of view ``k_`` in pose ``n_``."""
        sol = self.solids
        prm = [x.to(u)[p] for x in (sol.r0, sol.r1, sol.L, sol.sin)]
        nc = torch.where(sol.smooth.to(u.device)[p, None], _cone_normal(u, *prm),
                         _mesh_normal(u, prm[2], sol.profile.to(u), p))
        nw = (geo["Q"][n_, p].transpose(-1, -2) @ nc[..., None]).squeeze(-1)
        v = -(self._R.to(u)[k_] @ dcam[..., None]).squeeze(-1)
        F = torch.nn.functional
        return self._shade(F.normalize(nw, dim=-1), F.normalize(v, dim=-1), k_, self._rgb.to(u)[p])

    def _shade(self, n, v, k, rgb, light=None):
        """pyrender's ``mesh.frag`` for its white metallic-roughness material lit by one directional light,
        times the vertex colour, then gamma 2.2: unit normals ``n (M, 3)``, unit directions to the camera
        ``v (M, 3)``, views ``k (M,)``, colours ``rgb (M, 3)`` -> ``(M, 3)`` in [0, 1]. ``light (K, 3)``:
        the direction to the light in the frame of ``n`` and ``v`` (default: world)."""
        l = (self._light.to(n) if light is None else light)[k]
        hvec = torch.nn.functional.normalize(l + v, dim=-1)
        nl = (n * l).sum(-1).clamp(0.001, 1.0)
        nv = (n * v).sum(-1).abs().clamp(0.001, 1.0)
        nh = (n * hvec).sum(-1).clamp(0.0, 1.0)
        F = _fresnel((v * hvec).sum(-1))
        kk = (ROUGHNESS + 1) ** 2 / 8
        G = nv / (nv * (1 - kk) + kk) * nl / (nl * (1 - kk) + kk)
        a2 = ROUGHNESS ** 4
        D = a2 / (math.pi * (nh * nh * (a2 - 1) + 1) ** 2)
        light = LIGHT_INTENSITY * nl * ((1 - F) * 0.96 / math.pi + F * G * D / (4 * nl * nv + 0.001)) + AMBIENT
        return (rgb * light[:, None]).clamp(min=1e-8).pow(1 / 2.2).clamp(max=1.0)

    # -- the differentiable mode ---------------------------------------------------------------------
    def _soft(self, geo, N):
        """Soft images ``(N, K, S, S, 3)`` (see the module docstring), one ray per pixel centre: the soft
        edge itself stands in for multisampling (4 soft rays blur more and match pyrender less)."""
        S, K, sol = self.image_size, len(self.azimuths), self.solids
        o_all = geo["o"]
        Pn = sol.num
        inst, x, y = self._pairs(geo, margin=6 * self.sigma + 0.5)
        p = inst % Pn
        offs = torch.full((1, 2), 0.5, dtype=o_all.dtype, device=o_all.device)
        Rn = len(offs)
        d = self._ray_dirs(geo, inst, x, y, offs)                                  # 3 x (T, R)
        o = list(o_all.reshape(-1, 3)[inst].T[..., None])
        dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        fit = geo["fit"].reshape(-1)[inst]
        prm = [(v.to(o_all)[p] * w)[:, None] for v, w in zip((sol.r0, sol.r1, sol.L, sol.sin), (fit, fit, 1.0, fit))]
        # Depth: where the ray enters the sphere of the solid around its closest axis point. Exact for a
        # capsule seen side-on, close otherwise, and unlike the exact entry it runs on continuously past
        # the silhouette (to the closest approach), so that the image is smooth in the pose.
        t_near, r, inside = _closest_to_axis(o, d, dd, *prm[:3])
        t = t_near - (inside * (2 * r - inside)).clamp(min=1e-12).sqrt() / dd.sqrt()  # (T, R)
        # Signed distance in pixels: canonical units -> metres -> pixels at the ray's depth.
        px = inside * sol.scale.to(o_all)[p, None] * S / (2 * self._tan * t.clamp(min=1e-3))
        # Coverage falls to exactly 0 at 5 sigma outside (continuously), well inside the pairs' boxes
        # (6 sigma + half a pixel): which pairs are cast then never shows in the image or its gradient.
        floor = 1 / (1 + math.exp(5.0))
        alpha = ((torch.sigmoid(px / self.sigma) - floor) / (1 - floor)).clamp(0, 1 - 1e-6)
        step, tan = 2 * self._tan / S, self._tan
        dcam = torch.stack([(x[:, None] + offs[:, 0]) * step - tan, tan - (y[:, None] + offs[:, 1]) * step,
                            -torch.ones_like(t)], -1)                              # (T, R, 3)
        u = torch.stack(o, -1) + t[..., None] * torch.stack(d, -1)
        rep = (inst // (K * Pn), (inst // Pn) % K, p)
        colour = self._surface_colour(geo, u.reshape(-1, 3), *(i.repeat_interleave(Rn) for i in rep),
                                      dcam.reshape(-1, 3))
        ray = ((inst // Pn) * (S * S) + y * S + x)[:, None] * Rn + torch.arange(Rn, device=inst.device)
        ray, t, alpha = ray.reshape(-1), t.reshape(-1), alpha.reshape(-1)
        n_ray = N * K * S * S * Rn
        # Soft z-buffer: weights exp(-depth / gamma) relative to the nearest solid on the ray.
        near = torch.full((n_ray,), torch.inf, dtype=t.dtype, device=t.device)
        near = near.scatter_reduce(0, ray, torch.where(alpha > 0, t, torch.inf).detach(), "amin")
        near = torch.where(torch.isfinite(near), near, 0.0)
        w = alpha * torch.exp((-(t - near[ray]) / self.gamma).clamp(max=0.0))  # <= 0 where alpha > 0
        wsum = torch.zeros(n_ray, dtype=t.dtype, device=t.device).index_add(0, ray, w)
        body = torch.zeros(n_ray, 3, dtype=t.dtype, device=t.device).index_add(0, ray, w[:, None] * colour)
        body = body / wsum.clamp(min=1e-12)[:, None]
        empty = torch.zeros(n_ray, dtype=t.dtype, device=t.device).index_add(0, ray, torch.log1p(-alpha))
        cover = (1 - empty.exp())[:, None]
        img = cover * body + (1 - cover) * self.background.to(t)
        return img.reshape(N, K, S, S, Rn, 3).mean(4)

    def render(self, poses, trans=None, differentiable: bool = False):
        """Five views of each pose: ``(N, 24, 3)`` or ``(24, 3)`` axis-angle tensor (or ``(N, 24, 3, 3)``
        rotation matrices, which optimisers in 6D can pass without a conversion) -> uint8
        ``(N, 5, S, S, 3)`` (``(5, S, S, 3)`` for one pose) on the poses' device; ``differentiable=True``:
        float images in [0, 1] with gradients w.r.t. ``poses``."""
        P, T, single = _check(poses, trans)
        with torch.set_grad_enabled(differentiable and torch.is_grad_enabled()):
            S, K = self.image_size, len(self.azimuths)
            img = [] if differentiable else torch.empty(len(P), K, S, S, 3, dtype=torch.uint8, device=P.device)
            step = self.chunk if differentiable else max(self.chunk, _FAST_BATCH)
            for a in range(0, len(P), step):
                p, t = P[a:a + step], None if T is None else T[a:a + step]
                geo = self._setup(p, t, differentiable)
                if differentiable:
                    img.append(self._soft(geo, len(p)))
                else:
                    self._fast(geo, img[a:a + step])
            if differentiable:
                img = torch.cat(img)
        return img[0] if single else img

    __call__ = render


def _check(poses, trans):
    if isinstance(poses, np.ndarray):
        poses = torch.from_numpy(poses)
    if not isinstance(poses, torch.Tensor):
        raise OohmgError(f"poses must be a torch tensor or numpy array, got {type(poses).__name__}")
    single = poses.shape[-2:] == (24, 3) and poses.dim() == 2 or poses.shape[-3:] == (24, 3, 3) and poses.dim() == 3
    P = poses[None] if single else poses
    if not (P.dim() == 3 and P.shape[1:] == (24, 3) or P.dim() == 4 and P.shape[1:] == (24, 3, 3)) or len(P) == 0:
        raise OohmgError(f"poses must have shape (N, 24, 3) axis-angle or (N, 24, 3, 3) rotation matrices with "
                         f"N >= 1 (or one pose without N), got {tuple(poses.shape)}")
    if not P.is_floating_point():
        P = P.float()
    if not torch.isfinite(P).all():
        raise OohmgError("poses contain NaN or infinite values")
    T = None
    if trans is not None:
        T = torch.as_tensor(trans, dtype=P.dtype, device=P.device)
        if T.shape == (3,):
            T = T.expand(len(P), 3)
        if T.shape != (len(P), 3) or not torch.isfinite(T).all():
            raise OohmgError(f"trans must be finite, (N, 3) or (3,) for N={len(P)} poses, got {tuple(T.shape)}")
    return P, T, single
