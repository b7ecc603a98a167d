"""The torch renderer against the pyrender one: same silhouettes, same teacher features, gradients that
match finite differences, and clear errors."""
import copy

import numpy as np
import pytest
import torch

from oohmg_lite import captions, data, skeleton
from oohmg_lite.errors import OohmgError
from oohmg_lite.render import BACKGROUND, Renderer
from oohmg_lite.render_torch import TorchRenderer
from oohmg_lite.teacher import differentiable_pipeline, load_teacher

S = 64
BG = np.array(BACKGROUND, np.uint8)
J = skeleton.JOINT_INDEX
# Measured on these 106 poses (40 mocap, 26 concept, 40 random within limits) against pyrender on Mesa
# llvmpipe: per-pose silhouette IoU (5 views pooled) min 0.985 / mean 0.991; the mini teacher's 5-view
# features, cosine min 0.992 / mean 0.998 with the teacher shipped before issue 9's retraining, min 0.989 /
# mean 0.997 with the retrained one (trained on the torch renderer's images); all 106 poses >= 0.98 (issue 9's bar).
IOU_MIN, IOU_MEAN = 0.98, 0.99
COS_MIN, COS_MEAN, COS_SHARE = 0.98, 0.99, 1.0  # share of poses at cosine >= 0.98


def _mask(img):
    return (np.asarray(img) != BG).any(-1)


@pytest.fixture(scope="module")
def poses():
    bank = data.pose_bank()
    mocap = bank[torch.randperm(len(bank), generator=torch.Generator().manual_seed(0))[:40]]
    concept, _ = captions.concept_poses(1, rng=1)
    rand = captions.random_pose_within_limits(2, 40, concept_frac=0.0)
    return torch.cat([mocap, concept, rand]).float()


@pytest.fixture(scope="module")
def tr():
    return TorchRenderer(S)


@pytest.fixture(scope="module")
def both(poses, tr):
    return tr.render(poses).numpy(), Renderer(S).render(poses, progress=False)


def test_silhouettes_match_pyrender(poses, both):
    a, b = both
    assert len(poses) >= 100 and a.shape == b.shape == (len(poses), 5, S, S, 3)
    ma, mb = _mask(a), _mask(b)
    iou = (ma & mb).sum((1, 2, 3)) / (ma | mb).sum((1, 2, 3))
    assert iou.min() >= IOU_MIN and iou.mean() >= IOU_MEAN, (iou.min(), iou.mean())
    # Same framing: the silhouettes' centres agree to a pixel.
    ys = np.arange(S)[None, None, :, None]
    ca = (ma * ys).sum((2, 3)) / ma.sum((2, 3))
    cb = (mb * ys).sum((2, 3)) / mb.sum((2, 3))
    assert np.abs(ca - cb).max() < 1.0


def test_teacher_features_match_pyrender(both):
    teacher = load_teacher("mini")
    a, b = both
    cos = (teacher.encode_images(a) * teacher.encode_images(b)).sum(-1)
    assert cos.min() >= COS_MIN and cos.mean() >= COS_MEAN, (cos.min(), cos.mean())
    assert (cos >= 0.98).float().mean() >= COS_SHARE


def test_fast_helpers_match_the_exact_ones():
    """The fast mode's where-free ray entry and profile parameter agree with the readable versions."""
    from oohmg_lite.render_torch import _cone_entry, _cone_entry_fast, _profile_tau, _profile_tau_fast
    g = torch.Generator().manual_seed(0)
    n = 20000
    o, d = list(torch.randn(3, n, generator=g) * 2), list(torch.randn(3, n, generator=g))
    dd = sum(c * c for c in d)
    ra, rb, L = (torch.rand(n, generator=g) * w + b for w, b in ((0.5, 0.1), (0.5, 0.1), (2.0, 0.0)))
    L[:100], rb[:100] = 0.0, ra[:100]                                   # ellipsoids
    s = torch.where(L > 0, (ra - rb) / L.clamp(min=1e-9), 0.0)
    ok = s.abs() < 0.9                                                  # round cones (a tangent cone exists)
    exact, fast = _cone_entry(o, d, dd, ra, rb, L, s), _cone_entry_fast(o, d, dd, ra, rb, L, s)
    hit = torch.isfinite(exact) & ok
    assert hit.sum() > 500
    assert torch.allclose(fast[hit], exact[hit], atol=1e-5)
    assert (fast[ok & ~hit] > 100).all()                               # a miss lies far behind any solid
    rho, z = torch.rand(n, generator=g) + 0.01, torch.randn(n, generator=g)
    assert torch.allclose(_profile_tau_fast(rho, z, L), _profile_tau(rho, z, L), atol=1e-6)


