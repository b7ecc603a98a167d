"""The original pipeline's 5-camera rig in plain torch: the mannequin ray-cast analytically, batched.

The pyrender backend (``render.py``) rasterises the mannequin's triangle mesh one pose at a time through
OpenGL; at 64 px that is ~50 poses/s on a CPU core and it is what kept the kit's datasets small (issue 9).
The mannequin is made of 25 simple solids (``body._mannequin_parts``): tapered capsules, some flattened,
and two ellipsoids. Each is an affine image of a *round cone* (two spheres, radii ``r0`` and ``r1``,
``L`` apart, and the cone tangent to both; an ellipsoid is one with ``L = 0``), and a ray meets a round
cone in closed form. So this backend renders N poses x 5 views in one call, on whatever device the poses
are on:

1. pose the solids (``skeleton.forward_kinematics``) and frame each pose exactly as ``render.Renderer``
   does (bounding-box centre on the look-at point, the camera pulled back only when a pose would leave
   the frame);
2. for each solid, cast rays only through the pixels of its projected bounding box (a window of a fixed
   size per solid, the largest the batch needs), 4 rays per pixel at the positions of OpenGL's 4x
   multisampling, which pyrender uses;
3. z-buffer: ``scatter_reduce("amin")`` of one int64 key per ray, the depth's float bits above the solid's
   index, so that the nearest solid wins and tells which one it was;
4. shade only the rays that hit, with pyrender's own shading (the metallic-roughness BRDF of its
   ``mesh.frag`` with the same light, ambient term, vertex colour and gamma), and average the 4 rays of
   each pixel, as OpenGL resolves a multisampled image.

Differences from pyrender that remain: the solids are the smooth shapes the mesh approximates (the mesh's
10-sided cross-sections are up to 5 % thinner), and the pixel's 4 rays are each shaded (OpenGL shades
once per pixel). ``tests/test_render_torch.py`` measures the agreement: silhouette IoU and the teacher's
features on varied poses.

``differentiable=True`` renders soft images (float, with gradients w.r.t. the pose, also at the
silhouette): every solid covers a ray with ``sigmoid(signed distance / sigma)`` (distance from the ray to
the solid's surface, in pixels), the covering solids are blended by a soft z-buffer (SoftRas, Liu et al.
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
_MISS = torch.iinfo(torch.int64).max
_PRIM_BITS = 5  # solid index in the low bits of a z-buffer key (32 solids at most)


# ---------------------------------------------------------------------------------------------------
# The mannequin's solids
# ---------------------------------------------------------------------------------------------------

def _record_solids(J: np.ndarray) -> list[tuple[int, str, tuple, dict, tuple]]:
    """``(joint, kind, args, kwargs, rgb)`` of every part of the mannequin: ``body._mannequin_parts`` run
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
    return [(j, *made[id(mesh)], rgb) for j, mesh, rgb in parts]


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
        if P >= 2 ** _PRIM_BITS:
            raise OohmgError(f"the torch renderer handles at most {2 ** _PRIM_BITS - 1} solids, got {P}")
        M, off, r0, r1, L = np.zeros((P, 3, 3)), np.zeros((P, 3)), np.zeros(P), np.zeros(P), np.zeros(P)
        for p, (j, kind, args, kw, _) in enumerate(rows):
            if kind == "limb":
                a = dict(zip(("p0", "p1", "r0", "r1", "side", "squash"), args), **kw)
                p0, p1 = np.asarray(a["p0"], float), np.asarray(a["p1"], float)
                frame = body_module._frame(p1 - p0, np.asarray(a.get("side", (0.0, 0.0, 1.0)), float))
                M[p] = frame @ np.diag([1.0, a.get("squash", 1.0), 1.0])
                # The mesh's cross-section is a regular polygon inscribed in the circle; a solid of the
                # polygon's mean width (perimeter / pi) casts the same silhouette on average.
                n = a.get("sections", _LIMB_SECTIONS)
                thin = n * math.sin(math.pi / n) / math.pi
                off[p], L[p] = p0 - J[j], np.linalg.norm(p1 - p0)
                r0[p], r1[p] = thin * a["r0"], thin * a["r1"]
            else:
                a = dict(zip(("centre", "radii"), args), **kw)
                M[p] = np.diag(np.asarray(a["radii"], float))
                off[p], r0[p], r1[p] = np.asarray(a["centre"], float) - J[j], 1.0, 1.0
        self.joint = torch.tensor([r[0] for r in rows])
        self.M = torch.from_numpy(M).float()
        self.M_inv = torch.from_numpy(np.linalg.inv(M)).float()
        self.offset = torch.from_numpy(off).float()
        self.r0, self.r1, self.L = (torch.from_numpy(x).float() for x in (r0, r1, L))
        # Tangent cone of the two spheres: sin of its half-angle (0 for straight capsules and ellipsoids).
        self.sin = torch.from_numpy(np.where(L > 0, (r0 - r1) / np.maximum(L, 1e-9), 0.0)).float()
        self.rgb = torch.tensor([r[-1] for r in rows], dtype=torch.float32) / 255.0
        self.left = torch.tensor([is_left_joint(r[0]) and r[-1] == body_module.SKIN_RGB for r in rows])
        # Radius of a bounding sphere around each end, in metres (canonical radius x the largest stretch).
        stretch = np.linalg.svd(M, compute_uv=False).max(1)
        self.scale = torch.from_numpy(stretch).float()  # metres per canonical unit, for soft edges
        self.num = P
        # For culling only, long solids are cut into pieces about as long as they are thick, each bounded
        # by the spheres at its two ends: diagonal limbs then cover far fewer pixels than their one box.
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

