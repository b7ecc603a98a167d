"""The command line's JSON-lines contract and its errors, run as a user runs it."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from oohmg_lite import skeleton
from test_motion_train import write_amass  # a helper, not a test: nothing is collected twice


def run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "oohmg_lite", *args], capture_output=True, text=True, timeout=timeout)


def assert_clean_error(out, *needles):
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), out.stderr
    assert "Traceback" not in out.stderr
    for n in needles:
        assert n in lines[0]


def test_clip_list():
    out = run("clip", "--list")
    names = out.stdout.split()
    assert out.returncode == 0 and len(names) == 15
    assert {"walk", "run", "backflip", "cartwheel", "getup_facedown"} <= set(names)


def test_clip_list_jsonl():
    objs = [json.loads(line) for line in run("clip", "--list", "--jsonl").stdout.splitlines()]
    assert len(objs) == 15 and all(set(o) == {"name", "fps", "frames"} for o in objs)
    walk = next(o for o in objs if o["name"] == "walk")
    assert walk["fps"] > 0 and walk["frames"] == len(json.loads(run("clip", "walk").stdout)["joints"])


def test_clip_jsonl_contract():
    out = run("clip", "walk", "--jsonl")
    lines = out.stdout.strip().splitlines()
    assert out.returncode == 0 and len(lines) == 1
    obj = json.loads(lines[0])
    assert set(obj) == {"name", "fps", "joint_names", "joints"}
    assert obj["name"] == "walk" and obj["joint_names"] == skeleton.JOINT_NAMES
    j = np.array(obj["joints"])
    assert j.ndim == 3 and j.shape[1:] == (24, 3) and j.shape[0] > 20
    head, ankle = skeleton.JOINT_INDEX["head"], skeleton.JOINT_INDEX["left_ankle"]
    assert (j[:, head, 1] > 1.4).all() and (j[:, ankle, 1] < 0.4).all()   # metres, y up
    assert j[:, :, 1].min(1).max() < 0.15                                    # a foot on the floor in every frame
    assert np.linalg.norm(j[-1, 0, [0, 2]] - j[0, 0, [0, 2]]) > 1.0          # the walk travels


def test_render_writes_five_views(tmp_path):
    png = tmp_path / "walk.png"
    out = run("render", "--clip", "walk", "--frame", "5", "--out", str(png), "--size", "64")
    assert out.returncode == 0, out.stderr
    img = np.asarray(Image.open(png))
    assert img.shape == (64, 320, 3)
    for k in range(5):  # a body in every view, on a white background
        view = img[:, 64 * k:64 * (k + 1)]
        assert (view.min(-1) < 200).mean() > 0.03 and (view[0] == 255).all()


def test_motion_root_path_on_the_command_line():
    """15 s of a held pose: the pelvis stays with the root path (the default) and wanders without it. The
    default also stands the body on the floor (feet.clean_feet: no frame's lowest joint below the sole);
    ``--no-fix-feet`` keeps the model's own height and legs, which (since the position loss, notebook 04
    section 7) stand near the floor by themselves, inside the mocap's own range of floors (-0.004 to +0.086 m;
    measured: median +0.033 m for this text with the generator's pose after the Matching pull, +0.016 m
    before; the earlier motion weights sank to -0.10 m), and the clean-up moves them (measured: 0.45 m at most,
    a foot held still by IK)."""
    drift, floor, joints = {}, {}, {}
    for flag in ((), ("--no-root-path",), ("--no-fix-feet",)):
        (o,) = _lines(run("motion", "a person squatting down low", "--frames", "301", "--jsonl", *flag))
        joints[flag] = j = np.array(o["joints"])
        pelvis = j[:, 0, [0, 2]]
        drift[flag] = float(np.linalg.norm(pelvis - pelvis[0], axis=-1).max())
        floor[flag] = float(np.median(j[..., 1].min(-1)))
    assert drift[()] < 0.05 and drift[("--no-root-path",)] > 0.5 and drift[("--no-fix-feet",)] < 0.05, drift
    from oohmg_lite.feet import SOLE
    assert SOLE - 1e-3 <= floor[()] < 0.05 and -0.03 < floor[("--no-fix-feet",)] < 0.09, floor
    moved = float(np.abs(joints[()] - joints[("--no-fix-feet",)]).max())
    assert 1e-3 < moved < 1.0, moved            # the clean-up did something; no joint moved a metre


@pytest.mark.parametrize("args,needles", [
    (("clip", "moonwalk"), ["moonwalk", "walk", "backflip"]),
    (("render", "--clip", "moonwalk", "--out", "X"), ["moonwalk", "known clips"]),
    (("render", "--clip", "walk", "--frame", "100000", "--out", "X"), ["frame 100000", "out of range"]),
    (("render", "--clip", "walk", "--frame", "-1", "--out", "X"), ["out of range"]),
    (("render", "--clip", "walk", "--out", "/nonexistent-dir/x.png"), ["cannot write"]),
    (("clip",), ["--list"]),
    (("render", "--clip", "walk", "--size", "0", "--out", "X"), ["--size", "[8, 4096]"]),
    (("demo", "--size", "5000", "--png", "X"), ["--size", "[8, 4096]"]),
    (("train", "nothing"), ["invalid choice"]),
])
def test_bad_input_one_line_no_file(tmp_path, args, needles):
    args = tuple(str(tmp_path / "out.png") if a == "X" else a for a in args)
    out = run(*args)
    assert_clean_error(out, *needles)
    assert list(tmp_path.iterdir()) == []


# --- texts in: retrieve, pose, motion ------------------------------------------------------------------

def _lines(out):
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.strip().splitlines()]


def test_retrieve_contract_and_order(tmp_path):
    texts = ["both arms raised high above the head", "a deep squat, knees fully bent"]
    f = tmp_path / "texts.txt"
    f.write_text("\n".join(texts) + "\n\n")
    for out in (run("retrieve", *texts, "--jsonl"), run("retrieve", "--file", str(f), "--jsonl")):
        objs = _lines(out)
        assert [o["text"] for o in objs] == texts
        for o in objs:
            assert set(o) == {"text", "score", "joint_names", "joints"} and -1 <= o["score"] <= 1
            j = np.array(o["joints"])
            assert j.shape == (24, 3) and np.allclose(j[0], 0)       # body frame: pelvis at the origin
        arms_up, squat = (np.array(o["joints"]) for o in objs)
        head, wrists = skeleton.JOINT_INDEX["head"], [skeleton.JOINT_INDEX[n] for n in ("left_wrist", "right_wrist")]
        assert (arms_up[wrists, 1] > arms_up[head, 1]).all()          # the retrieved pose has its hands up
        assert squat[head, 1] - squat[:, 1].min() < arms_up[head, 1] - arms_up[:, 1].min() - 0.2   # and is lower


def test_pose_contract_default_wordless():
    objs = _lines(run("pose", "arms raised above the head", "--jsonl"))
    o = objs[0]
    assert set(o) == {"text", "method", "joint_names", "axis_angle", "joints"} and o["method"] == "wordless"
    aa, j = np.array(o["axis_angle"]), np.array(o["joints"])
    assert aa.shape == (24, 3) and j.shape == (24, 3) and np.allclose(j[0], 0)
    fk = skeleton.forward_kinematics(torch.tensor(aa, dtype=torch.float32)).numpy()
    assert np.allclose(fk, j, atol=2e-4)                               # joints are the FK of the axis-angle
    again = _lines(run("pose", "arms raised above the head", "--jsonl"))[0]
    assert again["axis_angle"] == o["axis_angle"]                      # deterministic


def test_pose_starts_applies_to_vposer_optimize_only():
    objs = _lines(run("pose", "kneeling on the ground", "--method", "vposer-optimize", "--starts", "3", "--jsonl"))
    assert len(objs) == 1 and objs[0]["method"] == "vposer-optimize" and np.array(objs[0]["joints"]).shape == (24, 3)
    assert_clean_error(run("pose", "x", "--starts", "3"), "--starts applies to --method vposer-optimize")
    assert_clean_error(run("pose", "x", "--method", "vposer-optimize", "--starts", "0"), "--starts", "[1, 64]")


def test_pose_refine_steps_applies_to_the_generators_only():
    """--refine-steps: the generators' steps of TPA from their answer (default the file's, 5); 0 is the
    network's own answer, so it gives another pose; the other methods refuse it."""
    def joints(*extra):
        (o,) = _lines(run("pose", "touching the toes with straight legs", "--jsonl", *extra))
        return np.array(o["joints"])
    default, five, none = joints(), joints("--refine-steps", "5"), joints("--refine-steps", "0")
    assert np.array_equal(default, five) and not np.allclose(default, none, atol=1e-3)
    assert_clean_error(run("pose", "x", "--method", "matching", "--refine-steps", "2"),
                       "--refine-steps applies to the generators")
    assert_clean_error(run("pose", "x", "--refine-steps", "-1"), "--refine-steps", "[0, 100]")


