"""The transformers CLIP teacher (``teacher_hf.py``), on a tiny CLIP with RANDOM weights built here.

No weights are shipped or downloaded: ``save_tiny_random_clip`` writes a 2-layer CLIP, its byte-level BPE
tokenizer and its image-processor config into a temporary folder, and everything loads from there with
``local_files_only``. Random weights test the plumbing (loading, preprocessing, shapes, batching, the
downstream stages), not CLIP's knowledge: no number here says anything about real CLIP.
"""
import dataclasses
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from oohmg_lite import teacher_hf
from oohmg_lite.errors import OohmgError
from oohmg_lite.teacher import Bank, load_bank, load_teacher

TEXTS = ["arms up", "a person kneeling on the floor with both hands on the knees", "squat", "hands on the hips",
         "a person kicking with the left leg"]
# CLIPImageProcessor resizes in PIL (uint8 after each of its two passes); the kit in torch, the same way.
# Measured: at most 2 uint8 levels apart, 0.03% of pixels off by more than 1. In normalised units (/255/std):
PIXEL_ATOL = 2.5 / 255 / min(teacher_hf.CLIP_STD)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return teacher_hf.save_tiny_random_clip(tmp_path_factory.mktemp("tiny_clip"), seed=0)


@pytest.fixture(scope="module")
def teacher(folder):
    return load_teacher(f"hf:{folder}")


@pytest.fixture(scope="module")
def small_bank(teacher, tmp_path_factory):
    """24 shipped bank poses with this teacher's features (renders at its 32 px input)."""
    shipped = load_bank()
    rows = torch.linspace(0, len(shipped) - 1, 24).long()
    sub = Bank(shipped.poses[rows], shipped.features[rows], shipped.labels[rows.numpy()], shipped.teacher)
    out = tmp_path_factory.mktemp("banks") / "small.npz"
    return teacher_hf.rebuild_bank(teacher, out, bank=sub), out


def _raw_image_features(teacher, pixel_values):
    with torch.no_grad():
        return teacher_hf._pooled(teacher.model.get_image_features(pixel_values=pixel_values))


def _processor(folder, **kw):
    from transformers import AutoImageProcessor
    return AutoImageProcessor.from_pretrained(folder, local_files_only=True, **kw)


# ------------------------------------------------------------------------------------------------ loading

def test_tiny_folder_loads_like_a_saved_clip(folder, teacher):
    assert {"config.json", "model.safetensors", "preprocessor_config.json", "vocab.json", "merges.txt"} <= set(
        os.listdir(folder))
    assert isinstance(teacher, teacher_hf.HFClipTeacher) and teacher.name == f"hf:{folder}"
    assert (teacher.dim, teacher.image_size, teacher.max_tokens) == (16, 32, 77)
    assert load_teacher(f"hf:{folder}") is teacher  # cached per name, as every teacher
    ids = teacher.tokens(["arms up"])["input_ids"][0].tolist()
    assert ids[0] == 512 and ids[-1] == 513 and len(ids) == 2 + len("arms up") - 1  # bos, one token a byte, eos
    assert not any(p.requires_grad for p in teacher.parameters()) and not teacher.model.training


def test_hub_cache_layout(folder, teacher, tmp_path):
    """A repository id resolves to its snapshot in the hub cache (models--OWNER--NAME/snapshots/REV)."""
    repo = tmp_path / "models--kit--tiny-clip"
    shutil.copytree(folder, repo / "snapshots" / "0123abcd")
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text("0123abcd")
    t = teacher_hf.load_hf_clip("kit/tiny-clip", device="cpu", cache_dir=tmp_path)
    assert t.name == "hf:kit/tiny-clip"
    assert torch.allclose(t.encode_text(TEXTS), teacher.encode_text(TEXTS), atol=1e-6)


