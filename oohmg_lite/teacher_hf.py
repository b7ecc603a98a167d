"""A real CLIP as the teacher, through Hugging Face ``transformers``: ``load_teacher("hf:PATH_OR_NAME")``.

The paper's foundation model is CLIP (supplementary Sec. 1). Most people who have CLIP weights on disk
have them as a ``transformers.CLIPModel``: a folder made by ``save_pretrained`` or the Hugging Face hub
cache (``openai/clip-vit-base-patch32`` and the like). ``transformers`` is a dependency of the kit and needs
no torchvision, so this path runs in the kit's own environment (``openclip:`` needs a second one).

* Loading is local only (``local_files_only=True``): a folder, or the snapshot of a repository id in the hub
  cache. Nothing is downloaded; missing weights are one ``OohmgError`` naming where the kit looked.
* Images get CLIP's own preprocessing (``ClipPreprocess``): resize the shortest side (bicubic), centre crop,
  scale to [0, 1], CLIP mean/std; sizes, mean and std from the folder's ``preprocessor_config.json``,
  else CLIP's defaults. Done in torch on uint8 renders, so it runs batched on the GPU too; it matches
  ``transformers.CLIPImageProcessor`` to within PIL's rounding (``tests/test_teacher_hf.py``).
* The original pipeline is the ``Teacher`` interface's: 5 views rendered at the model's input size, each
  encoded, the unit features averaged, the mean L2-normalised.

Everything downstream was built on the mini teacher's bank, so another teacher needs its own:
``teacher_bank(name, build=True)`` re-encodes the shipped bank's poses through this teacher's original
pipeline into ``runs/banks/``. ``python -m oohmg_lite train tpa --teacher hf:...`` does that and then
distils TPA from it. ``save_tiny_random_clip(folder)`` writes a tiny random CLIP (weights, tokenizer,
image processor) for tests and notebooks that must run offline: it shows the plumbing, not CLIP's skill.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .assets import REPO_ROOT, atomic_write
from .errors import OohmgError
from .teacher import Bank, Teacher, load_bank
from .train import resolve_device

PREFIX = "hf:"
# CLIP's defaults (OpenAI's training statistics; transformers' OPENAI_CLIP_MEAN / OPENAI_CLIP_STD)
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
GET_WEIGHTS = ("fetch them once where there is network (python -c \"from transformers import CLIPModel, "
               "CLIPProcessor; CLIPModel.from_pretrained('{n}'); CLIPProcessor.from_pretrained('{n}')\", or "
               "`hf download {n}`) and copy ~/.cache/huggingface here, or pass a folder: hf:/path/to/folder")


# ------------------------------------------------------------------------------------------------
# CLIP's image preprocessing, in torch
# ------------------------------------------------------------------------------------------------

_RESAMPLE = {0: "nearest", 2: "bilinear", 3: "bicubic"}  # PIL's codes, as image processors store them


@dataclass
class ClipPreprocess:
    """What ``CLIPImageProcessor`` does to an image, as numbers: ``resize`` (shortest side, or ``(h, w)``),
    ``crop`` ``(h, w)`` (centre), ``rescale`` (uint8 -> [0, 1]), ``mean`` / ``std`` per channel."""
    resize: int | tuple[int, int] | None = 224
    crop: tuple[int, int] | None = (224, 224)
    mean: tuple[float, ...] = CLIP_MEAN
    std: tuple[float, ...] = CLIP_STD
    rescale: float = 1 / 255
    resample: str = "bicubic"

    @classmethod
    def from_config(cls, cfg: dict, default_size: int = 224) -> "ClipPreprocess":
        """From a ``preprocessor_config.json`` dict (sizes as ints, the old spelling, or dicts); missing keys
        are CLIP's defaults, at ``default_size`` (the model's input)."""
        size, crop = cfg.get("size", default_size), cfg.get("crop_size", default_size)
        if isinstance(size, dict):
            size = size.get("shortest_edge") or (size["height"], size["width"])
        crop = (crop["height"], crop["width"]) if isinstance(crop, dict) else (int(crop), int(crop))
        norm = cfg.get("do_normalize", True)
        return cls(resize=size if cfg.get("do_resize", True) else None,
                   crop=crop if cfg.get("do_center_crop", True) else None,
                   mean=tuple(cfg.get("image_mean", CLIP_MEAN)) if norm else (0.0, 0.0, 0.0),
                   std=tuple(cfg.get("image_std", CLIP_STD)) if norm else (1.0, 1.0, 1.0),
                   rescale=float(cfg.get("rescale_factor", 1 / 255)) if cfg.get("do_rescale", True) else 1.0,
                   resample=_RESAMPLE.get(cfg.get("resample", 3), "bicubic"))

    def output_size(self, h: int, w: int) -> tuple[int, int]:
        """The resized ``(h, w)``: shortest side to ``resize``, the other scaled and truncated (as HF does)."""
        if self.resize is None:
            return h, w
        if isinstance(self.resize, tuple):
            return self.resize
        s = self.resize
        return (s, int(s * w / h)) if h <= w else (int(s * h / w), s)

    def _resize(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        if tuple(x.shape[-2:]) == tuple(size):
            return x
        if self.resample == "nearest":
            return F.interpolate(x, size=size, mode="nearest")
        x = F.interpolate(x, size=size, mode=self.resample, antialias=True, align_corners=False)
        return x.round_().clamp_(0, 255)

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 ``(B, H, W, 3)`` -> float ``(B, 3, h, w)``, the model's ``pixel_values``."""
        x = images.permute(0, 3, 1, 2).float()
        size = self.output_size(*x.shape[-2:])
        if size != tuple(x.shape[-2:]):
            # PIL's way: the width first, then the height, each pass rounded to uint8 (clipping bicubic's
            # overshoot); torch's antialiased kernels are PIL's (bicubic with a = -0.5)
            for step in ((x.shape[-2], size[1]), size):
                x = self._resize(x, step)
        if self.crop is not None:
            (h, w), (ch, cw) = x.shape[-2:], self.crop
            if ch > h or cw > w:
                raise OohmgError(f"the image processor crops {ch}x{cw} from a {h}x{w} image: resize first")
            top, left = (h - ch) // 2, (w - cw) // 2
            x = x[..., top:top + ch, left:left + cw]
        mean = torch.tensor(self.mean, device=x.device).view(1, -1, 1, 1)
        std = torch.tensor(self.std, device=x.device).view(1, -1, 1, 1)
        return (x * self.rescale - mean) / std


