"""``python -m oohmg_lite``: the kit's command line, with a JSON-lines contract.

Every command that prints data prints one JSON object per line (``--jsonl``). Joint positions are metres,
y up; ``joint_names`` are SMPL's 24 names in order. A user's mistake (unknown name, frame out of range,
unwritable path, bad text) ends with one line on stderr and exit status 2, and no file written.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import OohmgError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not a usage dump
        raise OohmgError(f"{self.prog}: {message} (see --help)")


def _emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj, separators=(",", ":")) + "\n")


def _round(t, nd=4):
    return [[round(float(v), nd) for v in row] for row in t] if t.dim() == 2 else [_round(x, nd) for x in t]


def _check_writable(path: str) -> Path:
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OohmgError(f"cannot write {p}: directory {parent} does not exist")
    import os
    if not os.access(parent, os.W_OK):
        raise OohmgError(f"cannot write {p}: directory {parent} is not writable")
    return p


# --- clip / render / demo (foundations) -------------------------------------------------------------

def cmd_clip(a) -> None:
    from . import data, skeleton
    if a.list:
        print("\n".join(data.list_clips()))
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
    from . import render, viz
    out = _check_writable(a.out)
    clip, f = _clip_frame(a.clip, a.frame)
    images = render.Renderer(image_size=a.size).render(clip.pose[f:f + 1], clip.trans[f:f + 1] * 0)
    viz.save_image(render.contact_sheet(images[0]), out)
    print(f"wrote {out} (5 views of {clip.name} frame {f}, azimuths {list(render.AZIMUTHS)})", file=sys.stderr)


def cmd_demo(a) -> None:
    from . import render, viz
    png, gif = _check_writable(a.png), _check_writable(a.gif)
    from . import data
    f = a.frame if a.frame is not None else len(data.load_clip(a.clip)) // 2
    clip, f = _clip_frame(a.clip, f)
    images = render.Renderer(image_size=a.size).render(clip.pose[f:f + 1])
    viz.save_image(render.contact_sheet(images[0]), png)
    viz.animate_gif(clip, gif, stride=max(1, round(clip.fps / 15)), mesh=True)
    print(f"wrote {png} and {gif}", file=sys.stderr)


# --- texts in, poses out (retrieve, pose) ------------------------------------------------------------

def _read_texts(a) -> list[str]:
    """TEXT... or --file FILE (one text per line; blank lines skipped), validated by the teacher's rules."""
    from .teacher import check_texts
    if a.file and a.texts:
        raise OohmgError("give texts or --file, not both")
    if a.file:
        try:
            with open(a.file, encoding="utf-8") as f:
                texts = [line.strip() for line in f if line.strip()]
        except (OSError, UnicodeDecodeError) as e:
            raise OohmgError(f"cannot read {a.file}: {getattr(e, 'strerror', None) or e}") from None
        if not texts:
            raise OohmgError(f"{a.file} holds no text")
    else:
        texts = a.texts
        if not texts:
            raise OohmgError("give at least one TEXT, or --file FILE")
    return check_texts(texts)


def _pose_record(pose) -> dict:
    """The body-frame JSON of one (24, 3) axis-angle pose: pelvis at the origin, y up, facing +z."""
    import torch
    from . import skeleton
    pose = pose.detach().float().clone()
    pose[0] = 0  # body frame: the root's orientation is the frame
    joints = skeleton.forward_kinematics(pose)
    return {"joint_names": skeleton.JOINT_NAMES, "axis_angle": _round(pose), "joints": _round(joints)}


def cmd_retrieve(a) -> None:
    from .teacher import load_bank, load_teacher
    texts = _read_texts(a)
    teacher, bank = load_teacher("mini"), load_bank()
    feats = teacher.encode_text(texts)
    scores = feats @ bank.features.T
    best = scores.argmax(-1)
    for t, i, row in zip(texts, best.tolist(), scores):
        rec = _pose_record(bank.poses[i])
        _emit({"text": t, "score": round(float(row[i]), 4), "joint_names": rec["joint_names"], "joints": rec["joints"]})


POSE_METHODS = ("wordless", "text", "matching", "optimize", "vposer-optimize")


