"""``python -m oohmg_lite``: the kit's command line, with a JSON-lines contract.

Every command that prints data prints one JSON object per line (``--jsonl``). Joint positions are metres,
y up; ``joint_names`` are SMPL's 24 names in order. A user's mistake (unknown name, frame out of range,
unwritable path, bad text) ends with one line on stderr and exit status 2. Output paths are tried before
the work, and a command's files are all or nothing (``assets.StagedFiles``): a failure writes no file and
changes none.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import OohmgError
from .eval.methods import GENERATORS, POSE_METHODS, pose_generator
from .motion_features import FPS


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not a usage dump
        raise OohmgError(f"{self.prog}: {message} (see --help)")


def _write(text: str) -> None:
    """Print to stdout; a failing stdout (a full disk) is the user's one-line error, not a traceback."""
    try:
        sys.stdout.write(text)
    except BrokenPipeError:
        raise
    except OSError as e:
        raise OohmgError(f"cannot write the output: {e.strerror or e}") from None


def _flush() -> None:
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        raise
    except OSError as e:
        raise OohmgError(f"cannot write the output: {e.strerror or e}") from None


def _emit(obj: dict) -> None:
    _write(json.dumps(obj, separators=(",", ":")) + "\n")


def _int_in(lo: int, hi: int, shown: str):
    """An argparse type: an integer in [lo, hi], refused as "outside ``shown``"."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside {shown}")
        return n
    return parse


_seed = _int_in(0, 2**63 - 1, "[0, 2**63)")  # --seed
_starts = _int_in(1, 64, "[1, 64]")           # pose --starts
_refine_steps = _int_in(0, 100, "[0, 100]")   # pose --refine-steps
_size = _int_in(8, 4096, "[8, 4096]")         # render / demo --size
SIZE_HELP = "each view's width and height in pixels, 8-4096 (default 224)"


def _round(t, nd=4):
    return [[round(float(v), nd) for v in row] for row in t] if t.dim() == 2 else [_round(x, nd) for x in t]


def _check_writable(path: str | Path, suffix: str | None = None) -> Path:
    """``path`` as a Path, once a file can really be created beside it (before any work is done).

    Permission bits say nothing for root or on /proc, so this creates and deletes a temporary in the
    target's folder. ``suffix``: the file name must end in it (``.png``), as the file's format is fixed.
    The half-written temporaries of a killed earlier run writing ``path`` are deleted.
    """
    from .assets import remove_stale_temporaries, temporary_beside
    p = Path(path)
    if suffix and not p.name.lower().endswith(suffix):
        raise OohmgError(f"{p}: the file name must end in {suffix}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OohmgError(f"cannot write {p}: directory {parent} does not exist")
    temporary_beside(p).unlink()  # raises "cannot write P: ..." when the folder refuses, or P is a directory
    remove_stale_temporaries(p)
    return p


# --- clip / render / demo (foundations) -------------------------------------------------------------

def cmd_clip(a) -> None:
    from . import data, skeleton
    if a.list:
        if a.name:
            raise OohmgError("clip: give a clip NAME or --list, not both")
        if a.jsonl:  # one object per clip: its name, frame rate and length
            for c in (data.load_clip(n) for n in data.list_clips()):
                _emit({"name": c.name, "fps": c.fps, "frames": len(c)})
        else:
            _write("\n".join(data.list_clips()) + "\n")
        return
    if not a.name:
        raise OohmgError("clip: give a clip NAME or --list")
    clip = data.load_clip(a.name)
    _emit({"name": clip.name, "fps": clip.fps, "joint_names": skeleton.JOINT_NAMES, "joints": _round(clip.joints())})


def _clip_frame(name: str, frame: int):
    from . import data
    clip = data.load_clip(name)
    if not 0 <= frame < len(clip):
        raise OohmgError(f"frame {frame} is out of range for clip {name!r} (0..{len(clip) - 1})")
    return clip, frame


def cmd_render(a) -> None:
    from . import render
    from .classroom import viz
    from .assets import StagedFiles
    out = _check_writable(a.out, ".png")
    clip, f = _clip_frame(a.clip, a.frame)
    images = render.Renderer(image_size=a.size).render(clip.pose[f:f + 1], clip.trans[f:f + 1] * 0)
    with StagedFiles() as files:
        viz.save_image(render.contact_sheet(images[0]), files.stage(out))
    print(f"wrote {out} (5 views of {clip.name} frame {f}, azimuths {list(render.AZIMUTHS)})", file=sys.stderr)


def cmd_demo(a) -> None:
    from . import render
    from .classroom import viz
    from . import data
    from .assets import StagedFiles
    png, gif = _check_writable(a.png, ".png"), _check_writable(a.gif, ".gif")
    f = a.frame if a.frame is not None else len(data.load_clip(a.clip)) // 2
    clip, f = _clip_frame(a.clip, f)
    images = render.Renderer(image_size=a.size).render(clip.pose[f:f + 1])
    with StagedFiles() as files:  # both or neither
        viz.save_image(render.contact_sheet(images[0]), files.stage(png))
        viz.animate_gif(clip, files.stage(gif), stride=max(1, round(clip.fps / 15)), mesh=True)
    print(f"wrote {png} and {gif}", file=sys.stderr)


# --- texts in, poses out (retrieve, pose) ------------------------------------------------------------

BATCH = 64  # texts encoded at a time: a long --file prints its first results at once, in bounded memory


def _clean_texts(texts: list[str], where: list[str]) -> list[str]:
    """Texts as typed, less a byte-order mark, then the teacher's rules (which refuse invalid bytes and
    texts of only invisible characters); an error names the text as ``where`` does ("FILE line 4")."""
    from .texts import check_texts
    return check_texts([t.strip().lstrip("\ufeff").strip() for t in texts], labels=where)


def _read_texts(a) -> list[str]:
    """TEXT... or --file FILE (one text per line; blank lines skipped), validated by the teacher's rules."""
    if a.file and a.texts:
        raise OohmgError("give texts or --file, not both")
    if a.file:
        try:
            with open(a.file, encoding="utf-8-sig") as f:  # -sig: a byte-order mark is not part of line 1
                rows = [(n, line.strip()) for n, line in enumerate(f, 1) if line.strip()]
        except (OSError, UnicodeDecodeError) as e:
            raise OohmgError(f"cannot read {a.file}: {getattr(e, 'strerror', None) or e}") from None
        if not rows:
            raise OohmgError(f"{a.file} holds no text")
        return _clean_texts([t for _, t in rows], [f"{a.file} line {n}" for n, _ in rows])
    if not a.texts:
        raise OohmgError("give at least one TEXT, or --file FILE")
    return _clean_texts(a.texts, [f"TEXT {i}" if len(a.texts) > 1 else "the text" for i in range(1, len(a.texts) + 1)])