# ------------------------------------------------------------------------------------------------
# The teacher
# ------------------------------------------------------------------------------------------------

def _pooled(out) -> torch.Tensor:
    """transformers 4 returns the projected features; 5 a model output whose pooler_output holds them."""
    return out if isinstance(out, torch.Tensor) else out.pooler_output


class HFClipTeacher(nn.Module, Teacher):
    """A ``transformers.CLIPModel`` behind the ``Teacher`` interface (an ``nn.Module``, so that caches keyed
    by ``tpa._teacher_key`` follow its weights). ``image_size``: the crop, i.e. the model's input."""

    def __init__(self, model, tokenizer, preprocess: ClipPreprocess, name: str = "hf", batch_size: int = 128):
        nn.Module.__init__(self)
        self.model = model.eval().requires_grad_(False)
        self.tokenizer, self.preprocess = tokenizer, preprocess
        self.name, self.batch_size = name, batch_size
        self.dim = int(model.config.projection_dim)
        self.image_size = int(preprocess.crop[0] if preprocess.crop else model.config.vision_config.image_size)
        self.max_tokens = int(model.config.text_config.max_position_embeddings)

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def tokens(self, texts: list[str]) -> dict:
        """CLIP's tokens, padded to the longest text, truncated at the model's 77 (or fewer) positions."""
        t = self.tokenizer(texts, padding=True, truncation=True, max_length=self.max_tokens, return_tensors="pt")
        return {k: t[k].to(self.device) for k in ("input_ids", "attention_mask") if k in t}

    def pixel_values(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 ``(B, H, W, 3)`` -> ``(B, 3, S, S)`` on the model's device, CLIP-preprocessed."""
        return self.preprocess(images.to(self.device)).to(next(self.model.parameters()).dtype)

    def _text(self, texts):
        return _pooled(self.model.get_text_features(**self.tokens(texts))).float().cpu()

    def _views(self, images):
        return _pooled(self.model.get_image_features(pixel_values=self.pixel_values(images))).float().cpu()


def resolve(spec: str, cache_dir: str | os.PathLike | None = None) -> Path:
    """``PATH_OR_NAME`` -> the local folder holding the model, or OohmgError saying where the kit looked.

    A folder is used as is; otherwise ``spec`` is a repository id looked up in the hub cache (``cache_dir``,
    else ``$HF_HUB_CACHE`` / ``$HF_HOME/hub`` / ``~/.cache/huggingface/hub``), never on the network.
    """
    if not spec:
        raise OohmgError("hf teacher spec is empty: use 'hf:/path/to/folder' or 'hf:openai/clip-vit-base-patch32'")
    folder = Path(spec).expanduser()
    if folder.is_dir():
        if not (folder / "config.json").is_file():
            raise OohmgError(f"{folder} has no config.json: not a saved transformers model (make one with "
                             f"CLIPModel.save_pretrained and the processor's save_pretrained)")
        return folder
    looks_like_path = spec.startswith(("/", ".", "~")) or os.sep + os.sep in spec or spec.count("/") > 1
    if looks_like_path:
        raise OohmgError(f"no CLIP model at hf:{spec}: folder {folder} does not exist")
    from huggingface_hub import constants, try_to_load_from_cache
    cache = str(cache_dir or constants.HF_HUB_CACHE)
    got = None
    try:
        got = try_to_load_from_cache(spec, "config.json", cache_dir=cache)
    except ValueError:  # not a valid repository id either
        pass
    if isinstance(got, str) and os.path.isfile(got):
        return Path(got).parent
    raise OohmgError(f"no CLIP weights for hf:{spec} on this machine (looked for a folder {folder} and for "
                     f"{spec} in the Hugging Face cache {cache}); the kit never downloads: "
                     + GET_WEIGHTS.format(n=spec))


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise OohmgError(f"cannot read {path}: {str(e).splitlines()[0][:200]}") from None


def load_hf_clip(spec: str, device: str = "auto", cache_dir: str | os.PathLike | None = None,
                 batch_size: int = 128) -> HFClipTeacher:
    """``PATH_OR_NAME`` (a folder, or a repository id in the local hub cache) -> a frozen ``HFClipTeacher``.

    device: ``"auto"`` (CUDA when present), ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
    """
    # Both flags before transformers is first imported (it reads them once); local_files_only does the rest.
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
    folder = resolve(spec, cache_dir)
    kind = _read_json(folder / "config.json").get("model_type")
    if kind != "clip":
        raise OohmgError(f"hf:{spec} is a {kind!r} model ({folder}); hf teachers are CLIP models "
                         f"(model_type 'clip')")
    from transformers import AutoTokenizer, CLIPModel
    from transformers.utils import logging as hf_logging
    hf_logging.disable_progress_bar()  # the "Loading weights" bar is noise on a CLI's stderr
    try:
        model = CLIPModel.from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError) as e:
        raise OohmgError(f"the CLIP weights in {folder} cannot be loaded ({str(e).splitlines()[0][:160]}); "
                         + GET_WEIGHTS.format(n=spec)) from None
    try:
        tokenizer = AutoTokenizer.from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError, TypeError) as e:
        raise OohmgError(f"no CLIP tokenizer in {folder} (vocab.json + merges.txt or tokenizer.json): "
                         f"{str(e).splitlines()[0][:160]}") from None
    pp = folder / "preprocessor_config.json"
    preprocess = ClipPreprocess.from_config(_read_json(pp) if pp.is_file() else {},
                                            default_size=int(model.config.vision_config.image_size))
    model.to(resolve_device(device, world=int(os.environ.get("WORLD_SIZE", 1))))  # one GPU per torchrun rank
    return HFClipTeacher(model, tokenizer, preprocess, name=PREFIX + spec, batch_size=batch_size)