def test_missing_weights_are_one_clear_line(folder, tmp_path):
    def message(fn):
        with pytest.raises(OohmgError) as e:
            fn()
        assert "\n" not in str(e.value)
        return str(e.value)

    m = message(lambda: load_teacher("hf:/no/such/clip"))
    assert "/no/such/clip" in m and "does not exist" in m
    m = message(lambda: teacher_hf.load_hf_clip("openai/clip-vit-base-patch32", cache_dir=tmp_path))
    assert str(tmp_path) in m and "never downloads" in m and "hf:/path/to/folder" in m
    assert "CLIPModel.from_pretrained('openai/clip-vit-base-patch32')" in m
    (tmp_path / "empty").mkdir()
    assert "no config.json" in message(lambda: teacher_hf.load_hf_clip(str(tmp_path / "empty")))
    partial = tmp_path / "no_weights"
    partial.mkdir()
    shutil.copy(folder / "config.json", partial)
    m = message(lambda: teacher_hf.load_hf_clip(str(partial)))
    assert "cannot be loaded" in m and "fetch them once" in m
    other = tmp_path / "bert"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"model_type": "bert"}))
    assert "'bert' model" in message(lambda: teacher_hf.load_hf_clip(str(other)))
    assert "hf:PATH_OR_NAME" in message(lambda: load_teacher("clip"))


# ------------------------------------------------------------------------------------------------ text

def test_text_shapes_normalisation_batching(teacher):
    f = teacher.encode_text(TEXTS)
    assert f.shape == (5, 16) and f.dtype == torch.float32
    assert torch.allclose(f.norm(dim=-1), torch.ones(5), atol=1e-5)
    with torch.no_grad():  # the model's own features, unnormalised: the normalisation is not a no-op
        raw = teacher_hf._pooled(teacher.model.get_text_features(**teacher.tokens(TEXTS)))
    assert (raw.norm(dim=-1) - 1).abs().max() > 0.05
    assert torch.allclose(f, F.normalize(raw, dim=-1), atol=1e-5)
    one_by_one = torch.cat([teacher.encode_text([t]) for t in TEXTS])  # no padding at all
    assert torch.allclose(f, one_by_one, atol=1e-5)
    long = teacher.encode_text(["a person " * 60])  # 540 characters, past CLIP's 77 tokens: truncated
    assert long.shape == (1, 16)


# ------------------------------------------------------------------------------------------------ images

@pytest.mark.parametrize("hw", [(45, 37), (20, 30), (80, 64)])
def test_preprocessing_is_clips(folder, teacher, hw):
    """The torch preprocessing equals transformers' CLIPImageProcessor on the same uint8 images: the folder's
    (resize 32, crop 32) and one that resizes to 40 then crops 32 (both steps visible)."""
    rng = np.random.default_rng(hw[0])
    images = rng.integers(0, 256, size=(4, *hw, 3), dtype=np.uint8)
    custom = {"size": {"shortest_edge": 40}, "crop_size": {"height": 32, "width": 32}}
    for pp, proc in ((teacher.preprocess, _processor(folder)),
                     (teacher_hf.ClipPreprocess.from_config(custom), _processor(folder, **custom))):
        ref = proc(images=list(images), return_tensors="pt")["pixel_values"]
        got = pp(torch.from_numpy(images))
        assert got.shape == ref.shape == (4, 3, 32, 32)
        d = (got - ref).abs()
        assert d.max() <= PIXEL_ATOL and d.mean() < 2e-3, (float(d.max()), float(d.mean()))
    # the comparison can fail: a plain square resize without CLIP's crop is far off
    naive = F.interpolate(torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255, size=(32, 32),
                          mode="bilinear", antialias=True)
    mean, std = (torch.tensor(v).view(1, 3, 1, 1) for v in (teacher_hf.CLIP_MEAN, teacher_hf.CLIP_STD))
    naive = (naive - mean) / std
    assert (naive - ref).abs().mean() > 0.2  # 0.5-1.0 measured; the kit's is under 2e-3


def test_preprocess_config_spellings():
    legacy = teacher_hf.ClipPreprocess.from_config({"size": 224, "crop_size": 224, "resample": 3,
                                                     "image_mean": [0.5] * 3, "image_std": [0.25] * 3})
    assert (legacy.resize, legacy.crop, legacy.mean, legacy.std, legacy.resample) == (
        224, (224, 224), (0.5,) * 3, (0.25,) * 3, "bicubic")
    default = teacher_hf.ClipPreprocess.from_config({}, default_size=336)
    assert (default.resize, default.crop, default.mean) == (336, (336, 336), teacher_hf.CLIP_MEAN)
    assert default.output_size(400, 500) == (336, 420) and default.output_size(500, 400) == (420, 336)