def _sphere_entry(od, oo_r2, dd):
    """Entry parameter of rays ``o + t d`` into a sphere at the origin (``od = o.d``, ``oo_r2 = |o|^2 -
    r^2``, ``dd = |d|^2``); ``inf`` where the ray misses."""
    h = od * od - dd * oo_r2
    t = (-od - h.clamp(min=0).sqrt()) / dd
    return torch.where(h >= 0, t, torch.inf)


def _cone_entry(o, d, dd, ra, rb, L, s):
    """Entry parameter of rays into a round cone (see ``Solids``), ``inf`` on a miss.

    The surface is sphere A (centre 0, ``ra``), sphere B (centre ``(0, 0, L)``, ``rb``) and the cone tangent
    to both: points with ``rho cos(a) + z sin(a) = ra`` (``s = sin(a)``), between the tangent circles
    ``z = ra s`` and ``z = L + rb s``. The solid is convex, so its entry is the nearest of the three entries.
    """
    (ox, oy, oz), (dx, dy, dz) = o, d
    od = ox * dx + oy * dy + oz * dz
    oo = ox * ox + oy * oy + oz * oz
    t = torch.minimum(_sphere_entry(od, oo - ra * ra, dd),
                      _sphere_entry(od - L * dz, oo - 2 * L * oz + L * L - rb * rb, dd))
    c2 = 1.0 - s * s
    q = ra - s * oz
    a = c2 * (dd - dz * dz) - s * s * dz * dz
    b = c2 * (ox * dx + oy * dy) + s * dz * q
    c = c2 * (ox * ox + oy * oy) - q * q
    h = b * b - a * c
    root = h.clamp(min=0).sqrt()
    tc = (-b - root * a.sign()) / a  # the smaller root: where the ray enters the (double) cone
    z = oz + tc * dz
    ok = (h >= 0) & (z >= ra * s) & (z <= L + rb * s)
    t = torch.where(ok, torch.minimum(t, tc), t)
    return t


def _cone_normal(u, ra, rb, L, s):
    """Outward unit normal (canonical) at points ``u (..., 3)`` on a round cone's surface."""
    rho = u[..., :2].norm(dim=-1)
    c = (1.0 - s * s).clamp(min=1e-12).sqrt()
    zc = u[..., 2] - rho * s / c  # centre, on the axis, of the sphere touching the surface at u
    axis = torch.stack([torch.zeros_like(zc), torch.zeros_like(zc), zc.clamp(min=0) if L.ndim == 0 else
                        torch.minimum(zc.clamp(min=0), L)], -1)
    return torch.nn.functional.normalize(u - axis, dim=-1)


# ---------------------------------------------------------------------------------------------------
# The renderer
# ---------------------------------------------------------------------------------------------------