def _batches(texts: list[str]):
    for i in range(0, len(texts), BATCH):
        if i:
            _flush()  # the previous batch's lines reach a reader now, not at the end
        yield texts[i:i + BATCH]


def _pose_record(pose) -> dict:
    """The body-frame JSON of one (24, 3) axis-angle pose: pelvis at the origin, y up, facing +z."""
    import torch
    from . import skeleton
    pose = pose.detach().float().clone()
    pose[0] = 0  # body frame: the root's orientation is the frame
    joints = skeleton.forward_kinematics(pose)
    return {"joint_names": skeleton.JOINT_NAMES, "axis_angle": _round(pose), "joints": _round(joints)}


def cmd_retrieve(a) -> None:
    from .teacher import load_teacher
    from .teacher_hf import teacher_bank
    texts = _read_texts(a)
    teacher = load_teacher(a.teacher)
    bank = teacher_bank(a.teacher)  # another teacher's bank: made by `train tpa --teacher NAME`
    for batch in _batches(texts):
        scores = teacher.encode_text(batch) @ bank.features.T
        for t, i, row in zip(batch, scores.argmax(-1).tolist(), scores):
            rec = _pose_record(bank.poses[i])
            _emit({"text": t, "score": round(float(row[i]), 4), "joint_names": rec["joint_names"],
                   "joints": rec["joints"]})


def cmd_pose(a) -> None:
    import torch
    if a.seed is not None and a.starts == 1:
        raise OohmgError("pose: --seed changes nothing here: every pose method is deterministic (the generators map "
                         "a text to one pose, the optimisers start from the mean pose); it seeds the starts of "
                         "--method vposer-optimize --starts N above 1")
    if a.refine_steps is not None and a.method not in GENERATORS:
        raise OohmgError(f"pose: --refine-steps applies to the generators ({', '.join(GENERATORS)}), not {a.method}")
    texts = _read_texts(a)
    torch.manual_seed(0)
    gen = pose_generator(a.method, a.objective, a.starts, seed=a.seed or 0)
    kw = {} if a.refine_steps is None else {"refine_steps": a.refine_steps}
    for batch in _batches(texts):
        for t, p in zip(batch, gen.generate(batch, **kw)):
            _emit({"text": t, "method": a.method, **_pose_record(p)})