def test_image_features_average_the_views(folder, teacher):
    """encode_images = CLIP's image features of each view (processed by CLIPImageProcessor), each unit,
    averaged over the 5 views, renormalised; independent of the batch size."""
    rng = np.random.default_rng(1)
    images = rng.integers(0, 256, size=(3, 5, 45, 37, 3), dtype=np.uint8)
    f = teacher.encode_images(images)
    assert f.shape == (3, 16) and torch.allclose(f.norm(dim=-1), torch.ones(3), atol=1e-5)
    pix = _processor(folder)(images=list(images.reshape(15, 45, 37, 3)), return_tensors="pt")["pixel_values"]
    per_view = F.normalize(_raw_image_features(teacher, pix), dim=-1).reshape(3, 5, 16)
    expected = F.normalize(per_view.mean(1), dim=-1)
    assert F.cosine_similarity(f, expected).min() > 0.9999
    first_view_only = per_view[:, 0]
    assert F.cosine_similarity(f, first_view_only).max() < 0.9999  # the mean is not any one view
    teacher.batch_size = 5  # one pose per chunk
    try:
        small = teacher.encode_images(images)
    finally:
        teacher.batch_size = 128
    assert torch.allclose(f, small, atol=1e-5)


def test_devices(folder, teacher):
    """CPU always; CUDA too where there is one (same features to float tolerance)."""
    x = np.random.default_rng(2).integers(0, 256, size=(2, 5, 32, 32, 3), dtype=np.uint8)
    cpu = teacher_hf.load_hf_clip(str(folder), device="cpu")
    assert cpu.device.type == "cpu" and torch.allclose(cpu.encode_images(x), teacher.encode_images(x), atol=1e-6)
    if torch.cuda.is_available():
        gpu = teacher_hf.load_hf_clip(str(folder), device="cuda")
        assert gpu.device.type == "cuda"
        assert torch.allclose(gpu.encode_images(x), cpu.encode_images(x), atol=1e-4)
        assert torch.allclose(gpu.encode_text(TEXTS), cpu.encode_text(TEXTS), atol=1e-4)


# ------------------------------------------------------------------------------------------------ downstream

def test_original_pipeline_and_bank(teacher, small_bank, monkeypatch, tmp_path):
    from oohmg_lite.render import Renderer

    bank, path = small_bank
    poses = bank.poses[:3]
    f = teacher.original_pipeline(poses)
    assert f.shape == (3, 16) and torch.allclose(f.norm(dim=-1), torch.ones(3), atol=1e-5)
    assert torch.allclose(f, teacher.encode_images(Renderer(32).render(poses)), atol=1e-5)
    assert torch.allclose(bank.features[:3], f, atol=1e-5)
    again = load_bank(path)
    assert again.teacher == teacher.name and len(again) == 24
    assert torch.equal(again.features, bank.features) and torch.equal(again.poses, bank.poses)
    # teacher_bank: a missing bank says how to build it; a built one is found by the teacher's name
    monkeypatch.setenv("OOHMG_BANK_DIR", str(tmp_path))
    with pytest.raises(OohmgError, match=f"train tpa --teacher {teacher.name}"):
        teacher_hf.teacher_bank(teacher.name)
    shutil.copy(path, teacher_hf.bank_path(teacher.name))
    assert torch.equal(teacher_hf.teacher_bank(teacher.name).features, bank.features)
    assert teacher_hf.teacher_bank("mini").teacher == "mini"


def test_rebuild_bank_resumes(teacher, small_bank, monkeypatch, tmp_path):
    """An interrupted rebuild keeps its finished chunks and renders only the rest when run again."""
    bank, _ = small_bank
    sub = Bank(bank.poses[:16], bank.features[:16], bank.labels[:16])
    calls, real = [], teacher.original_pipeline

    def interrupted(poses, **kw):
        calls.append(len(poses))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(poses, **kw)

    monkeypatch.setattr(teacher, "original_pipeline", interrupted)
    with pytest.raises(KeyboardInterrupt):
        teacher_hf.rebuild_bank(teacher, tmp_path / "b.npz", bank=sub, chunk=8)
    assert (tmp_path / "b.partial.npz").exists() and not (tmp_path / "b.npz").exists()
    calls.clear()
    done = teacher_hf.rebuild_bank(teacher, tmp_path / "b.npz", bank=sub, chunk=8)
    assert calls == [8] and not (tmp_path / "b.partial.npz").exists()
    assert torch.allclose(done.features, bank.features[:16], atol=1e-5)


def test_two_step_tpa_distillation_then_generator_and_metric(teacher, small_bank, tmp_path, one_thread):
    from oohmg_lite import tpa
    from oohmg_lite.eval import metrics
    from oohmg_lite.text2pose import Text2PoseConfig, train_text2pose

    bank, _ = small_bank
    cfg = dataclasses.replace(tpa.TPAConfig.quick(), steps=2, n_prior=4, n_perturbed=4, teacher=teacher.name)
    model = tpa.train_tpa(cfg, bank=bank, progress=False, out=tmp_path / "tpa.pt", cache_dir=tmp_path)
    assert model.dim == 16 and len(model.history["loss"]) == 2 and np.isfinite(model.history["loss"]).all()
    d = model.report["data"]
    assert d["bank_train"] + d["bank_val"] == 24 and d["new_train"] + d["new_val"] == 8
    assert torch.allclose(model.encode_text(TEXTS[:2]), teacher.encode_text(TEXTS[:2]))  # the teacher's text side
    pose_feats = model.encode_pose(bank.poses[:3])
    assert pose_feats.shape == (3, 16) and torch.allclose(pose_feats.norm(dim=-1), torch.ones(3), atol=1e-5)
    again = tpa.load_tpa(tmp_path / "tpa.pt", teacher=teacher)
    assert again.config.teacher == teacher.name and torch.allclose(again.encode_pose(bank.poses[:3]), pose_feats)
    # the generator and the CLIP-score metric take it unchanged
    gcfg = dataclasses.replace(Text2PoseConfig.quick(), iters_per_epoch=2)
    gen = train_text2pose(gcfg, tpa=model, bank=bank, progress=False, evaluate=False, cache_dir=tmp_path)
    poses = gen.generate(TEXTS[:2])
    assert poses.shape == (2, 24, 3) and torch.isfinite(poses).all()
    score = metrics.teacher_score(TEXTS[:2], poses, teacher)
    manual = (teacher.encode_text(TEXTS[:2]) * teacher.original_pipeline(poses)).sum(-1)
    assert torch.allclose(score.per_item, manual, atol=1e-5) and -1 <= score.mean <= 1


def test_cli_errors(teacher, monkeypatch, tmp_path, capsys):
    """The CLI's one-line errors (in-process: the subprocess path is the test below)."""
    from oohmg_lite.cli import main

    monkeypatch.setenv("OOHMG_BANK_DIR", str(tmp_path))
    name = teacher.name
    for args, needle in ((["retrieve", "--teacher", "hf:/no/such/clip", "arms up"], "does not exist"),
                         (["retrieve", "--teacher", name, "arms up"], f"train tpa --teacher {name}"),
                         (["train", "prior", "--teacher", name], "--teacher works with `train tpa`")):
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


@pytest.mark.slow
def test_cli_teacher_hf(teacher, small_bank, tmp_path):
    """``retrieve --teacher hf:...`` and ``train tpa --teacher hf:...`` as a user runs them."""
    bank, path = small_bank
    (tmp_path / "banks").mkdir()
    shutil.copy(path, tmp_path / "banks" / teacher_hf.bank_path(teacher.name).name)
    env = {**os.environ, "OOHMG_BANK_DIR": str(tmp_path / "banks"), "OMP_NUM_THREADS": "1"}

    def run(*args):
        return subprocess.run([sys.executable, "-m", "oohmg_lite", *args], capture_output=True, text=True,
                              timeout=300, env=env)

    out = run("retrieve", "--teacher", teacher.name, "--jsonl", *TEXTS[:2])
    assert out.returncode == 0, out.stderr[-2000:]
    recs = [json.loads(line) for line in out.stdout.splitlines()]
    scores = teacher.encode_text(TEXTS[:2]) @ bank.features.T
    assert [r["text"] for r in recs] == TEXTS[:2]
    assert [r["score"] for r in recs] == pytest.approx(scores.max(-1).values.tolist(), abs=2e-4)

    out = run("train", "tpa", "--teacher", teacher.name, "--quick", "--out", str(tmp_path / "t.pt"))
    assert out.returncode == 0, out.stderr[-2000:]
    from oohmg_lite.tpa import load_tpa
    trained = load_tpa(tmp_path / "t.pt", teacher=teacher)
    assert trained.dim == 16 and trained.config.teacher == teacher.name
    assert trained.report["data"]["bank_train"] + trained.report["data"]["bank_val"] == 24  # the teacher's bank