def test_fast_ellipsoid_normals_are_exact():
    """The fast mode takes an ellipsoid's normal from its profile too (its rings are the unit sphere's): that
    is the point's own direction, the exact normal."""
    from oohmg_lite.render_torch import Solids, _mesh_normal_parts
    sol = Solids()
    ellipsoids = (sol.L == 0).nonzero().squeeze(1)
    assert len(ellipsoids) == 2
    g = torch.Generator().manual_seed(0)
    u = torch.nn.functional.normalize(torch.randn(5000, 3, generator=g), dim=-1)
    p = ellipsoids[torch.randint(len(ellipsoids), (len(u),), generator=g)]
    n = torch.stack(_mesh_normal_parts(list(u.T), sol.L[p], sol.profile[:, 1].contiguous(), p), -1)
    assert torch.allclose(torch.nn.functional.normalize(n, dim=-1), u, atol=1e-5)


def test_original_pipeline_switch(poses):
    teacher = load_teacher("mini")
    few = poses[::25]
    f_t = teacher.original_pipeline(few, renderer="torch")
    f_p = teacher.original_pipeline(few)  # the default stays pyrender
    assert f_t.shape == f_p.shape == (len(few), teacher.dim)
    assert (f_t * f_p).sum(-1).min() >= COS_MIN
    assert torch.allclose(f_t, teacher.encode_images(TorchRenderer(teacher.image_size).render(few)), atol=1e-5)
    with pytest.raises(OohmgError, match="unknown renderer"):
        teacher.original_pipeline(few, renderer="opengl")


def test_shapes_batches_and_determinism(poses, tr):
    one = tr.render(poses[3])
    assert one.shape == (5, S, S, 3) and one.dtype == torch.uint8
    batch = tr.render(poses[:20])

    def same(x, y):  # up to float rounding, which may flip a ray exactly on an edge
        return ((x.int() - y.int()).abs() > 2).float().mean() < 1e-3

    assert same(batch[3], one)                               # a pose's image does not depend on its batch
    assert same(TorchRenderer(S, chunk=3).render(poses[:20]), batch)
    many = poses.repeat(3, 1, 1)[:260]                       # across the fast mode's batches of 256 poses
    assert same(tr.render(many)[256:], tr.render(many[256:]))
    assert torch.equal(tr.render(poses[:20].numpy()), batch)
    assert torch.equal(tr.render(poses[:20]), batch)         # deterministic
    big = TorchRenderer(224).render(poses[:2])
    assert big.shape == (2, 5, 224, 224, 3)
    m = _mask(big.numpy())
    assert not (m[..., 0, :].any() or m[..., -1, :].any() or m[..., 0].any() or m[..., -1].any())


def test_bad_input(tr):
    with pytest.raises(OohmgError, match=r"\(N, 24, 3\)"):
        tr.render(torch.zeros(2, 21, 3))
    with pytest.raises(OohmgError, match=r"\(N, 24, 3\)"):
        tr.render(torch.zeros(0, 24, 3))
    bad = torch.zeros(2, 24, 3)
    bad[1, 4, 0] = float("nan")
    with pytest.raises(OohmgError, match="NaN"):
        tr.render(bad)
    with pytest.raises(OohmgError, match="tensor"):
        tr.render([[0.0] * 3] * 24)
    with pytest.raises(OohmgError, match="samples"):
        TorchRenderer(S, samples=3)
    with pytest.raises(OohmgError, match="image_size"):
        TorchRenderer(4)
    smpl = copy.copy(tr.body)
    smpl.name = "smpl"
    with pytest.raises(OohmgError, match="pyrender"):
        TorchRenderer(S, body=smpl)


def _tpose_front(renderer):
    img = renderer.render(torch.zeros(1, 24, 3))
    return np.asarray(img)[0, 2].astype(int)  # azimuth 180: the body's left is on the image's right


