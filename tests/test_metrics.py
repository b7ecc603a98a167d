"""Metrics (supplementary Sec. 2.6) on cases whose answer is known."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from oohmg_lite.eval import metrics as M
from oohmg_lite.assets import read_manifest
from oohmg_lite.errors import OohmgError
from oohmg_lite.skeleton import full_pose, rest_joints


from stand_ins import FakeTeacher  # noqa: E402


def _random_poses(n, seed, scale=0.4):
    g = torch.Generator().manual_seed(seed)
    return full_pose(scale * torch.randn(n, 21, 3, generator=g))


# ----------------------------------------------------------------------------------------------- TopK
def test_topk_identity_reversed_constant_and_known_ranks():
    f = torch.eye(10)
    assert M.topk_r_precision(f, f, (1, 5)) == {"top1": 1.0, "top5": 1.0}
    # every text's own pose is the least similar of all
    assert M.topk_r_precision(f, -f + 0.01, (1, 5, 9, 10)) == {"top1": 0.0, "top5": 0.0, "top9": 0.0, "top10": 1.0}
    # identical poses: ties broken at random in expectation -> chance level K / N
    const = M.topk_r_precision(f, torch.ones(10, 10), (1, 5))
    assert const["top1"] == pytest.approx(0.1) and const["top5"] == pytest.approx(0.5)
    # poses shifted by one: text i's best pose is pose i+1; its own pose is second -> top1 0, top2 1
    shifted = torch.roll(f, 1, 0) * 0.9 + f * 0.5
    assert M.topk_r_precision(f, shifted, (1, 2)) == {"top1": 0.0, "top2": 1.0}


def test_topk_checks_inputs():
    with pytest.raises(OohmgError, match="rows"):
        M.topk_r_precision(torch.eye(4), torch.eye(5)[:, :4])
    with pytest.raises(OohmgError, match="ks"):
        M.topk_r_precision(torch.eye(4), torch.eye(4), (0,))
    with pytest.raises(OohmgError, match="differ"):
        M.topk_r_precision(torch.eye(4), torch.eye(4, 5))


# -------------------------------------------------------------------------------------- CLIP score
def test_teacher_score_matched_beats_mismatched_and_uses_the_pipeline():
    teacher = FakeTeacher()
    poses = _random_poses(12, 1)
    pf = teacher.original_pipeline(poses)
    texts = [f"text {i}" for i in range(12)]
    teacher.calls = 0
    s = M.teacher_score(texts, poses, teacher, text_feats=pf)  # texts "are" their poses' features
    assert teacher.calls == 12                                  # rendered once per pose
    assert s.mean == pytest.approx(1.0, abs=1e-5)
    mism = M.teacher_score(texts, poses.roll(1, 0), teacher, text_feats=pf)
    assert mism.mean < 0.9
    assert s.per_item.shape == (12,) and bool((s.per_item >= mism.per_item - 1e-6).all())
    calls = teacher.calls
    again = M.teacher_score(None, poses, teacher, text_feats=pf, pose_feats=s.pose_feats)
    assert teacher.calls == calls and again.mean == pytest.approx(s.mean)
    with pytest.raises(OohmgError, match="one pose per text"):
        M.teacher_score(texts[:3], poses, teacher)


def test_pipeline_features_is_retrievals_in_chunks_with_unit_rows():
    from oohmg_lite.eval import retrieval
    assert M.pipeline_features is retrieval.pipeline_features          # one function, re-exported here
    teacher = FakeTeacher()
    poses = _random_poses(70, 2)
    whole = teacher.original_pipeline(poses)
    f = M.pipeline_features(poses, teacher, batch_size=32)             # 32 + 32 + 6
    assert torch.allclose(f, F.normalize(whole, dim=-1), atol=1e-6)
    assert torch.allclose(f.norm(dim=-1), torch.ones(70), atol=1e-6)
    with pytest.raises(OohmgError, match=r"\(N, 24, 3\)"):
        M.pipeline_features(torch.zeros(0, 24, 3), teacher)


# ------------------------------------------------------------------------------------- In-distrib.
def test_in_distrib_is_the_priors_reconstruction_error():
    from oohmg_lite.prior import PosePrior, PriorConfig
    torch.manual_seed(0)
    prior = PosePrior(PriorConfig.quick()).eval()
    poses = _random_poses(6, 2)
    per = M.in_distrib(poses, prior, reduction="none")
    assert per.shape == (6,)
    assert torch.allclose(per, prior.reconstruction_error(poses[:, 1:22]))
    assert M.in_distrib(poses, prior) == pytest.approx(float(per.mean()))
    with pytest.raises(OohmgError):
        M.in_distrib(torch.zeros(3, 21, 3), prior)


# --------------------------------------------------------------------------------------- Cycle loss
def test_cycle_loss_low_for_informative_poses_high_for_constant_ones():
    g = torch.Generator().manual_seed(0)
    n, d = 200, 16
    tf = F.normalize(torch.randn(n, d, generator=g), dim=-1)
    W = 0.5 * torch.randn(d, 63, generator=g)
    informative = full_pose(torch.tanh(tf @ W).reshape(n, 21, 3))   # a deterministic function of the text
    cfg = M.CycleConfig.quick()
    good = M.cycle_loss(informative, tf, cfg)
    const = M.cycle_loss(torch.zeros(n, 24, 3), tf, cfg)
    assert (good.n_train, good.n_val) == (160, 40)
    assert good.loss < 0.2 and good.val_cos > 0.9                 # measured 0.016 / 0.99
    assert const.loss > 0.9 and const.loss >= 0.95 * const.floor   # a constant input can only learn the mean
    assert good.loss < 0.2 * const.loss
    # deterministic under its seed
    assert M.cycle_loss(informative, tf, cfg).loss == pytest.approx(good.loss, rel=1e-5)


def test_cycle_loss_refuses_too_few_pairs():
    with pytest.raises(OohmgError, match="held-out"):
        M.cycle_loss(torch.zeros(2, 24, 3), torch.eye(2), M.CycleConfig.quick())


# ---------------------------------------------------------------------------------------------- KP
def test_kp_zero_for_contained_poses_and_the_shift_for_shifted_joints():
    conds = _random_poses(3, 3)
    others = _random_poses(20, 4)
    motion = torch.cat([others[:5], conds[:1], others[5:12], conds[1:], others[12:]])
    # a different root orientation and translation of the motion must not count
    motion[:, 0] = torch.tensor([0.3, 1.2, -0.4])
    assert M.kp(motion, conds) == pytest.approx(0.0, abs=1e-6)
    assert M.kp((motion, torch.randn(len(motion), 3)), conds, space="rotation") == pytest.approx(0.0, abs=1e-5)
    # joints given directly: the motion is the conditions moved by a known vector -> KP = its length
    cj = M.root_relative_joints(conds)
    shift = torch.tensor([0.03, -0.04, 0.0])                        # 5 cm
    assert M.kp_joints(cj + shift, cj) == pytest.approx(0.05, abs=1e-6)
    # a one-frame motion: KP = mean of the distances to that frame
    d = M.pose_distances(conds, others[:1])[:, 0]
    assert M.kp(others[:1], conds) == pytest.approx(float(d.mean()), rel=1e-6)


def test_kp_rotation_space_is_eq1_on_6d_vectors():
    p = torch.zeros(1, 24, 3)
    q = torch.zeros(1, 24, 3)
    q[0, 5] = torch.tensor([0.0, 0.0, np.pi / 2])   # one joint turned 90 degrees about z
    # 6D rows of R_z(90) vs identity: rows (0,-1,0),(1,0,0) vs (1,0,0),(0,1,0): squared diff 2 + 2 = 4
    assert M.kp(q, p, space="rotation") == pytest.approx(2.0, abs=1e-5)
    with pytest.raises(OohmgError, match="space"):
        M.kp(q, p, space="vertices")


def test_condition_pose_clusters_count_determinism_and_sampling():
    c = M.condition_pose_clusters(64, seed=0)
    assert c.shape == (64, 24, 3)
    assert len(torch.unique(c.flatten(1), dim=0)) == 64          # distinct real poses
    assert torch.equal(c, M.condition_pose_clusters(64, seed=0))
    assert not torch.equal(c, M.condition_pose_clusters(64, seed=1))
    assert float(c[:, 0].abs().max()) == 0.0                       # root-less, like the bank
    # k-means covers the data better than as many random bank poses (measured 8.2 vs 9.8 cm per joint)
    from oohmg_lite import data
    bank = data.mocap_poses(fps=20)
    cover = float(M.pose_distances(bank[::10], c).min(1).values.mean())
    rnd = bank[torch.randperm(len(bank), generator=torch.Generator().manual_seed(0))[:64]]
    assert cover < 0.9 * float(M.pose_distances(bank[::10], rnd).min(1).values.mean())
    s = M.sample_kp_conditions(3, 7, seed=5, clusters=c)
    assert s.shape == (7, 3, 24, 3)
    assert torch.equal(s, M.sample_kp_conditions(3, 7, seed=5, clusters=c))
    for case in s:                                                # K distinct poses per case
        assert len(torch.unique(case.flatten(1), dim=0)) == 3
    with pytest.raises(OohmgError, match="n_clusters"):
        M.condition_pose_clusters(10 ** 6)
    with pytest.raises(OohmgError, match="K must"):
        M.sample_kp_conditions(0, 3, clusters=c)


def test_kp_frames_spread_evenly():
    assert M.kp_frames(1, 60) == [30]
    assert M.kp_frames(3, 60) == [15, 30, 45]
    with pytest.raises(OohmgError):
        M.kp_frames(5, 3)


# ---------------------------------------------------------------------------------------- motions
def test_motion_topk_known_answers():
    f = torch.eye(6)
    g = torch.Generator().manual_seed(0)
    noise = [0.1 * torch.randn(5, 6, generator=g).abs() for _ in range(6)]
    # motion i holds text i's exact feature among unrelated poses -> Top1 = 1
    own = [torch.cat([noise[i][:2], f[i:i + 1], noise[i][2:]]) for i in range(6)]
    assert M.motion_topk(f, own, (1, 3)) == {"top1": 1.0, "top3": 1.0}
    # motion i holds text i's feature at 0.6 and text i+1's at 1.0: each text's best pose is in the next
    # motion -> Top1 = 0, Top2 = 1
    steal = [torch.cat([0.6 * f[i:i + 1] + 0.01, f[(i + 1) % 6:(i + 2) % 6 or None][:1] + 0.01]) for i in range(6)]
    assert M.motion_topk(f, steal, (1, 2)) == {"top1": 0.0, "top2": 1.0}
    with pytest.raises(OohmgError, match="one motion per text"):
        M.motion_topk(f, own[:3])


def test_motion_pose_features_zero_the_root_and_stride():
    teacher = FakeTeacher()
    poses = _random_poses(10, 6)
    turned = poses.clone()
    turned[:, 0] = torch.tensor([0.0, 2.0, 0.0])
    a, b = M.motion_pose_features([poses, (turned, torch.zeros(10, 3))], teacher.original_pipeline, stride=3)
    assert a.shape == (4, 16) and torch.allclose(a, b, atol=1e-5)


def test_motion_in_distrib_chunks_long_motions():
    from oohmg_lite import motion as mo
    torch.manual_seed(0)
    vae = mo.MotionVAE(mo.MotionConfig.quick(vae=True)).eval()
    W = vae.config.window
    g = torch.Generator().manual_seed(1)
    short = (full_pose(0.3 * torch.randn(20, 21, 3, generator=g)), torch.randn(20, 3, generator=g) * 0.1)
    long = (full_pose(0.3 * torch.randn(2 * W + 10, 21, 3, generator=g)), torch.zeros(2 * W + 10, 3))
    per = M.motion_in_distrib([short, long], vae, reduction="none")
    assert per.shape == (2,) and bool(torch.isfinite(per).all()) and bool((per > 0).all())
    direct = vae.reconstruction_error(mo.to_features(*short, fps=vae.config.fps)[None])
    assert float(per[0]) == pytest.approx(float(direct[0]), rel=1e-4)   # padding with another motion: no effect
    assert M.motion_in_distrib([short, long], vae) == pytest.approx(float(per.mean()))
    with pytest.raises(OohmgError):
        M.motion_in_distrib([short[0]], vae)


# -------------------------------------------------------------------------------------------- tables
def test_pose_metrics_table_orders_methods_and_times_them():
    teacher = FakeTeacher()
    texts = [f"word{i} other{i % 3}" for i in range(40)]
    tf = teacher.encode_text(texts)
    from oohmg_lite import data
    bank = data.mocap_poses(fps=10)
    bank_f = teacher.original_pipeline(bank)

    def matched(ts):
        return bank[(teacher.encode_text(ts) @ bank_f.T).argmax(1)]

    def constant(ts):
        return torch.zeros(len(ts), 24, 3)

    table = M.pose_metrics_table({"matched": matched, "constant": constant}, texts, teacher,
                                 cycle=M.CycleConfig.quick(), ks=(1, 5))
    assert set(table) == {"matched", "constant"}
    m, c = table["matched"], table["constant"]
    assert m["teacher_score"] > c["teacher_score"] + 0.1
    assert c["top1"] == pytest.approx(1 / 40) and c["top5"] == pytest.approx(5 / 40)
    assert m["top5"] > c["top5"]
    assert m["ms_per_pose"] > 0 and {"cycle_loss", "cycle_floor"} <= set(m)
    assert float((tf @ teacher.original_pipeline(matched(texts)).T).diagonal().mean()) == pytest.approx(m["teacher_score"], abs=1e-5)


def test_kp_table_ranks_a_copying_method_first():
    clusters = M.condition_pose_clusters(32, seed=0)

    def copy(conds, T):         # holds the condition poses: KP 0
        return conds[torch.arange(T) * len(conds) // T]

    def rest(conds, T):
        return torch.zeros(T, 24, 3)

    t = M.kp_table({"copy": copy, "rest": rest}, T=12, Ks=(1, 2), n=4, clusters=clusters)
    assert t["copy"]["kp1"] == pytest.approx(0.0, abs=1e-6) and t["copy"]["kp2"] == pytest.approx(0.0, abs=1e-6)
    assert t["rest"]["kp1"] > 0.02 and t["rest"]["ms_per_motion"] >= 0


# ------------------------------------------------------------------------------ with shipped models
def test_shipped_teacher_scores_matched_text_higher():
    files = read_manifest()["files"]
    if "teacher/mini.pt" not in files or "bank/bank.npz" not in files:
        pytest.skip("the shipped teacher and bank are not built yet")
    from oohmg_lite.teacher import load_bank, load_teacher
    teacher, bank = load_teacher("mini"), load_bank()
    texts = ["a person raises both arms above the head", "a person squats down low",
             "a person kicks with the right leg", "a person stands still with arms at the sides"]
    tf = teacher.encode_text(texts)
    poses = bank.poses[bank.nearest(tf)[:, 0]]
    s = M.teacher_score(texts, poses, teacher)
    rnd = M.teacher_score(texts, bank.poses[torch.randperm(len(bank), generator=torch.Generator().manual_seed(0))[:4]],
                          teacher)
    assert s.mean > rnd.mean


def test_kp_cases_keeps_every_case_of_kp_table():
    def hold_middle(c, T):                                   # the middle condition pose, held: KP1 is 0
        return c[len(c) // 2].expand(T, -1, -1).clone()
    cases = M.kp_cases({"hold": hold_middle}, T=10, Ks=(1, 2), n=3)
    table = M.kp_table({"hold": hold_middle}, T=10, Ks=(1, 2), n=3)
    assert set(cases["hold"]["kp"]) == {1, 2} and cases["hold"]["kp"][1].shape == (3,)
    assert float(cases["hold"]["kp"][1].max()) < 1e-6                # float noise of the joints
    assert abs(float(cases["hold"]["kp"][2].mean()) - table["hold"]["kp2"]) < 1e-6