# ------------------------------------------------------------------------------------------------
# A tiny random CLIP, for offline tests and notebooks
# ------------------------------------------------------------------------------------------------

def _byte_alphabet() -> list[str]:
    """GPT-2's / CLIP's printable stand-ins for the 256 bytes (byte-level BPE's base vocabulary)."""
    keep = [*range(ord("!"), ord("~") + 1), *range(ord("¡"), ord("¬") + 1), *range(ord("®"), ord("ÿ") + 1)]
    rest = [b for b in range(256) if b not in keep]
    table = dict(zip(keep, keep)) | {b: 256 + i for i, b in enumerate(rest)}
    return [chr(table[b]) for b in range(256)]


def save_tiny_random_clip(folder: str | os.PathLike, seed: int = 0, image_size: int = 32, dim: int = 16) -> Path:
    """Write a tiny CLIP with RANDOM weights into ``folder``: ``config.json``, ``model.safetensors``, a
    CLIP tokenizer (byte-level BPE over the 256 bytes, no merges) and ``preprocessor_config.json`` (CLIP's
    mean/std, resize and crop to ``image_size``). ``load_teacher(f"hf:{folder}")`` then loads it like a real
    CLIP. Seconds on a CPU, about 0.4 MB; its features mean nothing (random weights)."""
    from transformers import CLIPConfig, CLIPModel, CLIPTokenizer
    try:
        from transformers import CLIPImageProcessorPil as ImageProcessor  # transformers >= 5, no torchvision
    except ImportError:
        from transformers import CLIPImageProcessor as ImageProcessor
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    chars = _byte_alphabet()
    vocab = {c: i for i, c in enumerate(chars)} | {c + "</w>": 256 + i for i, c in enumerate(chars)}
    vocab |= {"<|startoftext|>": 512, "<|endoftext|>": 513}
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    CLIPTokenizer.from_pretrained(folder).save_pretrained(folder)
    small = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2)
    config = CLIPConfig(text_config=dict(vocab_size=len(vocab), max_position_embeddings=77, bos_token_id=512,
                                         eos_token_id=513, pad_token_id=513, **small),
                        vision_config=dict(image_size=image_size, patch_size=8, **small), projection_dim=dim)
    torch.manual_seed(seed)
    CLIPModel(config).save_pretrained(folder)
    ImageProcessor(size={"shortest_edge": image_size},
                   crop_size={"height": image_size, "width": image_size}).save_pretrained(folder)
    return folder