def pose_generator(method: str):
    """The object whose ``generate(texts) -> (N, 24, 3)`` implements ``method`` (the CLI's --method)."""
    if method == "wordless":
        from .text2pose import load_text2pose
        return load_text2pose()
    if method == "text":
        from .text2pose import load_text2pose
        return load_text2pose("text2pose/t2p_text_lite.pt")  # made by: train t2p --mode text
    from . import baselines
    if method == "matching":
        return baselines.Matching()
    from .prior import load_prior
    from .tpa import load_tpa
    if method == "optimize":
        return baselines.Optimize(load_tpa())
    return baselines.VPoserOptimize(load_tpa(), load_prior())


def cmd_pose(a) -> None:
    import torch
    texts = _read_texts(a)
    torch.manual_seed(a.seed)
    poses = pose_generator(a.method).generate(texts)
    for t, p in zip(texts, poses):
        _emit({"text": t, "method": a.method, **_pose_record(p)})


# --- motion ----------------------------------------------------------------------------------------

MOTION_METHODS = ("oohmg", "interpolation", "matching-window")
MODEL_FPS = 20.0  # the shipped motion model's frame rate; other --fps values are resampled from it


def _parse_keys(keys: list[str], frames: int) -> list[tuple[int, str]]:
    out, seen = [], set()
    for k in keys:
        frame, sep, text = k.partition(":")
        try:
            f = int(frame)
        except ValueError:
            raise OohmgError(f"--key {k!r}: expected FRAME:TEXT, e.g. --key 30:'arms raised'") from None
        if not sep or not text.strip():
            raise OohmgError(f"--key {k!r}: the text after the colon is empty")
        if not 0 <= f < frames:
            raise OohmgError(f"--key {k!r}: frame {f} is outside the motion (0..{frames - 1})")
        if f in seen:
            raise OohmgError(f"--key {k!r}: frame {f} has two keys")
        seen.add(f)
        out.append((f, text.strip()))
    from .teacher import check_texts
    check_texts([t for _, t in out])
    return sorted(out)


def _motion_outputs(a, n: int) -> list[tuple[Path | None, Path | None]]:
    """Where motion i goes: FILE itself for one motion, FILE_0, FILE_1... for several; checked up front."""
    def paths(arg):
        if not arg:
            return [None] * n
        p = _check_writable(arg)
        return [p] if n == 1 else [p.with_name(f"{p.stem}_{i}{p.suffix}") for i in range(n)]
    for arg, ext in ((a.bvh, ".bvh"), (a.glb, ".glb")):
        if arg and not arg.lower().endswith(ext):
            raise OohmgError(f"{arg}: the file name must end in {ext}")
    return list(zip(paths(a.bvh), paths(a.glb)))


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
    outputs = _motion_outputs(a, len(jobs))
    torch.manual_seed(0)
    if a.method == "oohmg":
        if a.key:
            scale = (model_frames - 1) / max(1, a.frames - 1)
            model_keys = [(round(f * scale), t) for f, t in keys]
            motions = [text2motion.keys_to_motion(model_keys, T=model_frames, initial_pose=not a.no_initial_pose,
                                                  seed=a.seed)]
        else:
            motions = text2motion.text_to_motion([j["text"] for j in jobs], T=model_frames,
                                                 initial_pose=not a.no_initial_pose, seed=a.seed)
        pairs = [(m.pose, m.trans) for m in motions]
    else:
        from . import baselines
        gen = baselines.Interpolation() if a.method == "interpolation" else baselines.MatchingNearestWindow()
        pairs = gen.generate_motions([j["text"] for j in jobs], T=model_frames)
    for job, (pose, trans), (bvh, glb) in zip(jobs, pairs, outputs):
        if abs(a.fps - MODEL_FPS) > 1e-9:
            pose, trans = data.interpolate_frames(pose.float(), trans.float(), torch.arange(len(pose)) / MODEL_FPS,
                                                  torch.arange(a.frames) / a.fps)
        pose, trans = pose[:a.frames].float(), trans[:a.frames].float()
        if bvh:
            export.write_bvh(bvh, pose, trans, fps=a.fps)
        if glb:
            export.write_glb(glb, pose, trans, fps=a.fps)
        _emit({**job, "method": a.method, "fps": a.fps, "joint_names": skeleton.JOINT_NAMES,
               "joints": _round(skeleton.forward_kinematics(pose, trans))})


# --- train -------------------------------------------------------------------------------------------

