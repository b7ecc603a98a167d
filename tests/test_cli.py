"""The command line's JSON-lines contract and its errors, run as a user runs it."""
import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from oohmg_lite import skeleton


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


@pytest.mark.parametrize("args,needles", [
    (("clip", "moonwalk"), ["moonwalk", "walk", "backflip"]),
    (("render", "--clip", "moonwalk", "--out", "X"), ["moonwalk", "known clips"]),
    (("render", "--clip", "walk", "--frame", "100000", "--out", "X"), ["frame 100000", "out of range"]),
    (("render", "--clip", "walk", "--frame", "-1", "--out", "X"), ["out of range"]),
    (("render", "--clip", "walk", "--out", "/nonexistent-dir/x.png"), ["cannot write"]),
    (("clip",), ["--list"]),
    (("train", "nothing"), ["invalid choice"]),
])
def test_bad_input_one_line_no_file(tmp_path, args, needles):
    args = tuple(str(tmp_path / "out.png") if a == "X" else a for a in args)
    out = run(*args)
    assert_clean_error(out, *needles)
    assert list(tmp_path.iterdir()) == []