def test_pose_seed_draws_other_starts():
    """--seed seeds VPoserOptimize's extra starts (default 0, the seed of ``VPoserOptimize(starts=N)``):
    another seed, another pose; with one start, or another method, it changes nothing and is refused."""
    def joints(*extra):
        (o,) = _lines(run("pose", "kicking forward with the right leg", "--method", "vposer-optimize",
                          "--starts", "3", "--jsonl", *extra))
        return np.array(o["joints"])
    assert not np.allclose(joints(), joints("--seed", "7"), atol=1e-3)
    assert_clean_error(run("pose", "x", "--seed", "3"), "--seed changes nothing", "--starts")
    assert_clean_error(run("pose", "x", "--method", "vposer-optimize", "--seed", "3"), "--seed changes nothing")


def test_text_errors_name_the_line_or_argument(tmp_path):
    f = tmp_path / "texts.txt"
    f.write_text("a person kneeling\n\n   \n" + "a" * 1500 + "\n")
    assert_clean_error(run("pose", "--file", str(f)), f"{f} line 4 has 1500 characters")
    assert_clean_error(run("pose", "kneeling", "\u200b"), "TEXT 2 has only invisible characters")
    assert_clean_error(run("pose", "   "), "the text is empty")


def test_motion_contract_keys_and_export(tmp_path):
    bvh = tmp_path / "m.bvh"
    out = run("motion", "--key", "0:standing still", "--key", "40:both arms raised", "--frames", "45", "--fps", "30",
              "--bvh", str(bvh), "--jsonl")
    (o,) = _lines(out)
    assert set(o) == {"keys", "method", "fps", "joint_names", "joints"} and o["fps"] == 30
    assert [k["frame"] for k in o["keys"]] == [0, 40]
    j = np.array(o["joints"])
    assert j.shape == (45, 24, 3)
    from oohmg_lite import export
    names, parents, offsets, fps, pose, trans = export.read_bvh(bvh)
    assert abs(fps - 30) < 1e-6 and pose.shape[0] == 45