def test_tint_left_changes_only_left_limbs(tr):
    for plain_r, tint_r in ((tr, TorchRenderer(S, tint_left=True)), (Renderer(S), Renderer(S, tint_left=True))):
        plain, tint = _tpose_front(plain_r), _tpose_front(tint_r)
        changed = np.abs(plain - tint).max(-1) > 2
        body = _mask(plain)
        assert changed.sum() > 0.1 * body.sum()             # the left arm and leg: a good share of the body
        assert not changed[:, : S // 2].any()                # nothing on the body's right half
        assert np.array_equal(_mask(tint), body)             # the silhouette does not change
        # The tint is blue-grey: blue rises above red where it changed (edge pixels blend with the
        # background and the trunk), never where it did not.
        bluer = tint[..., 2] > tint[..., 0]
        assert bluer[changed].mean() > 0.9 and not bluer[body & ~changed].any()
        assert (plain[changed][:, 2] < plain[changed][:, 0]).all()
    # Both backends tint the same pixels.
    a = np.abs(_tpose_front(tr) - _tpose_front(TorchRenderer(S, tint_left=True))).max(-1) > 2
    b = np.abs(_tpose_front(Renderer(S)) - _tpose_front(Renderer(S, tint_left=True))).max(-1) > 2
    assert (a & b).sum() / (a | b).sum() > 0.8


def test_soft_images_are_close_to_the_exact_ones(poses, tr):
    hard = tr.render(poses[:6]).float() / 255
    soft = tr.render(poses[:6], differentiable=True)
    assert soft.dtype == torch.float32 and soft.shape == hard.shape
    assert (soft - hard).abs().mean() < 6 / 255
    assert not soft.requires_grad                           # only with poses that require grad


def test_gradients_match_finite_differences():
    """gradcheck on a tiny case in float64: 3 joint angles -> a 12-px soft render -> its pixels."""
    r = TorchRenderer(12)
    base = torch.zeros(1, 24, 3, dtype=torch.float64)
    base[0, J["left_shoulder"], 2] = 0.9
    base[0, J["right_knee"], 0] = 0.5
    weights = torch.rand(5, 12, 12, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    def f(angles):
        p = base.clone()
        p[0, [J["left_shoulder"], J["left_elbow"], J["right_hip"]], [2, 1, 0]] = p[0, [16, 18, 2], [2, 1, 0]] + angles
        return (r.render(p, differentiable=True)[0] * weights).sum((1, 2, 3))

    angles = torch.tensor([0.1, 0.3, -0.2], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(f, (angles,), eps=1e-6, atol=1e-5, rtol=1e-3)


def test_teacher_loss_reaches_the_joint_angles(poses):
    """A loss on the mini teacher's features of the soft render: its gradient w.r.t. the pose agrees
    with a central finite difference along a random direction (float64 copy of the image tower)."""
    target = load_teacher("mini").encode_text(["a person raising both arms above the head"]).double()[0]
    teacher = copy.deepcopy(load_teacher("mini")).double()
    p0 = poses[:2].double()
    v = torch.randn(p0.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    v[:, 0] = 0  # the root: framing recentres the body, keep the check about the limbs

    def loss(p):
        return -(differentiable_pipeline(teacher, p) @ target).sum()

    p = p0.clone().requires_grad_(True)
    loss(p).backward()
    assert torch.isfinite(p.grad).all() and p.grad[:, 1:].abs().sum() > 0
    # The soft edges are 0.15 px wide and the image tower has ReLU kinks: the loss is curved at small
    # scales. Measured with the retrained teacher: the central difference is -1.418 at eps 1e-6, -1.2844 at
    # 1e-7 and -1.28314 at 1e-8, converging to the analytic -1.28313; float64 keeps 1e-8 exact enough.
    eps = 1e-8
    with torch.no_grad():
        fd = (loss(p0 + eps * v) - loss(p0 - eps * v)) / (2 * eps)
    assert float((p.grad * v).sum()) == pytest.approx(float(fd), rel=0.02, abs=1e-6)
    with pytest.raises(OohmgError, match="image tower"):
        differentiable_pipeline(object(), p0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(poses, tr):
    cpu = tr.render(poses[:16])
    gpu = tr.render(poses[:16].cuda())
    assert gpu.device.type == "cuda"
    diff = (gpu.cpu().int() - cpu.int()).abs()
    assert (diff > 2).float().mean() < 1e-3


def test_optimisers_through_the_pipeline():
    """Optimize / VPoserOptimize with objective="pipeline" descend through this renderer: a few steps raise
    the pipeline's cosine with the text."""
    from oohmg_lite.eval.baselines import Optimize
    from oohmg_lite.tpa import load_tpa
    opt = Optimize(load_tpa(), steps=8, lr=0.05, objective="pipeline")
    pose = opt.generate(["a person raising both arms above the head"])
    assert pose.shape == (1, 24, 3) and torch.isfinite(pose).all()
    run = opt.last_run
    assert run.steps == 8 and float(run.final_cos) > float(run.start_cos) + 0.05
    with pytest.raises(OohmgError, match="objective"):
        Optimize(load_tpa(), objective="clip")