# --- motion ----------------------------------------------------------------------------------------

MOTION_METHODS = ("oohmg", "interpolation", "matching-window")
MODEL_FPS = FPS  # the motion model's frame rate; other --fps values are resampled from it


def _parse_keys(keys: list[str], frames: int) -> list[tuple[int, str]]:
    out, seen = [], set()
    for k in keys:
        frame, sep, text = k.partition(":")
        if not (frame.isascii() and frame.isdigit()):  # int() would also read "1_0" as 10, " 7" and "٣"
            raise OohmgError(f"--key {k!r}: expected FRAME:TEXT with FRAME digits 0-9, e.g. --key 30:'arms raised'")
        f = int(frame)
        if not sep or not text.strip():
            raise OohmgError(f"--key {k!r}: the text after the colon is empty")
        if not 0 <= f < frames:
            raise OohmgError(f"--key {k!r}: frame {f} is outside the motion (0..{frames - 1})")
        if f in seen:
            raise OohmgError(f"--key {k!r}: frame {f} has two keys")
        seen.add(f)
        out.append((f, text.strip()))
    texts = _clean_texts([t for _, t in out], [f"the text of --key {f}" for f, _ in out])
    return sorted((f, t) for (f, _), t in zip(out, texts))


def _motion_outputs(a, n: int) -> list[tuple[Path | None, Path | None]]:
    """Where motion i goes: FILE itself for one motion, FILE_0, FILE_1... for several; checked up front."""
    def paths(arg, ext):
        if not arg:
            return [None] * n
        p = _check_writable(arg, ext)
        return [p] if n == 1 else [_check_writable(p.with_name(f"{p.stem}_{i}{p.suffix}")) for i in range(n)]
    return list(zip(paths(a.bvh, ".bvh"), paths(a.glb, ".glb")))


def cmd_motion(a) -> None:
    import torch
    from . import data, export, skeleton, text2motion
    if a.frames < 2:
        raise OohmgError(f"--frames must be at least 2, got {a.frames}")
    if not 1 <= a.fps <= 240:
        raise OohmgError(f"--fps must be in [1, 240], got {a.fps}")
    # Generate at the model's rate over (at least) the same duration, then resample to the asked rate.
    import math
    model_frames = math.ceil((a.frames - 1) * MODEL_FPS / a.fps - 1e-9) + 1
    if model_frames > text2motion.max_frames(MODEL_FPS):
        raise OohmgError(f"--frames {a.frames} at {a.fps:g} fps lasts {(a.frames - 1) / a.fps:.2f} s; motions last at "
                         f"most {text2motion.MAX_SECONDS:g} s ({text2motion.max_frames(a.fps)} frames at {a.fps:g} fps)")
    if a.key:
        if a.texts or a.file:
            raise OohmgError("give texts (or --file) or --key, not both")
        if a.method != "oohmg":
            raise OohmgError("--key works with --method oohmg only")
        keys = _parse_keys(a.key, a.frames)
        jobs = [{"keys": [{"frame": f, "text": t} for f, t in keys]}]
    else:
        jobs = [{"text": t} for t in _read_texts(a)]
    for flag, given, why in (("--seed", a.seed is not None, "has no latent to sample"),
                             ("--no-initial-pose", a.no_initial_pose, "never adds an initial pose"),
                             ("--no-root-path", a.no_root_path, "has no root path to leave out"),
                             ("--no-fix-feet", a.no_fix_feet, "has no feet clean-up to leave out")):
        if a.method != "oohmg" and given:
            raise OohmgError(f"{flag} works with --method oohmg only: {a.method} {why}")
    outputs = _motion_outputs(a, len(jobs))
    torch.manual_seed(0)
    if a.method == "oohmg":
        if a.key:
            scale = (model_frames - 1) / max(1, a.frames - 1)
            model_keys = [(round(f * scale), t) for f, t in keys]
            for (f0, _), (f1, _), (m0, _), (m1, _) in zip(keys, keys[1:], model_keys, model_keys[1:]):
                if m0 == m1:
                    raise OohmgError(f"--key frames {f0} and {f1} fall on the same frame of the motion model "
                                     f"({MODEL_FPS:g} fps); at --fps {a.fps:g} put keys at least "
                                     f"{math.ceil(a.fps / MODEL_FPS)} frames apart")
            motions = [text2motion.keys_to_motion(model_keys, T=model_frames, initial_pose=not a.no_initial_pose,
                                                  seed=a.seed, root_path=not a.no_root_path,
                                                  fix_feet=not a.no_fix_feet)]
        else:
            motions = text2motion.text_to_motion([j["text"] for j in jobs], T=model_frames,
                                                 initial_pose=not a.no_initial_pose, seed=a.seed,
                                                 root_path=not a.no_root_path, fix_feet=not a.no_fix_feet)
        pairs = [(m.pose, m.trans) for m in motions]
    else:
        from .eval import baselines
        gen = baselines.Interpolation() if a.method == "interpolation" else baselines.MatchingNearestWindow()
        pairs = gen.generate_motions([j["text"] for j in jobs], T=model_frames)
    from .assets import StagedFiles
    records = []
    with StagedFiles() as files:  # every file and line, or none: files renamed into place once all are written
        for job, (pose, trans), (bvh, glb) in zip(jobs, pairs, outputs):
            if abs(a.fps - MODEL_FPS) > 1e-9:
                pose, trans = data.interpolate_frames(pose.float(), trans.float(),
                                                      torch.arange(len(pose)) / MODEL_FPS, torch.arange(a.frames) / a.fps)
            pose, trans = pose[:a.frames].float(), trans[:a.frames].float()
            if bvh:
                export.write_bvh(files.stage(bvh), pose, trans, fps=a.fps)
            if glb:
                export.write_glb(files.stage(glb), pose, trans, fps=a.fps)
            records.append({**job, "method": a.method, "fps": a.fps, "joint_names": skeleton.JOINT_NAMES,
                            "joints": _round(skeleton.forward_kinematics(pose, trans))})
        for rec in records:
            _emit(rec)
        _flush()