# stage -> (module, training function, config class, extra keyword arguments, shipped lite weights)
STAGES = {
    "teacher": ("teacher_train", "train_teacher", "TeacherConfig", {}, "teacher/mini.pt"),
    "prior": ("prior", "train_prior", "PriorConfig", {}, "prior/vposer_lite.pt"),
    "tpa": ("tpa", "train_tpa", "TPAConfig", {}, "tpa/tpa_lite.pt"),
    "t2p": ("text2pose", "train_text2pose", "Text2PoseConfig", {"evaluate": "pipeline"}, "text2pose/t2p_wordless_lite.pt"),
    "text2pose": ("text2pose", "train_text2pose", "Text2PoseConfig", {"evaluate": "pipeline"},
                  "text2pose/t2p_wordless_lite.pt"),   # the same stage as t2p, under its module's name
    "motion": ("motion", "train_motion", "MotionConfig", {}, "motion/motion_lite.pt"),
    "motion-vae": ("motion", "train_motion", "MotionConfig", {"vae": True}, "motion/motion_vae_lite.pt"),
}


def _default_out(a) -> Path:
    """lite: the shipped file in assets/ (that is how it was made); paper or quick: runs/STAGE_CONFIG.pt."""
    from .assets import REPO_ROOT, assets_dir
    shipped = STAGES[a.stage][4]
    if a.stage in ("t2p", "text2pose") and a.mode not in (None, "random"):
        shipped = f"text2pose/t2p_{a.mode.replace('+', '_')}_lite.pt"
    if a.config == "lite" and not a.quick and not a.set:
        return assets_dir() / shipped
    suffix = "_quick" if a.quick else ""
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
    return dataclasses.replace(config, **changes)


def cmd_train(a) -> None:
    import importlib
    from .assets import assets_dir
    module, fn, cfg_cls, extra, _ = STAGES[a.stage]
    mod = importlib.import_module(f".{module}", __package__)
    config = getattr(getattr(mod, cfg_cls), a.config)()
    if a.set:
        config = _override(config, a.set)
    out = _check_writable(a.out) if a.out else _default_out(a)
    out.parent.mkdir(parents=True, exist_ok=True)
    kwargs = dict(extra, out=out)
    if a.stage != "teacher":  # the teacher records itself (weights and bank) when it writes into assets/
        kwargs["register"] = out.resolve().is_relative_to(assets_dir().resolve())
    if a.stage in ("t2p", "text2pose"):
        kwargs.update({k: v for k, v in (("mode", a.mode), ("loss", a.loss), ("lambda_l2", a.lambda_l2)) if v is not None})
    from .train import cleanup, init_distributed, is_main
    init_distributed()            # no-op unless launched by torchrun
    try:
        getattr(mod, fn)(config, quick=a.quick, **kwargs)
    finally:
        cleanup()
    if is_main():
        print(f"wrote {out}", file=sys.stderr)


def cmd_experiment(a) -> None:
    from .experiments import run_experiment
    out = _check_writable(a.json) if a.json else None
    rep = run_experiment(a.name, config=a.config, out=out)
    rows = rep["rows"] if a.name != "all" else [r for v in rep["rows"].values() for r in v]
    for row in rows:
        _emit(row)
    if out:
        print(f"wrote {out}", file=sys.stderr)