@pytest.mark.parametrize("args,needles", [
    (("pose", ""), ["empty"]),
    (("pose", "x" * 1001), ["1001 characters"]),
    (("pose", "--file", "/nonexistent/texts.txt"), ["cannot read"]),
    (("pose", "kick", "--method", "telepathy"), ["invalid choice"]),
    (("retrieve",), ["at least one TEXT"]),
    (("motion", "--key", "60:arms up", "--frames", "60"), ["outside the motion"]),
    (("motion", "--key", "nope"), ["FRAME:TEXT"]),
    (("motion", "kick", "--frames", "1202"), ["at most 60 s"]),
    (("motion", "kick", "--bvh", "/nonexistent-dir/x.bvh"), ["cannot write"]),
])
def test_text_commands_bad_input(args, needles):
    assert_clean_error(run(*args), *needles)


# --- train motion --amass ------------------------------------------------------------------------------

@pytest.mark.parametrize("stage", ["motion", "motion-vae"])
def test_train_motion_on_amass_records_the_clips(tmp_path, stage):
    """A quick run (5 steps) on two AMASS files besides the shipped clips: the weights' meta names them."""
    d = tmp_path / "amass"
    (d / "sub").mkdir(parents=True)
    write_amass(d / "sub" / "walk_poses.npz", T=241, fps=60)    # 81 frames at 20 fps
    write_amass(d / "jog.npz", T=121, fps=120)                  # 21
    out = tmp_path / "m.pt"
    res = run("train", stage, "--quick", "--amass", str(d), "--out", str(out), "--set", "steps=5")
    assert res.returncode == 0, res.stderr
    assert "trained on 2 AMASS clips" in res.stderr
    from oohmg_lite.train import read_weights
    meta = read_weights(out)["meta"]
    assert meta["amass"] == {"paths": [str(d)], "clips": 2, "frames": 102, "seconds": 5.1, "fps": 20.0,
                             "skipped": []}
    if stage == "motion":  # 12 shipped clips in training (3 held out) and 2 AMASS ones, mirrored, at 5 speeds
        assert meta["held_out"]["train_3keys"]["sequences"] == (12 + 2) * 2 * 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["amass", "m.pt"]   # the checkpoint is gone


@pytest.mark.parametrize("case,needles", [
    ("missing", ["AMASS path", "nowhere", "does not exist"]),
    ("empty", ["AMASS folder", "holds no motion .npz"]),
    ("corrupt", ["cannot read AMASS file", "bad.npz"]),
    ("no poses", ["AMASS file", "shape_only.npz", "no 'poses'"]),
    ("too short", ["no AMASS clip", "lasts 8 frames"]),
    ("tpa", ["--amass", "not of train tpa"]),
])
def test_train_amass_bad_input_one_line_no_file(tmp_path, case, needles):
    d = tmp_path / "in"
    d.mkdir()
    if case == "corrupt":
        write_amass(d / "good.npz")
        (d / "bad.npz").write_bytes(b"not a zip file")
    elif case == "no poses":
        np.savez(d / "shape_only.npz", betas=np.zeros(16))
    elif case in ("too short", "tpa"):
        write_amass(d / "blip.npz", T=10, fps=60)
    path = d / "nowhere" if case == "missing" else d
    outdir = tmp_path / "out"
    outdir.mkdir()
    res = run("train", "tpa" if case == "tpa" else "motion", "--quick", "--amass", str(path),
              "--out", str(outdir / "m.pt"))
    assert_clean_error(res, *needles)
    assert list(outdir.iterdir()) == []


def test_train_on_amass_never_replaces_the_shipped_weights():
    """Without --out, `train motion` (lite) writes the shipped assets/motion/motion_lite.pt; with --amass it
    writes runs/ instead, as --quick and --set do."""
    from oohmg_lite import cli
    from oohmg_lite.assets import REPO_ROOT, assets_dir
    a = cli.build_parser().parse_args(["train", "motion"])
    assert cli._default_out(a) == assets_dir() / "motion/motion_lite.pt"
    a = cli.build_parser().parse_args(["train", "motion", "--amass", "x", "--amass", "y"])
    assert a.amass == ["x", "y"] and cli._default_out(a) == REPO_ROOT / "runs" / "motion_lite_amass.pt"