# ------------------------------------------------------------------------------------------------
# The pose bank of another teacher
# ------------------------------------------------------------------------------------------------

def slug(teacher_name: str) -> str:
    """A file-name form of a teacher name, unique per name: ``hf:openai/clip-vit-base-patch32`` ->
    ``hf_openai_clip-vit-base-patch32_a9b2b78f``."""
    readable = re.sub(r"[^A-Za-z0-9.-]+", "_", teacher_name).strip("_")[-60:]
    return f"{readable}_{hashlib.sha256(teacher_name.encode()).hexdigest()[:8]}"


def bank_path(teacher_name: str) -> Path:
    """Where ``teacher_bank`` keeps the bank of ``teacher_name``: ``runs/banks/<slug>.npz`` (or under
    ``$OOHMG_BANK_DIR``)."""
    return Path(os.environ.get("OOHMG_BANK_DIR", REPO_ROOT / "runs" / "banks")) / f"{slug(teacher_name)}.npz"


def rebuild_bank(teacher: Teacher, out: str | os.PathLike, bank: Bank | None = None, chunk: int = 256) -> Bank:
    """``bank``'s poses (default: the shipped bank) with their features recomputed by ``teacher``'s original
    pipeline, saved to ``out`` (``load_bank(out)`` reads it). Any teacher works; the renders are not kept
    (5 x 224 px views of 6,000 poses is 4.5 GB). Resumable: finished chunks wait in ``out``'s ``.partial.npz``.
    """
    bank = load_bank() if bank is None else bank
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    key = hashlib.sha256(bank.poses.numpy().tobytes() + teacher.name.encode()).hexdigest()[:16]
    partial = out.with_suffix(".partial.npz")
    feats = []
    if partial.exists():
        with np.load(partial) as z:
            if str(z["key"]) == key:
                feats = [torch.from_numpy(z["features"])]
    done = sum(len(f) for f in feats)
    from tqdm.auto import tqdm
    with tqdm(total=len(bank), initial=done, desc=f"{teacher.name}: bank features", unit="pose") as bar:
        for s in range(done, len(bank), chunk):
            feats.append(teacher.original_pipeline(bank.poses[s:s + chunk]).float())
            f = torch.cat(feats).numpy()
            atomic_write(partial, lambda tmp: _savez(tmp, key=np.array(key), features=f))
            bar.update(len(bank.poses[s:s + chunk]))
    features = torch.cat(feats)
    atomic_write(out, lambda tmp: _savez(
        tmp, compress=True, poses=bank.poses.numpy().astype(np.float32), features=features.numpy(),
        labels=np.asarray(bank.labels).astype("U32"), teacher=np.array(teacher.name)))
    partial.unlink(missing_ok=True)
    return Bank(bank.poses, features, np.asarray(bank.labels), teacher.name)


def _savez(path, compress: bool = False, **arrays) -> None:
    with open(path, "wb") as f:  # a file object: np.savez would append ".npz" to a bare temporary name
        (np.savez_compressed if compress else np.savez)(f, **arrays)


def teacher_bank(teacher_name: str, build: bool = False) -> Bank:
    """The pose bank of a teacher: the shipped one for ``"mini"``; for another, ``bank_path(name)``, built by
    ``rebuild_bank`` when ``build`` (minutes to an hour on a CPU for a real CLIP), else OohmgError."""
    from .teacher import load_teacher
    if teacher_name == "mini":
        return load_bank()
    path = bank_path(teacher_name)
    if path.exists():
        bank = load_bank(path)
        if bank.teacher == teacher_name:
            return bank
    if not build:
        raise OohmgError(f"no pose bank for teacher {teacher_name} (looked for {path}): build it, and TPA, with "
                         f"`python -m oohmg_lite train tpa --teacher {teacher_name}`")
    return rebuild_bank(load_teacher(teacher_name), path)
