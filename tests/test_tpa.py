"""TPA: pose-format handling, the distillation loss, gradients, the feature cache, training, shipped weights."""
import copy

import numpy as np
import pytest
import torch

from oohmg_lite import tpa
from oohmg_lite.assets import read_manifest
from oohmg_lite.errors import OohmgError
from oohmg_lite.rotations import axis_angle_to_rotation_6d

# Measured with the shipped weights (see the TPA asset's manifest entry); the thresholds leave a margin.
SHIPPED_VAL_COS = 0.9  # measured 0.9413 (lite, 12000 steps)


def _shipped(*names):
    files = read_manifest()["files"]
    missing = [n for n in names if n not in files]
    if missing:
        pytest.skip(f"shipped asset(s) not built yet: {missing}")


def _small_tpa(dim=16, seed=0):
    torch.manual_seed(seed)
    cfg = tpa.TPAConfig.quick()
    return tpa.TPA(dim, cfg)


def test_pose_formats_agree_and_bad_shapes_are_refused():
    g = torch.Generator().manual_seed(0)
    full = 0.5 * torch.randn(5, 24, 3, generator=g)
    d6 = tpa.as_body_6d(full)
    assert d6.shape == (5, 21, 6)
    assert torch.allclose(d6, tpa.as_body_6d(full[:, 1:22]))
    assert torch.allclose(d6, axis_angle_to_rotation_6d(full[:, 1:22]))
    assert tpa.as_body_6d(d6) is d6
    for bad in (torch.zeros(5, 22, 3), torch.zeros(21, 6), torch.zeros(0, 21, 6)):
        with pytest.raises(OohmgError):
            tpa.as_body_6d(bad)
    with pytest.raises(OohmgError, match="NaN"):
        tpa.as_body_6d(torch.full((1, 21, 3), float("nan")))


def test_distill_loss_values():
    g = torch.Generator().manual_seed(1)
    t = torch.nn.functional.normalize(torch.randn(4, 8, generator=g), dim=-1)
    assert float(tpa.distill_loss(t, t)) == pytest.approx(0.0, abs=1e-6)
    # twice the target: cos = 1, MSE = mean(t^2) = 1/D for unit rows
    assert float(tpa.distill_loss(2 * t, t)) == pytest.approx(1 / 8, rel=1e-5)
    # the opposite: cos = -1 -> 2, MSE = mean((2t)^2) = 4/D
    assert float(tpa.distill_loss(-t, t)) == pytest.approx(2 + 4 / 8, rel=1e-5)
    with pytest.raises(OohmgError):
        tpa.distill_loss(t, t[:, :4])


def test_encode_pose_is_unit_and_differentiable_in_the_pose():
    model = _small_tpa().eval()
    pose = (0.3 * torch.randn(3, 24, 3, generator=torch.Generator().manual_seed(2))).requires_grad_()
    f = model.encode_pose(pose)
    assert f.shape == (3, 16)
    assert torch.allclose(f.norm(dim=-1), torch.ones(3), atol=1e-5)
    f[:, 0].sum().backward()
    g = pose.grad
    assert torch.isfinite(g).all()
    assert float(g[:, 1:22].abs().sum()) > 1e-4          # the body joints matter
    assert float(g[:, [0, 22, 23]].abs().sum()) == 0.0    # root and hands are not TPA inputs


def test_pipeline_features_are_rendered_once_and_cached(tmp_path):
    class CountingTeacher:
        name, dim = "counting", 4
        calls = 0

        def original_pipeline(self, poses):
            CountingTeacher.calls += 1
            return torch.nn.functional.normalize(poses.reshape(len(poses), -1)[:, :4] + 1, dim=-1)

    t = CountingTeacher()
    poses = torch.randn(6, 24, 3, generator=torch.Generator().manual_seed(3))
    a = tpa.pipeline_features_cached(t, poses, tmp_path)
    b = tpa.pipeline_features_cached(t, poses, tmp_path)
    assert CountingTeacher.calls == 1 and torch.equal(a, b)
    tpa.pipeline_features_cached(t, poses + 0.1, tmp_path)  # other poses: rendered
    assert CountingTeacher.calls == 2 and len(list(tmp_path.glob("pipeline_*.pt"))) == 2


def test_new_poses_are_deterministic_and_root_free():
    from oohmg_lite.prior import PosePrior, PriorConfig

    torch.manual_seed(0)
    prior = PosePrior(PriorConfig.quick()).eval()
    bank = torch.zeros(10, 24, 3)
    cfg = tpa.TPAConfig.quick()
    a, la = tpa.new_poses(cfg, bank, prior)
    b, _ = tpa.new_poses(cfg, bank, prior)
    assert a.shape == (cfg.n_prior + cfg.n_perturbed, 24, 3) and torch.equal(a, b)
    assert float(a[:, [0, 22, 23]].abs().max()) == 0.0
    pert = a[np.asarray(la) == "perturbed"][:, 1:22]
    assert float(pert.std()) == pytest.approx(cfg.perturb_sigma, rel=0.25)  # bank poses are zero here