# --- train -------------------------------------------------------------------------------------------

# stage -> (module, training function, config class, extra keyword arguments, shipped lite weights)
STAGES = {
    "teacher": ("teacher_train", "train_teacher", "TeacherConfig", {}, "teacher/mini.pt"),
    "prior": ("prior", "train_prior", "PriorConfig", {}, "prior/vposer_lite.pt"),
    "tpa": ("tpa", "train_tpa", "TPAConfig", {}, "tpa/tpa_lite.pt"),
    "t2p": ("text2pose", "train_text2pose", "Text2PoseConfig", {"evaluate": "pipeline"}, "text2pose/t2p_wordless_lite.pt"),
    "text2pose": ("text2pose", "train_text2pose", "Text2PoseConfig", {"evaluate": "pipeline"},
                  "text2pose/t2p_wordless_lite.pt"),   # the same stage as t2p, under its module's name
    "motion": ("motion_train", "train_motion", "MotionConfig", {}, "motion/motion_lite.pt"),
    "motion-vae": ("motion_train", "train_motion", "MotionConfig", {"vae": True}, "motion/motion_vae_lite.pt"),
}


def _default_out(a) -> Path:
    """lite: the shipped file in assets/ (that is how it was made); paper or quick: runs/STAGE_CONFIG.pt."""
    from .assets import REPO_ROOT, assets_dir
    shipped = STAGES[a.stage][4]
    if a.stage in ("t2p", "text2pose") and a.mode not in (None, "random"):
        shipped = f"text2pose/t2p_{a.mode.replace('+', '_')}_lite.pt"
    if a.config == "lite" and not a.quick and not a.set and not a.teacher and not a.amass:
        return assets_dir() / shipped
    suffix = ("_quick" if a.quick else "") + ("_amass" if a.amass else "")  # AMASS data never replaces a shipped file
    if a.teacher:  # another teacher's TPA never replaces the shipped one
        from .teacher_hf import slug
        suffix += "_" + slug(a.teacher)
    return REPO_ROOT / "runs" / f"{a.stage}_{a.config}{suffix}.pt"