def cmd_bench(a) -> None:
    from . import bench
    if a.poses < 1 or a.repeats < 1:
        raise OohmgError("bench: --poses and --repeats must be at least 1")
    rep = bench.run(n_poses=a.poses, repeats=a.repeats, threads=a.threads)
    if a.json:
        print(json.dumps(rep, indent=2))
    else:
        print(bench.format_report(rep))


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m oohmg_lite", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    s = sub.add_parser("clip", help="list the mocap clips or print one as JSON")
    s.add_argument("name", nargs="?")
    s.add_argument("--list", action="store_true")
    s.add_argument("--jsonl", action="store_true", help="one JSON object per line (the default output)")
    s.set_defaults(fn=cmd_clip)

    s = sub.add_parser("render", help="render one frame of a clip with the paper's 5-camera rig")
    s.add_argument("--clip", required=True)
    s.add_argument("--frame", type=int, default=0)
    s.add_argument("--out", required=True)
    s.add_argument("--size", type=int, default=224)
    s.set_defaults(fn=cmd_render)

    s = sub.add_parser("demo", help="headless demo: a clip's 5-view render (PNG) and its animation (GIF)")
    s.add_argument("--clip", default="walk")
    s.add_argument("--frame", type=int, default=None)
    s.add_argument("--png", default="demo.png")
    s.add_argument("--gif", default="demo.gif")
    s.add_argument("--size", type=int, default=224)
    s.set_defaults(fn=cmd_demo)

    s = sub.add_parser("retrieve", help="zero-shot retrieval: the bank pose that best matches each text")
    s.add_argument("texts", nargs="*", metavar="TEXT")
    s.add_argument("--file", help="one text per line")
    s.add_argument("--jsonl", action="store_true", help="one JSON object per text (the default output)")
    s.set_defaults(fn=cmd_retrieve)

    s = sub.add_parser("pose", help="text to pose (default: the wordless generator)")
    s.add_argument("texts", nargs="*", metavar="TEXT")
    s.add_argument("--file", help="one text per line")
    s.add_argument("--method", choices=POSE_METHODS, default="wordless")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--jsonl", action="store_true", help="one JSON object per text (the default output)")
    s.set_defaults(fn=cmd_pose)

    s = sub.add_parser("motion", help="text to motion: pose prompts completed by the masked motion model")
    s.add_argument("texts", nargs="*", metavar="TEXT", help="each text gives one motion (its pose in the middle)")
    s.add_argument("--file", help="one text per line")
    s.add_argument("--key", action="append", metavar="FRAME:TEXT", help="a key pose at a frame (repeatable): one motion")
    s.add_argument("--frames", type=int, default=60,
                   help="frames at --fps (default 60); at most 60 s of motion: 1201 frames at 20 fps, 1801 at 30; "
                        "past 3 s the model works window by window")
    s.add_argument("--fps", type=float, default=MODEL_FPS)
    s.add_argument("--seed", type=int, default=None,
                   help="sample the motion latent with this seed (default: latent 0, the paper's inference)")
    s.add_argument("--no-initial-pose", action="store_true", help="leave out the prior's initial pose at frame 0")
    s.add_argument("--method", choices=MOTION_METHODS, default="oohmg")
    s.add_argument("--jsonl", action="store_true", help="one JSON object per motion (the default output)")
    s.add_argument("--bvh", metavar="FILE", help="also write BVH (FILE_0.bvh, FILE_1.bvh... for several)")
    s.add_argument("--glb", metavar="FILE", help="also write a glTF binary of the mannequin's animation")
    s.set_defaults(fn=cmd_motion)

    s = sub.add_parser("train", help="train a stage from scratch (resumable; runs under torchrun too)",
                       description="Train one stage. --config lite runs in minutes on a laptop CPU; --config paper "
                                   "uses the paper's sizes. Launch with `torchrun --nproc_per_node=N -m oohmg_lite "
                                   "train ...` for data-parallel training.")
    s.add_argument("stage", choices=list(STAGES))
    s.add_argument("--config", choices=["lite", "paper"], default="lite")
    s.add_argument("--quick", action="store_true", help="a smoke run of about a minute")
    s.add_argument("--out", help="where to write the weights (default: the stage's own; assets/ for shipped ones)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field (repeatable)")
    s.add_argument("--mode", choices=["random", "text", "random+text"], help="t2p: wordless (random) or text features")
    s.add_argument("--loss", choices=["tpa", "score"], help="t2p: L_TPA (contrastive) or Score")
    s.add_argument("--lambda-l2", dest="lambda_l2", type=float, help="t2p: weight of the latent L2 penalty")
    s.set_defaults(fn=cmd_train)

    s = sub.add_parser("experiment", help="the paper's tables from scratch (Table 1, Table 2's question, Text vs Random, "
                                          "methods); one JSON row per line")
    s.add_argument("name", choices=["lambda", "text-vs-random", "score-vs-tpa", "methods", "all"])
    s.add_argument("--config", choices=["quick", "notebook", "lite", "paper"], default="lite")
    s.add_argument("--json", metavar="OUT", help="also write the whole report as JSON")
    s.set_defaults(fn=cmd_experiment)

    s = sub.add_parser("bench", help="speed of each stage, measured side by side in one run (ratios)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--poses", type=int, default=32)
    s.add_argument("--repeats", type=int, default=3)
    s.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    s.set_defaults(fn=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        args.fn(args)
    except OohmgError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    return 0
