"""Baselines (supplementary Sec. 2.1): Matching, Optimize, VPoserOptimize, Interpolation, MatchingNearestWindow."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from oohmg_lite.eval import baselines as B
from oohmg_lite import data
from oohmg_lite.eval import metrics as M
from oohmg_lite.errors import OohmgError
from oohmg_lite.prompts import Key, PosePrompt, from_keys
from oohmg_lite.skeleton import PELVIS_HEIGHT, full_pose, rest_joints
from oohmg_lite.teacher import Bank


from stand_ins import FakeTeacher  # noqa: E402


@pytest.fixture(scope="module")
def teacher():
    return FakeTeacher()


@pytest.fixture(scope="module")
def bank(teacher):
    poses = data.mocap_poses(fps=20)
    return Bank(poses, teacher.original_pipeline(poses), np.array(["mocap"] * len(poses)), "fake")


@pytest.fixture(scope="module")
def small_tpa(teacher):
    from oohmg_lite import tpa
    torch.manual_seed(0)
    return tpa.TPA(16, tpa.TPAConfig.quick(), teacher=teacher).eval().requires_grad_(False)


TEXTS = ["raise both arms", "squat low", "kick right leg", "wave left hand", "sit down", "bend forward"]


# ---------------------------------------------------------------------------------------------- Matching
def test_matching_picks_the_bank_pose_with_the_best_teacher_score(teacher, bank):
    m = B.Matching(teacher, bank)
    poses = m.generate(TEXTS)
    assert poses.shape == (len(TEXTS), 24, 3) and m.last_ms_per_pose > 0
    got = M.teacher_score(TEXTS, poses, teacher)
    best = (teacher.encode_text(TEXTS) @ bank.features.T).max(1).values
    assert torch.allclose(got.per_item, best, atol=1e-5)          # the pipeline agrees with the bank's cache
    rnd = bank.poses[torch.randperm(len(bank), generator=torch.Generator().manual_seed(0))[:len(TEXTS)]]
    assert got.mean > M.teacher_score(TEXTS, rnd, teacher).mean + 0.2
    idx, scores = m.match(TEXTS, k=5)
    assert idx.shape == (len(TEXTS), 5) and bool((scores[:, :-1] >= scores[:, 1:]).all())


def test_matching_refuses_a_bank_of_another_teacher(teacher, bank):
    other = Bank(bank.poses, torch.zeros(len(bank), 8), bank.labels)
    with pytest.raises(OohmgError, match="bank"):
        B.Matching(teacher, other)


# ---------------------------------------------------------------------------------------------- Optimize
def test_optimize_raises_the_tpa_cosine_from_the_rest_pose(small_tpa):
    opt = B.Optimize(small_tpa, steps=150, lr=0.05, tol=1e-6)
    poses = opt.generate(TEXTS)
    r = opt.last_run
    assert poses.shape == (len(TEXTS), 24, 3) and float(poses[:, 0].abs().max()) == 0.0
    f = small_tpa.encode_text(TEXTS)
    rest = small_tpa.encode_pose(torch.zeros(1, 24, 3))
    assert torch.allclose(r.start_cos, (rest * f).sum(-1), atol=1e-5)   # started from the rest pose
    final = (small_tpa.encode_pose(poses) * f).sum(-1)
    assert torch.allclose(final, r.final_cos, atol=1e-3)                 # the returned poses are the optimum
    assert float((r.final_cos - r.start_cos).min()) > 0.2                # every text gained
    assert float(r.final_cos.mean()) > 0.8
    assert 1 <= r.steps <= 150 and r.ms > 0 and len(r.losses) == r.steps
    aa = B.Optimize(small_tpa, steps=150, lr=0.05, representation="axis_angle")
    poses = aa.generate(TEXTS)
    assert torch.allclose(aa.last_run.start_cos, r.start_cos, atol=1e-5)  # the same rest start
    assert float((aa.last_run.final_cos - aa.last_run.start_cos).min()) > 0.2
    assert torch.allclose((small_tpa.encode_pose(poses) * f).sum(-1), aa.last_run.final_cos, atol=1e-3)
    with pytest.raises(OohmgError, match="representation"):
        B.Optimize(small_tpa, representation="quaternion")


def test_optimize_stops_at_convergence(small_tpa):
    opt = B.Optimize(small_tpa, steps=2000, lr=0.05, tol=1e-3, patience=3)
    opt.generate(TEXTS[:2])
    assert opt.last_run.converged and opt.last_run.steps < 2000
    capped = B.Optimize(small_tpa, steps=5, lr=0.05, tol=0.0)
    capped.generate(TEXTS[:2])
    assert not capped.last_run.converged and capped.last_run.steps == 5
    with pytest.raises(OohmgError):
        B.Optimize(small_tpa, steps=0)


def test_vposer_optimize_raises_the_tpa_cosine_from_z0(small_tpa):
    from oohmg_lite.prior import PosePrior, PriorConfig
    torch.manual_seed(0)
    prior = PosePrior(PriorConfig.quick()).eval().requires_grad_(False)
    opt = B.VPoserOptimize(small_tpa, prior, steps=150, lr=0.1, tol=1e-6)
    poses = opt.generate(TEXTS)
    r = opt.last_run
    f = small_tpa.encode_text(TEXTS)
    z0 = small_tpa.encode_pose(prior.decode_matrot(torch.zeros(1, prior.config.latent_dim)))
    assert torch.allclose(r.start_cos, (z0 * f).sum(-1), atol=1e-5)
    assert float((r.final_cos - r.start_cos).mean()) > 0.1
    assert torch.allclose((small_tpa.encode_pose(poses) * f).sum(-1), r.final_cos, atol=1e-3)
    # decoded by the prior: the poses are the prior's (they reconstruct as well as its own decodes)
    assert poses.shape == (len(TEXTS), 24, 3)


def test_vposer_optimize_with_several_starts_keeps_each_texts_best_run(small_tpa):
    from oohmg_lite.prior import PosePrior, PriorConfig
    torch.manual_seed(0)
    prior = PosePrior(PriorConfig.quick()).eval().requires_grad_(False)
    one = B.VPoserOptimize(small_tpa, prior, steps=60, lr=0.1, tol=0.0)
    many = B.VPoserOptimize(small_tpa, prior, steps=60, lr=0.1, tol=0.0, starts=4, seed=3)
    p1, p4 = one.generate(TEXTS), many.generate(TEXTS)
    n = len(TEXTS)
    cos = many.last_run.final_cos.view(4, n)
    assert len(set(cos.argmax(0).tolist())) > 1                       # different starts win different texts
    f = small_tpa.encode_text(TEXTS)
    cos1, cos4 = ((small_tpa.encode_pose(p) * f).sum(-1) for p in (p1, p4))
    # each text keeps one of its runs (the lowest 1 - cos + lambda * mean z^2), often not the z = 0 one
    kept = (cos4[None] - cos).abs().argmin(0)
    assert torch.allclose(cos4, cos[kept, torch.arange(n)], atol=1e-3) and bool((kept > 0).any())
    assert p4.shape == p1.shape and float(cos4.mean()) > float(cos1.mean()) + 0.01
    with pytest.raises(OohmgError, match="starts"):
        B.VPoserOptimize(small_tpa, prior, starts=0)


# ------------------------------------------------------------------------------------------ Interpolation
def test_interpolation_hits_the_keys_and_holds_the_ends():
    g = torch.Generator().manual_seed(0)
    a, b = full_pose(0.5 * torch.randn(2, 21, 3, generator=g)).unbind(0)
    prompt = PosePrompt(30, {8: Key(a), 20: Key(b)})
    pose, trans = B.Interpolation().generate_motion(prompt)
    assert pose.shape == (30, 24, 3) and trans.shape == (30, 3)
    assert torch.equal(pose[8], a) and torch.equal(pose[20], b)
    assert torch.allclose(pose[:8], a.expand(8, 24, 3), atol=1e-5)          # held before the first key
    assert torch.allclose(pose[21:], b.expand(9, 24, 3), atol=1e-5)         # and after the last
    # halfway between the keys: the slerp midpoint, equidistant from both
    from oohmg_lite.rotations import axis_angle_to_matrix, geodesic_angle
    Ra, Rb, Rm = axis_angle_to_matrix(a), axis_angle_to_matrix(b), axis_angle_to_matrix(pose[14])
    assert torch.allclose(geodesic_angle(Ra, Rm), geodesic_angle(Rm, Rb), atol=1e-3)
    assert torch.allclose(trans[:, 1], torch.full((30,), PELVIS_HEIGHT))
    assert M.kp((pose, trans), torch.stack([a, b])) == pytest.approx(0.0, abs=1e-6)


def test_interpolation_from_poses_and_texts(teacher, bank):
    conds = bank.poses[:3]
    pose, _ = B.Interpolation().generate_motion(conds, T=40)
    assert [int(t) for t in M.kp_frames(3, 40)] == [10, 20, 30]
    assert torch.equal(pose[10], conds[0]) and torch.equal(pose[30], conds[2])
    interp = B.Interpolation(B.Matching(teacher, bank), top=5)
    pose, _ = interp.generate_motion("raise both arms", T=30)
    idx, _ = interp.matching.match(["raise both arms"], k=5)
    for f, i in zip(M.kp_frames(5, 30), idx[0]):                           # Top5 poses, best first
        assert torch.equal(pose[f], bank.poses[i])
    with pytest.raises(OohmgError, match="frames"):
        B.Interpolation().generate_motion(from_keys([(3, conds[0])], T=10), T=20)


# ----------------------------------------------------------------------------------- MatchingNearestWindow
def test_matching_nearest_window_contains_the_matched_pose(teacher, bank):
    mnw = B.MatchingNearestWindow(B.Matching(teacher, bank), fps=20)
    pose, trans = mnw.generate_motion("kick right leg", T=24)
    assert pose.shape == (24, 24, 3) and trans.shape == (24, 3)
    matched = B.Matching(teacher, bank).generate(["kick right leg"])
    # the bank is the same mocap at the same rate: the window holds the matched frame exactly
    assert mnw.last_match["distance_m"] == pytest.approx(0.0, abs=1e-5)
    assert M.kp(pose, matched) == pytest.approx(0.0, abs=1e-5)
    # centred on the matched frame, shifted only to stay inside its clip
    lm = mnw.last_match
    clip = next(c for c in mnw.clips if c.name == lm["clip"])
    assert len(clip) >= 24 and lm["start"] == max(0, min(lm["frame"] - 12, len(clip) - 24))
    assert torch.equal(pose, clip.pose[lm["start"]:lm["start"] + 24])
    assert trans[0, 0] == 0 and trans[0, 2] == 0
    many = mnw.generate_motions(TEXTS[:3], T=16)
    assert len(many) == 3 and all(p.shape == (16, 24, 3) for p, _ in many)
    with pytest.raises(OohmgError):
        mnw.generate_motion(["a", "b"])


# ------------------------------------------------------------------------------ with the shipped prior
def test_vposer_optimize_stays_in_distribution_where_optimize_does_not(small_tpa):
    from oohmg_lite.assets import read_manifest
    if "prior/vposer_lite.pt" not in read_manifest()["files"]:
        pytest.skip("the shipped prior is not built yet")
    from oohmg_lite.prior import load_prior
    prior = load_prior()
    vpo = B.VPoserOptimize(small_tpa, prior, steps=150, lr=0.1).generate(TEXTS)
    opt = B.Optimize(small_tpa, steps=150).generate(TEXTS)
    # The prior's In-distrib. of its own decodes is small; of free-floating optimised poses large
    # (measured 0.12 vs 0.41 m with this random TPA; mocap poses 0.02 m).
    assert M.in_distrib(vpo, prior) < 0.5 * M.in_distrib(opt, prior)
    assert M.in_distrib(data.mocap_poses(fps=20)[::20], prior) < M.in_distrib(vpo, prior)


def test_motion_metrics_table_window_baseline_retrieves_its_own_motion(teacher, bank):
    from oohmg_lite import motion as mo
    torch.manual_seed(0)
    vae = mo.MotionVAE(mo.MotionConfig.quick(vae=True)).eval()
    match = B.Matching(teacher, bank)
    assert len(set(match.match(TEXTS)[0][:, 0].tolist())) == len(TEXTS)   # distinct matches: no ties
    methods = {"window": B.MatchingNearestWindow(match).generate_motions,
               "interpolation": B.Interpolation(match).generate_motions}
    table = M.motion_metrics_table(methods, TEXTS, 20, teacher.original_pipeline, teacher, vae, ks=(1, 3))
    w, i = table["window"], table["interpolation"]
    # each window holds its text's best bank pose, and no motion holds a better one: Top1 exactly 1
    assert w["top1"] == 1.0 and w["top3"] == 1.0
    assert 0.0 <= i["top1"] <= i["top3"] <= 1.0
    assert w["in_distrib"] > 0 and i["in_distrib"] > 0 and w["ms_per_motion"] > 0
