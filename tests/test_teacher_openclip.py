"""The open_clip adapter of ``teacher.py`` (a real CLIP as the foundation model), with RANDOM weights.

open_clip needs torchvision, which the kit's main venv cannot hold (see scripts/setup_openclip_venv.sh),
so these tests run inside ``.venv-openclip``. From the main venv this file re-runs itself there in a
subprocess when that venv exists, and skips, naming the setup script, when it does not. No weights are
downloaded: the architecture is built with ``pretrained=None``.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
VENV_PY = ROOT / ".venv-openclip" / "bin" / "python"

try:
    import open_clip  # noqa: F401
    HAVE_OPEN_CLIP = True
except Exception:  # ImportError, or torchvision failing to import beside this torch
    HAVE_OPEN_CLIP = False


@pytest.mark.skipif(HAVE_OPEN_CLIP, reason="open_clip is importable here: the tests below run directly")
def test_in_openclip_venv():
    if not VENV_PY.exists():
        pytest.skip("no .venv-openclip: make it with `bash scripts/setup_openclip_venv.sh` (about 6 GB)")
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([str(VENV_PY), "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert " passed" in r.stdout and "failed" not in r.stdout


needs_open_clip = pytest.mark.skipif(not HAVE_OPEN_CLIP, reason="runs inside .venv-openclip (see above)")


@pytest.fixture(scope="module")
def vits32():
    """The smallest registered open_clip ViT (ViT-S-32), random weights, wrapped by the kit's adapter."""
    import open_clip
    import torch

    from oohmg_lite.teacher import OpenClipTeacher

    torch.manual_seed(0)
    model = open_clip.create_model("ViT-S-32", pretrained=None)
    return OpenClipTeacher(model, open_clip.get_tokenizer("ViT-S-32"), name="openclip:ViT-S-32/random")


@needs_open_clip
def test_tokenizer_is_bundled_and_offline():
    import open_clip

    tok = open_clip.get_tokenizer("ViT-S-32")
    ids = tok(["a person raising both arms", "squat"])
    assert tuple(ids.shape) == (2, 77)
    # start-of-text, some words, end-of-text, then zero padding
    assert int(ids[0, 0]) == 49406 and 49407 in ids[0].tolist() and int(ids[1, -1]) == 0
    assert (ids[0] != 0).sum() > (ids[1] != 0).sum()


@needs_open_clip
def test_shapes_and_normalisation(vits32):
    import numpy as np
    import torch

    t = vits32
    assert t.image_size == 224 and t.dim == 384
    txt = t.encode_text(["arms up", "a person kneeling on the floor", "squat"])
    assert txt.shape == (3, 384)
    assert torch.allclose(txt.norm(dim=-1), torch.ones(3), atol=1e-5)
    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 256, size=(2, 5, 64, 64, 3), dtype=np.uint8)
    f = t.encode_images(imgs)
    assert f.shape == (2, 384)
    assert torch.allclose(f.norm(dim=-1), torch.ones(2), atol=1e-5)


@needs_open_clip
def test_preprocessing_resizes_and_uses_clip_mean_std(vits32):
    import torch
    from open_clip.constants import OPENAI_DATASET_MEAN, OPENAI_DATASET_STD

    grey = torch.full((1, 64, 64, 3), 128, dtype=torch.uint8)
    x = vits32.preprocess(grey)
    assert x.shape == (1, 3, 224, 224)
    want = (128 / 255 - torch.tensor(OPENAI_DATASET_MEAN)) / torch.tensor(OPENAI_DATASET_STD)
    assert torch.allclose(x[0, :, 100, 100], want, atol=1e-4)


@needs_open_clip
def test_views_are_encoded_separately_then_averaged(vits32):
    import numpy as np
    import torch
    import torch.nn.functional as F

    rng = np.random.default_rng(1)
    views = rng.integers(0, 256, size=(1, 5, 224, 224, 3), dtype=np.uint8)
    got = vits32.encode_images(views)
    # by hand: each view alone through the model, unit-normalised, averaged, normalised
    with torch.no_grad():
        per = [F.normalize(vits32.model.encode_image(vits32.preprocess(torch.from_numpy(views[0, v:v + 1]))),
                           dim=-1) for v in range(5)]
    want = F.normalize(torch.cat(per).mean(0, keepdim=True), dim=-1)
    assert torch.allclose(got, want, atol=1e-5)
    # five identical views give that view's own feature
    same = np.repeat(views[:, :1], 5, axis=1)
    assert torch.allclose(vits32.encode_images(same), vits32.encode_images(views[:, :1]), atol=1e-5)
    # and the views matter: the average differs from any single view
    assert (got - per[0]).norm() > 1e-3


@needs_open_clip
def test_load_from_local_file_and_missing_weights(tmp_path, vits32):
    import torch

    from oohmg_lite.errors import OohmgError
    from oohmg_lite.teacher import load_openclip

    ckpt = tmp_path / "vits32_random.pt"
    torch.save(vits32.model.state_dict(), ckpt)
    t = load_openclip(f"ViT-S-32/{ckpt}")
    a, b = t.encode_text(["lean back"]), vits32.encode_text(["lean back"])
    assert torch.allclose(a, b, atol=1e-5)
    # a registered tag whose weights are not cached: a clear error, no download attempt
    with pytest.raises(OohmgError, match="not on this machine"):
        load_openclip("ViT-B-32/openai", cache_dir=str(tmp_path / "empty"))
    with pytest.raises(OohmgError, match="no pretrained tag"):
        load_openclip("ViT-B-32/not-a-tag")
    with pytest.raises(OohmgError, match="ARCH/TAG"):
        load_openclip("ViT-B-32")


@needs_open_clip
def test_original_pipeline_renders_at_the_models_size(vits32):
    import torch

    from oohmg_lite.captions import example_pose
    from oohmg_lite.render import Renderer

    pose = example_pose("arms up")[None]
    f = vits32.original_pipeline(pose)
    g = vits32.encode_images(Renderer(224).render(pose, progress=False))
    assert f.shape == (1, 384) and torch.allclose(f, g, atol=1e-5)