def _override(config, pairs: list[str]):
    """Apply ``--set key=value`` overrides to a config dataclass, casting to the field's current type."""
    import dataclasses
    changes = {}
    fields = {f.name: f for f in dataclasses.fields(config)}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or key not in fields:
            known = ", ".join(sorted(fields))
            raise OohmgError(f"--set {pair!r}: expected KEY=VALUE with KEY one of: {known}")
        old = getattr(config, key)
        try:
            if isinstance(old, bool):
                if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError(value)
                changes[key] = value.lower() in ("1", "true", "yes")
            elif isinstance(old, (int, float, str)):
                changes[key] = type(old)(value)
            elif isinstance(old, (tuple, list)):
                changes[key] = type(old)(type(old[0])(v) for v in value.split(",")) if old else type(old)(value.split(","))
            else:
                changes[key] = json.loads(value)
        except ValueError:
            raise OohmgError(f"--set {key}: cannot read {value!r} as {type(old).__name__}") from None
        for v in changes[key] if isinstance(changes[key], (tuple, list)) else [changes[key]]:
            _check_number(key, v, old[0] if isinstance(old, (tuple, list)) and old else old)
    return dataclasses.replace(config, **changes)


def _check_number(key: str, value, preset) -> None:
    """The numbers a config can take: finite, not negative, fitting a 64-bit seed, and sizes (a field the
    preset sets to 1 or more: hidden, layers, steps...) at least 1. Counts of extra data (``n_*``) and
    seeds may be 0."""
    import math
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if not math.isfinite(value) or value < 0:
        raise OohmgError(f"--set {key}={value}: must be a finite number >= 0")
    if isinstance(value, int) and value >= 2**63:
        raise OohmgError(f"--set {key}={value}: must be below 2**63")
    if (isinstance(preset, int) and not isinstance(preset, bool) and preset >= 1 and value < 1
            and key != "seed" and not key.startswith("n_")):
        raise OohmgError(f"--set {key}={value}: must be at least 1")


def _stage_config(a, mod):
    """The stage's --config preset (its quick() variant with --quick), then the --set overrides."""
    cls = getattr(mod, STAGES[a.stage][2])
    config = getattr(cls, a.config)()
    if a.quick:  # the stage's own quick(): the teacher's derives from the preset, the VAE has its own
        config = (cls.quick(config) if a.stage == "teacher" else
                  cls.quick(vae=True) if a.stage == "motion-vae" else cls.quick())
    return _override(config, a.set) if a.set else config


def checkpoint_path(out: Path) -> Path:
    """Where ``train`` keeps the checkpoint of a run writing ``out``: ``OUT.ckpt`` beside it, until ``out``
    is written. A rerun of the same command resumes from it (the teacher keeps its own under cache/)."""
    return out.with_name(out.name + ".ckpt")


TEACHER_HELP = "mini (shipped), hf:PATH_OR_NAME (a local transformers CLIP) or openclip:ARCH/TAG"


def _train_tpa_for(teacher: str, config, **kwargs):
    """``train tpa --teacher NAME``: the bank's poses re-encoded by that teacher's original pipeline (built
    once, into runs/banks/), then TPA distilled from them; its text side is that teacher's text encoder."""
    import dataclasses
    from .teacher_hf import teacher_bank
    from .tpa import train_tpa
    from .train import barrier, is_main
    config = dataclasses.replace(config, teacher=teacher)  # saved with TPA: load_tpa takes this text encoder
    if is_main():  # under torchrun rank 0 builds the bank, the others read it
        teacher_bank(teacher, build=True)
    barrier()
    return train_tpa(config, bank=teacher_bank(teacher), **kwargs)