def test_new_sources_concepts_and_the_generators_own_poses(tmp_path):
    """The lite preset's extra sources: jittered concept poses and the shipped generator's poses (for
    noise and for caption features), deterministic, root and hands at identity; their pipeline features
    come from the torch renderer (a cache entry of its own) and the report holds the generated poses'
    held-out cosine apart from the other new poses'."""
    _shipped("text2pose/t2p_wordless_lite.pt")
    import dataclasses
    from oohmg_lite.teacher import load_teacher

    teacher = load_teacher("mini")
    bank = torch.zeros(40, 24, 3)
    cfg = dataclasses.replace(tpa.TPAConfig.quick(), n_prior=0, n_perturbed=0, n_concept=30, n_generated=24)
    a, la = tpa.new_poses(cfg, bank, None, teacher)
    b, _ = tpa.new_poses(cfg, bank, None, teacher)
    assert torch.equal(a, b) and a.shape == (54, 24, 3)
    assert list(np.unique(la, return_counts=True)[1]) == [30, 24]
    assert float(a[:, [0, 22, 23]].abs().max()) == 0.0
    gen = a[np.asarray(la) == "generated"]
    assert float(torch.cdist(gen[:12].flatten(1), gen[:12].flatten(1)).max()) > 0.5  # noise features differ
    with pytest.raises(Exception, match="teacher"):
        tpa.new_poses(cfg, bank, None, None)
    f = tpa.pipeline_features_cached(teacher, a[:4], tmp_path, renderer="torch")
    ref = teacher.original_pipeline(a[:4])                  # pyrender: the reference
    assert (f * ref).sum(-1).min() > 0.97 and len(list(tmp_path.glob("pipeline_*_torch.pt"))) == 1
    cfg = dataclasses.replace(cfg, n_concept=8, n_generated=40, steps=30, renderer="torch", val_fraction=0.2)
    model = tpa.train_tpa(cfg, teacher=teacher, progress=False, cache_dir=tmp_path)
    assert model.report["data"]["new_sources"] == {"concept": 8, "generated": 40}
    assert {"val_generated_cos", "val_new_cos", "val_bank_cos"} <= set(model.report)


def test_quick_distillation_beats_the_constant_predictor():
    _shipped("bank/bank.npz")
    from oohmg_lite.teacher import Bank, load_bank

    bank = load_bank()
    idx = torch.arange(0, len(bank), max(1, len(bank) // 800))
    small = Bank(bank.poses[idx], bank.features[idx], bank.labels[idx.numpy()])
    cfg = tpa.TPAConfig.quick()
    cfg.n_prior = cfg.n_perturbed = 0  # no rendering: the bank's cached features only
    cfg.steps, cfg.val_fraction = 300, 0.1
    model = tpa.train_tpa(cfg, bank=small, progress=False)
    h = model.history["loss"]
    assert h[-1] < 0.6 * h[0]
    r = model.report
    assert r["val_bank_cos"] > r["val_bank_cos_mean_predictor"] + 0.02
    assert not model.training and not any(p.requires_grad for p in model.parameters())


def test_shipped_tpa_matches_the_pipeline_on_held_out_bank_poses():
    _shipped("tpa/tpa_lite.pt", "bank/bank.npz")
    from oohmg_lite.teacher import load_bank

    model = tpa.load_tpa()
    bank = load_bank()
    _, val = tpa._split(len(bank), model.config.val_fraction, model.config.seed)  # the training's hold-out
    cos = tpa.pipeline_cosine(model, bank.poses[val], bank.features[val])
    mean_pred = float((bank.features[val] @ torch.nn.functional.normalize(bank.features.mean(0), dim=-1)).mean())
    assert float(cos.mean()) > SHIPPED_VAL_COS
    assert float(cos.mean()) > mean_pred + 0.05
    assert float(cos.mean()) == pytest.approx(model.report["val_bank_cos"], abs=2e-3)


def test_shipped_tpa_text_side_is_the_teachers():
    _shipped("tpa/tpa_lite.pt", "teacher/mini.pt")
    from oohmg_lite.teacher import load_teacher

    model = tpa.load_tpa()
    texts = ["a person with both arms raised", "squatting down"]
    assert torch.allclose(model.encode_text(texts), load_teacher("mini").encode_text(texts))


def test_load_tpa_refuses_a_missing_file(tmp_path):
    with pytest.raises(OohmgError):
        tpa.load_tpa(tmp_path / "nope.pt")


def test_unknown_config_name():
    with pytest.raises(OohmgError, match="unknown TPA config"):
        tpa.train_tpa("huge")


def test_shipped_tpa_was_distilled_from_the_shipped_teachers_image_tower():
    """A retrained image tower (or bank) makes TPA stale: retrain it (``python -m oohmg_lite train tpa``).
    A teacher whose text head alone was tuned (``teacher_train.tune_text``) does not: TPA's targets are
    the image tower's features, so the key recorded with TPA is that tower's, and a text-only change keeps it."""
    from oohmg_lite.teacher import load_teacher

    _shipped("tpa/tpa_lite.pt", "teacher/mini.pt", "bank/bank.npz")
    files = read_manifest()["files"]
    entry = files["tpa/tpa_lite.pt"]
    teacher = load_teacher("mini")
    assert entry["image_tower_key"] == tpa.image_tower_key(teacher)
    assert entry["bank_sha256"] == files["bank/bank.npz"]["sha256"]
    # the key is of the image side only: the text head moves the full key, not this one
    text_moved, image_moved = copy.deepcopy(teacher), copy.deepcopy(teacher)
    with torch.no_grad():
        text_moved.text_head.net[0].bias += 1.0
        image_moved.view_encoder.out[2].bias += 1.0
    assert tpa.image_tower_key(text_moved) == entry["image_tower_key"]
    assert tpa._teacher_key(text_moved) != tpa._teacher_key(teacher)
    assert tpa.image_tower_key(image_moved) != entry["image_tower_key"]