class TorchRenderer:
    """``render.Renderer``'s rig and look for the mannequin, in torch (see the module docstring).

    image_size, azimuths, elevation_deg, distance, frame_height, center, background: as ``Renderer``;
    tint_left: colour the body's left limbs ``render.LEFT_TINT_RGB`` (for figures; the teacher is trained
    on untinted renders); samples: rays per pixel, 4 (OpenGL's 4x multisampling, pyrender's look) or 1.
    """

    def __init__(self, image_size: int = 64, body: Body | None = None, azimuths=AZIMUTHS,
                 elevation_deg: float = ELEVATION_DEG, distance: float = CAMERA_DISTANCE,
                 frame_height: float = FRAME_HEIGHT, center: bool = True, background=BACKGROUND,
                 tint_left: bool = False, samples: int = 4, chunk: int = 32):
        if not isinstance(image_size, (int, np.integer)) or not 8 <= image_size <= 4096:
            raise OohmgError(f"image_size must be an integer in [8, 4096], got {image_size!r}")
        if samples not in (1, 4):
            raise OohmgError(f"samples must be 1 or 4 rays per pixel, got {samples!r}")
        self.body = load_body() if body is None else body
        if self.body.name != "mannequin":
            raise OohmgError(f"the torch renderer draws the mannequin's solids; body {self.body.name!r} "
                             "has a mesh only: render it with render.Renderer (pyrender)")
        self.image_size, self.samples, self.chunk = int(image_size), samples, int(chunk)
        self.azimuths = tuple(float(a) for a in azimuths)
        self.elevation_deg, self.distance, self.center = float(elevation_deg), float(distance), bool(center)
        self._tan = frame_height / 2.0 / self.distance
        self.background = torch.tensor(background, dtype=torch.float32) / 255.0
        dirs = np.stack([camera_direction(a, self.elevation_deg) for a in self.azimuths])
        self._dirs = torch.from_numpy(dirs).float()                                            # (K, 3)
        self._R = torch.from_numpy(np.stack([look_at_rotation(d) for d in dirs])).float()      # (K, 3, 3)
        self._light = torch.from_numpy(np.stack([camera_direction(a, self.elevation_deg + LIGHT_RAISE_DEG)
                                                 for a in self.azimuths])).float()             # (K, 3)
        with torch.no_grad():
            rest = self.body.forward(torch.zeros(24, 3)).vertices
        self._rest_centre = (rest.min(0).values + rest.max(0).values) / 2.0
        self.solids = Solids()
        rgb = self.solids.rgb.clone()
        if tint_left:
            rgb[self.solids.left] = torch.tensor(LEFT_TINT_RGB, dtype=torch.float32) / 255.0
        self._rgb = rgb
        offs = torch.tensor(SAMPLES_4X if samples == 4 else ((0.5, 0.5),), dtype=torch.float32)
        self._sample_offsets = offs                                                             # (R, 2)

    # -- geometry shared by both modes -----------------------------------------------------------------
    def _setup(self, P, T):
        """Posed solids and cameras. Returns a dict of ``(N, K, P, ...)`` canonical rays' pieces."""
        dev = P.device
        sol = self.solids
        joints, G = skeleton.forward_kinematics(P, T, return_transforms=True)   # (N, 24, 3), (N, 24, 3, 3)
        verts = self.body.forward(P, T).vertices                                   # (N, V, 3)
        if self.center:
            centre = (verts.amin(1) + verts.amax(1)) / 2.0
        else:
            centre = self._rest_centre.to(verts).expand(len(P), 3)
        R, dirs, tan = self._R.to(dev), self._dirs.to(dev), self._tan
        cam = torch.einsum("nvi,kij->nkvj", verts - centre[:, None], R)               # (N, K, V, 3)
        lateral = cam[..., :2].abs().amax(-1)
        d = (lateral / (_FIT_MARGIN * tan) + cam[..., 2]).amax((1, 2)).clamp(min=self.distance)  # (N,)
        eye = d[:, None, None] * dirs                                                  # (N, K, 3)
        Gp = G[:, sol.joint.to(dev)]                                                   # (N, P, 3, 3)
        origin = torch.einsum("npij,pj->npi", Gp, sol.offset.to(dev)) + joints[:, sol.joint.to(dev)] - centre[:, None]
        Q = sol.M_inv.to(dev) @ Gp.transpose(-1, -2)                                   # world -> canonical
        o = torch.einsum("npij,nkpj->nkpi", Q, eye[:, :, None] - origin[:, None])      # (N, K, P, 3)
        B = torch.einsum("npij,kjl->nkpil", Q, R)                                      # camera -> canonical
        # Projected bounding box of each culling piece (see Solids): its two end spheres, through the pinhole.
        q = sol.piece_solid.to(dev)
        axis = torch.nn.functional.pad((sol.L.to(dev)[q, None] * sol.piece_span.to(dev))[..., None], (2, 0))
        ends = origin[:, q, None] + torch.einsum("nqij,qej->nqei", (Gp @ sol.M.to(dev))[:, q], axis)
        ce = torch.einsum("nkqei,kij->nkqej", ends[:, None] - eye[:, :, None, None], R)  # (N, K, Q, 2, 3)
        depth = (-ce[..., 2]).clamp(min=1e-3)
        rad = sol.piece_bound.to(dev)[:, None]
        f = self.image_size / (2 * tan)
        px = f * ce[..., 0] / depth + self.image_size / 2
        py = self.image_size / 2 - f * ce[..., 1] / depth
        pr = f * rad / (depth - rad).clamp(min=1e-3)
        box = torch.stack([(px - pr).amin(-1), (py - pr).amin(-1), (px + pr).amax(-1), (py + pr).amax(-1)], -1)
        return dict(o=o, B=B, Q=Q, eye=eye, box=box, Gp=Gp)

    def _pairs(self, geo, margin: float = 0.25):
        """Every (pose, view, solid, pixel) whose pixel meets a projected box of the solid, flattened:
        ``inst (T,)`` the index into ``(N, K, P)``, ``x, y (T,)`` the pixel. Only these rays are cast (a
        pixel in two boxes of one solid is cast twice, which the z-buffer does not mind)."""
        S, box = self.image_size, geo["box"]
        lo = (box[..., :2] - margin).floor().clamp(0, S - 1)
        hi = (box[..., 2:] + margin).floor().clamp(0, S - 1)
        wh = (hi - lo + 1).long().reshape(-1, 2)
        counts = wh[:, 0] * wh[:, 1]
        inst = torch.repeat_interleave(torch.arange(len(counts), device=box.device), counts)
        local = torch.arange(len(inst), device=box.device) - (counts.cumsum(0) - counts)[inst]
        w = wh[inst, 0]
        row = local // w
        lo = lo.reshape(-1, 2).long()[inst]
        Qn = box.shape[2]
        inst = inst // Qn * self.solids.num + self.solids.piece_solid.to(box.device)[inst % Qn]
        return inst, lo[:, 0] + local - row * w, lo[:, 1] + row

    def _ray_dirs(self, geo, inst, x, y, offsets):
        """Canonical directions ``3 x (T, R)`` of the rays through pixels ``(x, y)`` at sample
        ``offsets (R, 2)``: camera direction ``(X tan', Y tan', -1)`` mapped by the pair's ``B``."""
        step, tan = 2 * self._tan / self.image_size, self._tan
        X = (x[:, None] + offsets[:, 0]) * step - tan
        Y = tan - (y[:, None] + offsets[:, 1]) * step
        B = geo["B"].reshape(-1, 9)[inst]
        return [B[:, 3 * i, None] * X + B[:, 3 * i + 1, None] * Y - B[:, 3 * i + 2, None] for i in range(3)]

    # -- the fast, exact mode ----------------------------------------------------------------------------
    def _zbuffer(self, geo, N):
        """``(N * K * S * S, R)`` int64 keys of the nearest solid on each ray: the depth's float bits, then
        the solid's index, then the ray's (``_MISS`` where no solid is hit)."""
        S, K, sol = self.image_size, len(self.azimuths), self.solids
        offs = self._sample_offsets.to(geo["o"].device)
        Rn, Pn = len(offs), sol.num
        inst, x, y = self._pairs(geo)
        p = inst % Pn
        d = self._ray_dirs(geo, inst, x, y, offs)
        o = geo["o"].reshape(-1, 3)[inst].T[..., None]
        prm = torch.stack([sol.r0, sol.r1, sol.L, sol.sin]).to(o)[:, p, None]
        t = _cone_entry(o, d, d[0] * d[0] + d[1] * d[1] + d[2] * d[2], *prm)
        ray = torch.arange(Rn, device=o.device)
        key = (t.view(torch.int32).long() << (_PRIM_BITS + 2)) | (p[:, None] << 2) | ray
        key = torch.where(torch.isfinite(t), key, _MISS)
        idx = ((inst // Pn) * (S * S) + y * S + x)[:, None] * Rn + ray
        keys = torch.full((N * K * S * S * Rn,), _MISS, dtype=torch.int64, device=o.device)
        keys.scatter_reduce_(0, idx.reshape(-1), key.reshape(-1), "amin")
        return keys.reshape(-1, Rn)

    def _shade(self, n, v, k, rgb):
        """pyrender's ``mesh.frag`` for its white metallic-roughness material lit by one directional light,
        times the vertex colour, then gamma 2.2: unit normals ``n (M, 3)``, unit directions to the camera
        ``v (M, 3)``, views ``k (M,)``, colours ``rgb (M, 3)`` -> ``(M, 3)`` in [0, 1]."""
        l = self._light.to(n.device)[k]
        hvec = torch.nn.functional.normalize(l + v, dim=-1)
        nl = (n * l).sum(-1).clamp(0.001, 1.0)
        nv = (n * v).sum(-1).abs().clamp(0.001, 1.0)
        nh = (n * hvec).sum(-1).clamp(0.0, 1.0)
        vh = (v * hvec).sum(-1).clamp(0.0, 1.0)
        f0 = 0.04
        F = f0 + (1 - f0) * (1 - vh) ** 5
        kk = (ROUGHNESS + 1) ** 2 / 8
        G = nv / (nv * (1 - kk) + kk) * nl / (nl * (1 - kk) + kk)
        a2 = ROUGHNESS ** 4
        D = a2 / (math.pi * (nh * nh * (a2 - 1) + 1) ** 2)
        light = LIGHT_INTENSITY * nl * ((1 - F) * 0.96 / math.pi + F * G * D / (4 * nl * nv + 0.001)) + AMBIENT
        return (rgb * light[:, None]).clamp(min=1e-8).pow(1 / 2.2).clamp(max=1.0)

    def _resolve(self, geo, keys, N):
        """Shade each covered pixel once, with its nearest ray's solid, and blend by the share of its rays
        that hit (what OpenGL's resolve of a multisampled pixel gives at the silhouette)."""
        S, Rn, K, sol, dev = self.image_size, keys.shape[1], len(self.azimuths), self.solids, keys.device
        covered = (keys != _MISS).sum(1)
        pix = covered.nonzero().squeeze(1)
        kh = keys[pix].amin(1)
        r, p = kh & 3, (kh >> 2) & (2 ** _PRIM_BITS - 1)
        t = (kh >> (_PRIM_BITS + 2)).to(torch.int32).view(torch.float32)
        col, row, nk = pix % S, (pix // S) % S, pix // (S * S)
        n_, k_ = nk // K, nk % K
        offs = self._sample_offsets.to(dev)
        step = 2 * self._tan / S
        # Shaded at the pixel centre as OpenGL does, on the solid the nearest ray hit: the centre ray
        # taken to the same depth is on (or, at the silhouette, just off) that solid's surface.
        x = (col + 0.5) * step - self._tan
        y = self._tan - (row + 0.5) * step
        dcam = torch.stack([x, y, -torch.ones_like(x)], -1)
        u = geo["o"][n_, k_, p] + t[:, None] * (geo["B"][n_, k_, p] @ dcam[..., None]).squeeze(-1)
        nc = _cone_normal(u, sol.r0.to(dev)[p], sol.r1.to(dev)[p], sol.L.to(dev)[p], sol.sin.to(dev)[p])
        nw = (geo["Q"][n_, p].transpose(-1, -2) @ nc[..., None]).squeeze(-1)
        v = -(self._R.to(dev)[k_] @ dcam[..., None]).squeeze(-1)
        c = self._shade(torch.nn.functional.normalize(nw, dim=-1), torch.nn.functional.normalize(v, dim=-1),
                        k_, self._rgb.to(dev)[p])
        share = (covered[pix].float() / Rn)[:, None]
        bg = self.background.to(dev)
        img = bg.repeat(N * K * S * S, 1)
        img[pix] = share * c + (1 - share) * bg
        return img.reshape(N, K, S, S, 3)

    def render(self, poses, trans=None, differentiable: bool = False):
        """Five views of each pose: ``(N, 24, 3)`` or ``(24, 3)`` axis-angle tensor -> uint8
        ``(N, 5, S, S, 3)`` (``(5, S, S, 3)`` for one pose) on the poses' device; ``differentiable=True``:
        float images in [0, 1] with gradients w.r.t. ``poses``."""
        P, T, single = _check(poses, trans)
        with torch.set_grad_enabled(differentiable and torch.is_grad_enabled()):
            out = []
            for a in range(0, len(P), self.chunk):
                p, t = P[a:a + self.chunk], None if T is None else T[a:a + self.chunk]
                geo = self._setup(p, t)
                if differentiable:
                    out.append(self._soft(geo, len(p)))
                else:
                    img = self._resolve(geo, self._zbuffer(geo, len(p)), len(p))
                    out.append((img * 255).round_().to(torch.uint8))
            img = torch.cat(out)
        return img[0] if single else img

    __call__ = render


def _check(poses, trans):
    if isinstance(poses, np.ndarray):
        poses = torch.from_numpy(poses)
    if not isinstance(poses, torch.Tensor):
        raise OohmgError(f"poses must be a torch tensor or numpy array, got {type(poses).__name__}")
    single = poses.dim() == 2
    P = poses[None] if single else poses
    if P.dim() != 3 or P.shape[1:] != (24, 3) or len(P) == 0:
        raise OohmgError(f"poses must have shape (N, 24, 3) with N >= 1 or (24, 3) axis-angle, got "
                         f"{tuple(poses.shape)}")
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