def cmd_train(a) -> None:
    import importlib
    from . import train
    from .assets import assets_dir
    module, fn, _, extra, _ = STAGES[a.stage]
    given = [f"--{k.replace('_', '-')}" for k in ("mode", "loss", "lambda_l2") if getattr(a, k) is not None]
    if given and a.stage not in ("t2p", "text2pose"):
        raise OohmgError(f"{' and '.join(given)}: options of train t2p only, not of train {a.stage}")
    if a.amass and a.stage not in ("motion", "motion-vae"):
        raise OohmgError(f"--amass: an option of train motion and train motion-vae only, not of train {a.stage}")
    if a.ckpt_every is not None and a.ckpt_every < 1:
        raise OohmgError(f"--ckpt-every must be at least 1, got {a.ckpt_every}")
    if a.ckpt_every is not None and a.stage == "teacher":
        raise OohmgError("--ckpt-every: train teacher keeps its own checkpoint (under cache/, every 500 steps)")
    mod = importlib.import_module(f".{module}", __package__)
    config = _stage_config(a, mod)  # --quick keeps the --set overrides
    if a.teacher and a.stage != "tpa":
        raise OohmgError(f"--teacher works with `train tpa` (the {a.stage} stage takes its teacher from TPA or trains one)")
    out = Path(a.out) if a.out else _default_out(a)
    if not a.out:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OohmgError(f"cannot write {out}: {e.strerror}") from None
    ckpt = checkpoint_path(out)
    if train.is_main():  # before any work: a bad path fails now, not at the end
        for p in (out, out.with_name("bank.npz")) if a.stage == "teacher" else (out, ckpt):
            _check_writable(p)
    kwargs = dict(extra, out=out)
    if a.stage != "teacher":  # the teacher records itself (weights and bank) when it writes into assets/
        kwargs["register"] = out.resolve().is_relative_to(assets_dir().resolve())
        kwargs["ckpt_path"] = ckpt
    if a.ckpt_every is not None:
        train.CKPT_EVERY = a.ckpt_every
    if a.stage in ("t2p", "text2pose"):
        kwargs.update({k: v for k, v in (("mode", a.mode), ("loss", a.loss), ("lambda_l2", a.lambda_l2)) if v is not None})
    if a.amass:
        kwargs["amass"] = a.amass
    from .train import cleanup, init_distributed, is_main
    init_distributed()            # no-op unless launched by torchrun
    try:  # quick=False: --quick is in config already, under the --set overrides
        if a.stage == "tpa" and (a.teacher or config.teacher) != "mini":
            _train_tpa_for(a.teacher or config.teacher, config, **kwargs)
        else:
            model = getattr(mod, fn)(config, quick=False, **kwargs)
    except (ValueError, RuntimeError, ZeroDivisionError, IndexError, AssertionError) as e:
        if not a.set:  # without overrides it is a bug: keep the traceback
            raise
        why = (str(e).strip().splitlines() or [type(e).__name__])[0][:200]
        raise OohmgError(f"training with --set {', '.join(a.set)} failed ({type(e).__name__}: {why}); "
                         f"check those values") from None
    finally:
        cleanup()
    if is_main():
        ckpt.unlink(missing_ok=True)  # out is written: the next run trains afresh
        print(f"wrote {out}", file=sys.stderr)
        if a.amass:
            m = model.amass
            print(f"trained on {m['clips']} AMASS clips besides the shipped ones ({m['seconds']:g} s at {m['fps']:g} "
                  f"fps); skipped {len(m['skipped'])} shorter than {config.min_len} frames", file=sys.stderr)


def cmd_experiment(a) -> None:
    from .eval.experiments import run_experiment
    out = _check_writable(a.json) if a.json else None
    rep = run_experiment(a.name, config=a.config, out=out)
    rows = rep["rows"] if a.name != "all" else [r for v in rep["rows"].values() for r in v]
    for row in rows:
        _emit(row)
    if out:
        print(f"wrote {out}", file=sys.stderr)


def cmd_bench(a) -> None:
    from .eval import bench
    if a.poses < 1 or a.repeats < 1:
        raise OohmgError("bench: --poses and --repeats must be at least 1")
    if a.threads is not None and not 1 <= a.threads <= 1024:
        raise OohmgError(f"bench: --threads must be at least 1, got {a.threads} (leave it out for torch's default)")
    if a.pipeline_steps is not None and a.pipeline_steps < 1:
        raise OohmgError(f"bench: --pipeline-steps must be at least 1, got {a.pipeline_steps}")
    rep = bench.run(n_poses=a.poses, repeats=a.repeats, threads=a.threads, pipeline_steps=a.pipeline_steps)
    _write((json.dumps(rep, indent=2) if a.json else bench.format_report(rep)) + "\n")


