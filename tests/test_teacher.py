"""The foundation model: interface, checkpoint safety, the training pipeline, and retrieval quality.

Interface tests run on the shipped mini teacher (``assets/teacher/mini.pt``) when it is in the manifest,
else on a quick-trained one. Quality tests need the shipped weights and pose bank.
"""
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from oohmg_lite.assets import read_manifest
from oohmg_lite.errors import OohmgError
from oohmg_lite import teacher as T

DATA = Path(__file__).parent / "data"
SHIPPED = T.CHECKPOINT in read_manifest()["files"] and T.BANK in read_manifest()["files"]
needs_shipped = pytest.mark.skipif(not SHIPPED, reason="assets/teacher/mini.pt and bank not shipped yet")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One quick training run (a few hundred poses, 40 steps) into a temporary folder."""
    from oohmg_lite.teacher_train import train_teacher

    d = tmp_path_factory.mktemp("teacher")
    report = train_teacher("lite", quick=True, out=d / "mini.pt", cache_dir=d / "cache", progress=False)
    return d, report


@pytest.fixture(scope="module")
def teacher(request):
    if SHIPPED:
        return T.load_teacher("mini")
    d, _ = request.getfixturevalue("quick_run")
    return T.load_teacher(checkpoint=d / "mini.pt")


def _views(n, size, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(n, 5, size, size, 3), dtype=np.uint8)


def test_shapes_and_normalisation(teacher):
    txt = teacher.encode_text(["arms up", "a person squatting down low", "kneel"])
    img = teacher.encode_images(_views(2, teacher.image_size))
    assert txt.shape == (3, teacher.dim) and img.shape == (2, teacher.dim)
    assert torch.allclose(txt.norm(dim=-1), torch.ones(3), atol=1e-5)
    assert torch.allclose(img.norm(dim=-1), torch.ones(2), atol=1e-5)
    # other image sizes are resized to the teacher's
    assert teacher.encode_images(_views(1, 2 * teacher.image_size)).shape == (1, teacher.dim)


def test_view_averaging(teacher):
    views = _views(1, teacher.image_size, seed=3)
    one = teacher.encode_images(views[:, :1])
    assert torch.allclose(teacher.encode_images(np.repeat(views[:, :1], 5, axis=1)), one, atol=1e-5)
    # the mean of the per-view unit features, renormalised
    per = torch.cat([teacher.encode_images(views[:, v:v + 1]) for v in range(5)])
    want = torch.nn.functional.normalize(per.mean(0, keepdim=True), dim=-1)
    assert torch.allclose(teacher.encode_images(views), want, atol=1e-4)
    assert (want - one).norm() > 1e-3


def test_deterministic_and_batch_independent(teacher):
    texts = ["lean back", "a person standing on one leg", "squat with both arms raised"]
    a = teacher.encode_text(texts)
    assert torch.equal(a, teacher.encode_text(texts))
    assert torch.allclose(a[1:2], teacher.encode_text(texts[1:2]), atol=1e-5)
    v = _views(3, teacher.image_size, seed=5)
    assert torch.allclose(teacher.encode_images(v)[2:], teacher.encode_images(v[2:]), atol=1e-5)


@pytest.mark.parametrize("bad", ["arms up", [], [""], ["   \n"], ["x" * (T.MAX_TEXT_CHARS + 1)], [3], None,
                                 ["a \udcff b"], ["\u200b"], ["\u200e \u200f"]])
def test_bad_texts(teacher, bad):
    with pytest.raises(OohmgError):
        teacher.encode_text(bad)


def test_library_texts_follow_the_cli_rules():
    with pytest.raises(OohmgError, match="not valid UTF-8"):
        T.check_texts(["ok", "a \udcff b"])      # what the command line makes of an invalid byte
    with pytest.raises(OohmgError, match="only invisible"):
        T.check_texts(["\u200b\u2060"])          # zero-width space and word joiner
    assert T.check_texts(["arms up \u200b"]) == ["arms up \u200b"]


def test_bad_images(teacher):
    with pytest.raises(OohmgError, match="uint8"):
        teacher.encode_images(np.zeros((1, 5, 64, 64, 3), np.float32))
    with pytest.raises(OohmgError, match="N, V, H, W, 3"):
        teacher.encode_images(np.zeros((5, 64, 64, 3), np.uint8))


def test_unknown_teacher():
    with pytest.raises(OohmgError, match="unknown teacher"):
        T.load_teacher("clip-large")


def test_tampered_checkpoint(tmp_path, monkeypatch, teacher):
    src = tmp_path / "src.pt"
    torch.save(teacher.state(), src)
    # a manifest-listed asset whose bytes changed: the hash check refuses it
    assets = tmp_path / "assets"
    (assets / "teacher").mkdir(parents=True)
    shutil.copy(src, assets / T.CHECKPOINT)
    monkeypatch.setenv("OOHMG_ASSETS", str(assets))
    from oohmg_lite.assets import register_asset
    register_asset(T.CHECKPOINT, made_by="test", licence="MIT")
    assert isinstance(T.load_mini(), T.MiniTeacher)
    blob = bytearray((assets / T.CHECKPOINT).read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (assets / T.CHECKPOINT).write_bytes(bytes(blob))
    with pytest.raises(OohmgError, match="sha256"):
        T.load_mini()
    # a file given by path, with its hash: refused too; garbage without a hash: cannot be loaded
    with pytest.raises(OohmgError, match="sha256"):
        T.load_mini(assets / T.CHECKPOINT, expected_sha256="0" * 64)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(OohmgError):
        T.load_teacher(checkpoint=junk)


def test_quick_training_loss_falls(quick_run):
    d, report = quick_run
    assert report["loss"]["last"] < 0.9 * report["loss"]["first"], report["loss"]
    assert (d / "mini.pt").exists() and (d / "bank.npz").exists()
    bank = T.load_bank(d / "bank.npz")
    assert bank.poses.shape[1:] == (24, 3) and bank.features.shape == (len(bank), 256)
    assert (bank.poses[:, 0] == 0).all()  # the bank holds root-identity poses only (TPA's input)
    # renders are cached: a second call of the renderer cache does not re-render
    from oohmg_lite.teacher_train import build_poses, render_cached, TeacherConfig
    poses, _ = build_poses(TeacherConfig.lite().quick())
    # the training renders (torch) and the bank's (pyrender, the reference its features come from)
    assert len(list((d / "cache").glob("renders_*_64px_torch.npy"))) == 1
    assert len(list((d / "cache").glob("renders_*_64px.npy"))) == 1
    assert render_cached(poses, 64, d / "cache", backend="torch").shape == (len(poses), 5, 64, 64, 3)
    assert len(list((d / "cache").glob("renders_*.npy"))) == 2
    with pytest.raises(OohmgError, match="unknown renderer"):
        render_cached(poses, 64, d / "cache", backend="opengl")


def test_mirror_pairs_are_exact_kept_together_and_batched():
    """Every non-mocap pose has its mirror in the set (a mirrored concept under the mirrored name), the
    held-out split never separates a pair, and symmetric poses get no partner to be a hard negative."""
    from oohmg_lite.skeleton import mirror_pose
    from oohmg_lite.teacher_train import TeacherConfig, _hard_partners, build_poses, split

    cfg = dataclasses.replace(TeacherConfig.quick(), n_per_concept=20)
    poses, labels, partner = build_poses(cfg, partners=True)
    has = np.flatnonzero(partner >= 0)
    assert len(has) >= len(poses) - cfg.n_mocap and (partner[partner[has]] == has).all()
    assert torch.equal(mirror_pose(poses[has]), poses[partner[has]])
    left = [i for i in has if labels[i] == "concept:left arm up"]
    assert left and all(labels[partner[i]] == "concept:right arm up" for i in left)
    train_idx, val_idx = split(cfg, len(poses), partner)
    assert len(np.intersect1d(train_idx, val_idx)) == 0 and len(train_idx) + len(val_idx) == len(poses)
    on_val = np.isin(np.arange(len(poses)), val_idx)
    assert (on_val[has] == on_val[partner[has]]).all()
    hard = _hard_partners(poses, partner)
    sym = [i for i in has if labels[i] == "concept:arms up"]
    assert sym and (hard[sym] == -1).mean() >= 0.5       # arms up is (nearly) its own mirror: no negative
    assert (hard[left] == partner[left]).all()           # left arm up vs right arm up: a negative
    no_pairs = dataclasses.replace(cfg, mirror_pairs=False)
    p2, _ = build_poses(no_pairs)
    assert len(poses) - cfg.n_mocap == 2 * (len(p2) - cfg.n_mocap)  # the mirrors double the rest


def test_original_pipeline_matches_render_then_encode(teacher):
    from oohmg_lite.captions import example_pose
    from oohmg_lite.render import Renderer

    poses = torch.stack([example_pose("arms up"), example_pose("squat")])
    f = teacher.original_pipeline(poses)
    g = teacher.encode_images(Renderer(teacher.image_size).render(poses, progress=False))
    assert f.shape == (2, teacher.dim) and torch.allclose(f, g, atol=1e-5)
    with pytest.raises(OohmgError, match="N, 24, 3"):
        teacher.original_pipeline(torch.zeros(2, 21, 3))


# ---------------------------------------------------------------------------------------------
# Quality of the shipped model
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bank():
    return T.load_bank()


@needs_shipped
def test_bank(bank, teacher):
    assert len(bank) >= 4000 and bank.features.shape == (len(bank), teacher.dim)
    concept = np.char.startswith(bank.labels.astype(str), "concept:")
    assert 0.2 < concept.mean() <= 0.5  # bodies in general, not the 26 concepts alone (teacher_train._bank_subset)
    assert torch.allclose(bank.features.norm(dim=-1), torch.ones(len(bank)), atol=2e-3)
    assert (bank.poses[:, 0] == 0).all()
    # the stored features are the original pipeline's (float16 storage)
    idx = torch.tensor([0, len(bank) // 2, len(bank) - 1])
    f = teacher.original_pipeline(bank.poses[idx])
    assert (f * bank.features[idx]).sum(-1).min() > 0.995


@needs_shipped
def test_held_out_caption_retrieval(teacher):
    """Fresh poses and captions drawn with unseen seeds: text->pose recall far above chance."""
    from oohmg_lite.captions import captions, concept_poses, random_pose_within_limits
    from oohmg_lite.skeleton import forward_kinematics
    from oohmg_lite.teacher_train import face_cameras, recall_at

    rng = np.random.default_rng(12345)
    cp, _ = concept_poses(4, rng)
    poses = torch.cat([face_cameras(cp), face_cameras(random_pose_within_limits(rng, 96))])
    texts = list(captions(forward_kinematics(poses), seed=98765))
    sim = teacher.encode_text(texts) @ teacher.original_pipeline(poses).T
    r = recall_at(sim)
    n = len(poses)  # 200: chance is R@1 0.005, R@5 0.025; the shipped model measured 0.380 / 0.855
    print(f"held-out N={n}: text->pose R@1 {r['R@1']:.3f} R@5 {r['R@5']:.3f}")  # (0.185 / 0.58 before text tuning)
    assert r["R@1"] > 0.25 and r["R@5"] > 0.70


@needs_shipped
def test_paraphrases(teacher, bank):
    """Free-form texts the captioner never writes: the best bank pose shows the named concept."""
    from oohmg_lite.captions import concepts
    from oohmg_lite.skeleton import forward_kinematics

    rows = [json.loads(l) for l in (DATA / "paraphrases.jsonl").read_text().splitlines() if l.strip()]
    top = bank.nearest(teacher.encode_text([r["text"] for r in rows]), k=1)[:, 0]
    shown = concepts(forward_kinematics(bank.poses[top]))
    hits = np.array([r["concept"] in s for r, s in zip(rows, shown)])
    per = {}
    for r, h in zip(rows, hits):
        per.setdefault(r["concept"], []).append(h)
    # chance: the mean over the file's texts of the share of bank poses showing the text's concept
    all_shown = concepts(forward_kinematics(bank.poses))
    chance = np.mean([np.mean([r["concept"] in s for s in all_shown]) for r in rows])
    print(f"paraphrase top-1 accuracy {hits.mean():.3f} (chance {chance:.3f});",
          {c: round(float(np.mean(v)), 2) for c, v in per.items()})
    # the shipped model measured 0.875 (49 of 56; 0.625 before text tuning) against a chance of 0.043
    assert hits.mean() > max(0.75, 8 * chance), (hits.mean(), chance)


def test_unit_features_is_the_one_feature_check():
    from oohmg_lite.teacher import unit_features
    f = unit_features(torch.tensor([[3.0, 4.0], [0.0, 2.0]]), n=2)
    assert torch.allclose(f, torch.tensor([[0.6, 0.8], [0.0, 1.0]]))
    for bad, msg in [(torch.zeros(0, 4), "non-empty"), (torch.zeros(3), r"\(N, D\)"), ([[1.0]], "list"),
                     (torch.tensor([[float("nan"), 1.0]]), "NaN"), (torch.tensor([[0.0, 0.0]]), "zero row")]:
        with pytest.raises(OohmgError, match=msg):
            unit_features(bad)
    with pytest.raises(OohmgError, match="expected 3"):
        unit_features(torch.ones(2, 4), n=3)


def test_token_branch_starts_at_the_pooled_head_and_reads_the_tokens():
    """A head with a ``TokenBranch`` computes, before tuning, exactly what the pooled head did (its output
    layer starts at zero); once the branch is non-zero, texts whose pooled MiniLM vectors nearly coincide
    (a sentence and its left/right mirror) get different features. ``SentenceEncoder.states`` pools to the
    vectors ``__call__`` gives."""
    texts = ["balancing on the left foot with the right leg lifted",
             "balancing on the right foot with the left leg lifted", "arms up"]
    enc = T.SentenceEncoder()
    states, mask, pooled = enc.states(texts)
    assert states.shape[:2] == mask.shape and states.shape[2] == T.SENTENCE_DIM
    assert mask.sum(1).tolist() == [int(m.sum()) for m in mask] and not mask[2].all()  # padded
    assert (states[~mask] == 0).all()
    assert torch.allclose(pooled, enc(texts), atol=1e-5)
    assert float(pooled[0] @ pooled[1]) > 0.99  # MiniLM's pooled vector hardly tells the two apart

    arch = T.MiniArch(dim=32, text_hidden=64, text_layers=1, token_width=32)
    plain, tok = T.TextHead(T.MiniArch(dim=32, text_hidden=64)).eval(), T.TextHead(arch).eval()
    tok.net.load_state_dict(plain.net.state_dict())
    with torch.no_grad():
        assert torch.equal(tok(pooled, states, mask), plain(pooled))
        torch.nn.init.normal_(tok.tokens.out[1].weight)
        f = torch.nn.functional.normalize(tok(pooled, states, mask), dim=-1)
        g = torch.nn.functional.normalize(plain(pooled), dim=-1)
    assert float(f[0] @ f[1]) < float(g[0] @ g[1]) - 0.001  # random branch: 0.998 against 0.99997
    with pytest.raises(OohmgError, match="token states"):
        tok(pooled)


@needs_shipped
def test_shipped_text_head_reads_the_tokens(teacher):
    """The shipped teacher was text-tuned with a token branch (``teacher_train.tune_text``): a sentence and its
    mirror are further apart than MiniLM's pooled vectors put them."""
    a, b = "balancing on the left foot with the right leg lifted", "balancing on the right foot with the left leg lifted"
    assert teacher.text_head.tokens is not None
    f = teacher.encode_text([a, b])
    e = T.SentenceEncoder()([a, b])
    print(f"mirror pair: teacher cos {float(f[0] @ f[1]):.4f}, MiniLM pooled cos {float(e[0] @ e[1]):.4f}")
    assert float(f[0] @ f[1]) < 0.9  # measured 0.775 (MiniLM pooled: 0.998)


def test_token_state_cache_round_trip(tmp_path):
    """The text-tuning stage's cache: every text's tokens stored one after another in float16, found again
    by ``gather_states`` in any order, padded, and read back from disk on a second call (no half file)."""
    from oohmg_lite.teacher_train import gather_states, token_state_cache

    texts = ["arms up", "a person kneeling on the left knee with both hands on the head", "squat"]
    states, offsets = token_state_cache(texts, tmp_path, chunk=2, progress=False)
    direct = T.token_states(T.SentenceEncoder.model(), texts)
    assert offsets[0] == 0 and (np.diff(offsets) == [len(x) for x in direct]).all()
    h, mask = gather_states(states, offsets, torch.tensor([2, 0, 1, 1]))
    for k, i in enumerate([2, 0, 1, 1]):
        n = len(direct[i])
        assert mask[k].sum() == n and not mask[k, n:].any()
        assert torch.allclose(h[k, :n], direct[i], atol=2e-3) and (h[k, n:] == 0).all()
    names = [p.name for p in tmp_path.iterdir()]
    assert len(names) == 2 and not any("partial" in n for n in names), names
    again, offsets2 = token_state_cache(texts, tmp_path, progress=False)
    assert np.array_equal(offsets, offsets2) and np.array_equal(np.asarray(states), np.asarray(again))


def test_token_cache_is_bounded(monkeypatch):
    """Token states are ~25x a pooled vector: ``SentenceEncoder.states`` keeps only the most recent texts,
    and a text evicted and asked again gives the same states."""
    monkeypatch.setattr(T, "TOKEN_CACHE_SIZE", 3)
    enc = T.SentenceEncoder()
    first, _, _ = enc.states(["arms up"])
    enc.states(["a squat", "a lunge", "kneeling", "arms up", "arms up"])
    assert len(enc.token_cache) == 3 and list(enc.token_cache)[-1] == "arms up"
    enc.states(["sitting", "lying", "waving"])
    assert "arms up" not in enc.token_cache
    again, _, _ = enc.states(["arms up"])
    assert torch.equal(first, again)