FILE_HELP = (f"one text per line, each at most 1000 characters (blank lines skipped); results are printed "
             f"{BATCH} texts at a time as they are done")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m oohmg_lite", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    s = sub.add_parser("clip", help="list the mocap clips or print one as JSON")
    s.add_argument("name", nargs="?", help="the clip to print: its joint positions per frame (see --list)")
    s.add_argument("--list", action="store_true", help="the clip names, one per line (with --jsonl: "
                   "{name, fps, frames} per clip)")
    s.add_argument("--jsonl", action="store_true", help="one JSON object per line (the default output of NAME)")
    s.set_defaults(fn=cmd_clip)

    s = sub.add_parser("render", help="render one frame of a clip with the paper's 5-camera rig")
    s.add_argument("--clip", required=True, help="a clip name (clip --list)")
    s.add_argument("--frame", type=int, default=0, help="the frame to render (default 0)")
    s.add_argument("--out", required=True, metavar="FILE.png", help="the 5 views side by side")
    s.add_argument("--size", type=_size, default=224, metavar="PX", help=SIZE_HELP)
    s.set_defaults(fn=cmd_render)

    s = sub.add_parser("demo", help="headless demo: a clip's 5-view render (PNG) and its animation (GIF)")
    s.add_argument("--clip", default="walk", help="a clip name (clip --list; default walk)")
    s.add_argument("--frame", type=int, default=None, help="the frame of the PNG (default: the middle one)")
    s.add_argument("--png", default="demo.png", metavar="FILE", help="the 5-view render (default ./demo.png)")
    s.add_argument("--gif", default="demo.gif", metavar="FILE", help="the animation (default ./demo.gif)")
    s.add_argument("--size", type=_size, default=224, metavar="PX", help=SIZE_HELP)
    s.set_defaults(fn=cmd_demo)

    s = sub.add_parser("retrieve", help="zero-shot retrieval: the bank pose that best matches each text")
    s.add_argument("texts", nargs="*", metavar="TEXT")
    s.add_argument("--file", help=FILE_HELP)
    s.add_argument("--jsonl", action="store_true", help="one JSON object per text (the default output)")
    s.add_argument("--teacher", default="mini", metavar="NAME", help=TEACHER_HELP)
    s.set_defaults(fn=cmd_retrieve)

    s = sub.add_parser("pose", help="text to pose (default: the wordless generator)")
    s.add_argument("texts", nargs="*", metavar="TEXT")
    s.add_argument("--file", help=FILE_HELP)
    s.add_argument("--method", choices=POSE_METHODS, default="wordless")
    s.add_argument("--objective", choices=("tpa", "pipeline"), default="tpa",
                   help="for the optimisers: TPA's cosine (default) or the original pipeline's, through the "
                        "differentiable torch renderer (AvatarCLIP's way; seconds per text)")
    s.add_argument("--starts", type=_starts, default=1, metavar="N",
                   help="for vposer-optimize, 1-64: also start from N-1 latents drawn from the prior (--seed) and "
                        "keep each text's best run (default 1, the paper's baseline: from the mean pose)")
    s.add_argument("--seed", type=_seed, default=None,
                   help="with --starts above 1: the seed of the starts drawn from the prior (default 0); refused "
                        "otherwise, since every pose method is deterministic and a seed would change nothing")
    s.add_argument("--refine-steps", type=_refine_steps, default=None, metavar="N",
                   help="for the generators, 0-100: Adam steps of TPA's objective from the generator's answer "
                        "(default the weights file's: 5 for the shipped lite generators; 0 is the paper's generator)")
    s.add_argument("--jsonl", action="store_true", help="one JSON object per text (the default output)")
    s.set_defaults(fn=cmd_pose)

    s = sub.add_parser("motion", help="text to motion: pose prompts completed by the masked motion model")
    s.add_argument("texts", nargs="*", metavar="TEXT", help="each text gives one motion (its pose in the middle)")
    s.add_argument("--file", help=FILE_HELP)
    s.add_argument("--key", action="append", metavar="FRAME:TEXT", help="a key pose at a frame (repeatable): one motion")
    s.add_argument("--frames", type=int, default=60,
                   help="frames at --fps (default 60); at most 60 s of motion: 1201 frames at 20 fps, 1801 at 30; "
                        "past 3 s the model works window by window")
    s.add_argument("--fps", type=float, default=MODEL_FPS)
    s.add_argument("--seed", type=_seed, default=None,
                   help="oohmg only: sample the motion latent with this seed (default: latent 0, the paper's inference)")
    s.add_argument("--no-initial-pose", action="store_true", help="leave out the prior's initial pose at frame 0 (--method oohmg only; the baselines never add one)")
    s.add_argument("--no-root-path", action="store_true",
                   help="oohmg only: let the motion model move the root itself (the paper's way) instead of the "
                        "prompt's root path (held poses stay in place, steps walk forward)")
    s.add_argument("--no-fix-feet", action="store_true",
                   help="oohmg only: keep the model's own height and legs instead of lifting the body onto the "
                        "floor and keeping a foot that is on it from sliding (feet.clean_feet)")
    s.add_argument("--method", choices=MOTION_METHODS, default="oohmg")
    s.add_argument("--jsonl", action="store_true", help="one JSON object per motion (the default output)")
    s.add_argument("--bvh", metavar="FILE", help="also write BVH (FILE_0.bvh, FILE_1.bvh... for several)")
    s.add_argument("--glb", metavar="FILE", help="also write a glTF binary of the mannequin's animation "
                                                    "(FILE_0.glb, FILE_1.glb... for several)")
    s.set_defaults(fn=cmd_motion)

    s = sub.add_parser("train", help="train a stage from scratch (resumable; runs under torchrun too)",
                       description="Train one stage. --config lite runs in minutes on a laptop CPU; --config paper "
                                   "uses the paper's sizes. Launch with `torchrun --nproc_per_node=N -m oohmg_lite "
                                   "train ...` for data-parallel training.")
    s.add_argument("stage", choices=list(STAGES))
    s.add_argument("--config", choices=["lite", "paper"], default="lite")
    s.add_argument("--quick", action="store_true", help="a smoke run of about a minute (--set applies on top)")
    s.add_argument("--out", help="where to write the weights (default: the stage's own; assets/ for shipped ones)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field (repeatable)")
    s.add_argument("--mode", choices=["random", "text", "random+text"], help="t2p: wordless (random) or text features")
    s.add_argument("--loss", choices=["tpa", "score"], help="t2p: L_TPA (contrastive) or Score")
    s.add_argument("--lambda-l2", dest="lambda_l2", type=float, help="t2p: weight of the latent L2 penalty")
    s.add_argument("--ckpt-every", dest="ckpt_every", type=int, metavar="STEPS",
                   help="checkpoint interval (default 1000 steps). The checkpoint is OUT.ckpt beside the weights "
                        "until they are written: rerunning the same command after a crash resumes from it")
    s.add_argument("--amass", action="append", metavar="PATH",
                   help="motion, motion-vae: also train on AMASS motions (repeatable): an .npz file, or a folder "
                        "searched recursively for *.npz (sorted; shape.npz and *_stagei.npz skipped). Each is "
                        "named amass:<path stem relative to the folder>, resampled to the model's fps like the "
                        "shipped clips, and skipped if shorter than the config's min_len frames at that fps; "
                        "val_clips stay held out. Recorded in the weights' meta; default --out runs/")
    s.add_argument("--teacher", metavar="NAME", help="tpa: distil from this teacher (" + TEACHER_HELP + "); first "
                   "re-encodes the bank's poses with it into runs/banks/ (once); writes runs/tpa_CONFIG_NAME.pt")
    s.set_defaults(fn=cmd_train)

    s = sub.add_parser("experiment", help="the paper's tables from scratch (Table 1, Table 2's question, Text vs Random, "
                                          "methods); one JSON row per line")
    s.add_argument("name", choices=["lambda", "text-vs-random", "score-vs-tpa", "methods", "completion", "paraphrases",
                                    "root-motion", "all"],
                   help="completion: the motion model against interpolation on the whole held-out clips, per key "
                        "gap, with realism statistics next to the mocap's; paraphrases: every pose method on the "
                        "160 held-out paraphrases, judged geometrically, with 95%% intervals and chance; "
                        "root-motion: 15-s motions of 28 held-out texts, do held poses stay and locomotion walk "
                        "(a few minutes; --config does not apply to these three)")
    s.add_argument("--config", choices=["quick", "notebook", "lite", "paper"], default="lite")
    s.add_argument("--json", metavar="OUT", help="also write the whole report as JSON")
    s.set_defaults(fn=cmd_experiment)

    s = sub.add_parser("bench", help="speed of each stage, measured side by side in one run (ratios)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--poses", type=int, default=32)
    s.add_argument("--repeats", type=int, default=3)
    s.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    s.add_argument("--pipeline-steps", type=int, default=None, metavar="N",
                   help="stop VPoserOptimize through the pipeline after N steps (default: run it to convergence, "
                        "as a user does; N gives a quick lower bound)")
    s.set_defaults(fn=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        args.fn(args)
        _flush()
    except OohmgError as e:
        _flush_or_silence()
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader (e.g. `| head`) has had enough
        _silence_stdout()
        return 0
    return 0


def _flush_or_silence() -> None:
    """Flush what stdout holds; if stdout itself is what failed (a full disk), point it at /dev/null so the
    interpreter's last flush adds no traceback under the one-line error."""
    try:
        sys.stdout.flush()
    except OSError:
        _silence_stdout()


def _silence_stdout() -> None:
    import os
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass
