"""Issue 14, as a user meets it: training killed with SIGKILL resumes, one command's files are all or
nothing, bad output paths fail before the work, and every mistake is one line with exit status 2.

Every command runs in a real subprocess (``python -m oohmg_lite``), on one thread.
"""
import importlib
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from oohmg_lite import cli, train
from oohmg_lite.errors import OohmgError

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def run(*args, timeout=300, **kw):
    return subprocess.run([sys.executable, "-m", "oohmg_lite", *args], capture_output=True, timeout=timeout,
                          env=ENV, **({"text": True} if "input" not in kw else {}) | kw)


PROGRESS = re.compile(r"\| *\d+/\d+ \[")


def assert_clean_error(out, *needles):
    err = out.stderr if isinstance(out.stderr, str) else out.stderr.decode("utf-8", "replace")
    assert out.returncode == 2, (out.returncode, err)
    lines = [line for line in err.replace("\r", "\n").strip().splitlines()
             if line.strip() and not PROGRESS.search(line)]  # a training's progress bar is not an error line
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


# --- 1. training resumes after SIGKILL, in every stage ---------------------------------------------------

# tiny runs of 120 steps, a checkpoint every 10; TPA without the poses that need the renderer
STAGE_ARGS = {
    "prior": ["--set", "steps=120", "--set", "batch_size=8"],
    "tpa": ["--set", "steps=120", "--set", "n_prior=0", "--set", "n_perturbed=0", "--set", "n_concept=0",
            "--set", "n_generated=0"],
    "t2p": ["--set", "iters_per_epoch=120"],
    "motion": ["--set", "steps=120"],
    "motion-vae": ["--set", "steps=120"],
}
STEPS = 120


def reference_weights(stage: str) -> dict:
    """The same run, uninterrupted, in this process (without t2p's slow rendered evaluation)."""
    module, fn, _, extra, _ = cli.STAGES[stage]
    mod = importlib.import_module(f"oohmg_lite.{module}")
    config = cli._stage_config(cli.build_parser().parse_args(["train", stage, "--quick", *STAGE_ARGS[stage]]), mod)
    extra = {**extra, "evaluate": False} if "evaluate" in extra else extra
    return {k: v.float() for k, v in getattr(mod, fn)(config, progress=False, **extra).state_dict().items()}


@pytest.mark.parametrize("stage", list(STAGE_ARGS))
def test_train_killed_resumes_to_the_uninterrupted_weights(tmp_path, stage, one_thread):
    out = tmp_path / "w.pt"
    ckpt = cli.checkpoint_path(out)
    assert ckpt == tmp_path / "w.pt.ckpt"
    cmd = [sys.executable, "-m", "oohmg_lite", "train", stage, "--quick", *STAGE_ARGS[stage], "--out", str(out),
           "--ckpt-every", "10"]
    with open(tmp_path / "killed.log", "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=log, env=ENV)
        deadline = time.time() + 240
        while not ckpt.exists():
            assert proc.poll() is None, f"the run ended before its first checkpoint: {(tmp_path / 'killed.log').read_text()[-500:]}"
            assert time.time() < deadline
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    killed_at = torch.load(ckpt, weights_only=True)["step"]
    assert 10 <= killed_at < STEPS and killed_at % 10 == 0 and not out.exists()
    # what a kill in the middle of a write leaves behind
    stale = [tmp_path / ".w.pt.a1b2c3.tmp", tmp_path / ".w.pt.ckpt.x_9z.tmp"]
    for p in stale:
        p.write_bytes(b"half a file")

    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=ENV)
    assert done.returncode == 0, done.stderr[-2000:]
    counts = [int(n) for n in re.findall(rf"(\d+)/{STEPS}\b", done.stderr)]
    assert counts and counts[0] >= killed_at and counts[-1] == STEPS   # it went on from the checkpoint
    assert sorted(p.name for p in tmp_path.iterdir()) == ["killed.log", "w.pt"]  # checkpoint and temporaries gone
    got = train.read_weights(out)["model"]
    want = reference_weights(stage)
    assert set(got) == set(want)
    for k, v in want.items():
        assert torch.allclose(got[k].float(), v, rtol=0, atol=1e-6), (stage, k, (got[k].float() - v).abs().max())


def test_train_quick_keeps_set_and_refuses_foreign_flags(tmp_path):
    out = tmp_path / "p.pt"
    r = run("train", "prior", "--quick", "--set", "steps=3", "--set", "hidden=16", "--out", str(out))
    assert r.returncode == 0, r.stderr
    cfg = train.read_weights(out)["config"]
    assert (cfg["steps"], cfg["hidden"], cfg["batch_size"]) == (3, 16, 64)   # the overrides, on quick()'s batch
    assert not cli.checkpoint_path(out).exists()
    assert_clean_error(run("train", "prior", "--mode", "text", "--out", str(tmp_path / "x.pt")), "--mode", "t2p only")
    assert_clean_error(run("train", "motion", "--lambda-l2", "0.2", "--out", str(tmp_path / "x.pt")), "--lambda-l2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.pt"]


def test_train_refuses_a_checkpoint_of_other_settings(tmp_path):
    out = tmp_path / "p.pt"
    ckpt = cli.checkpoint_path(out)
    args = ["train", "prior", "--quick", "--set", "steps=40", "--out", str(out), "--ckpt-every", "10"]
    # a checkpoint of the same command with w_kl 0.5: same shapes, so only the config check can tell
    module = importlib.import_module("oohmg_lite.prior")
    config = cli._stage_config(cli.build_parser().parse_args(args[:2] + ["--quick", "--set", "steps=40",
                                                                         "--set", "w_kl=0.5"]), module)

    class Stop(Exception):
        pass

    def stop(step, model, logs):
        if step >= 10:
            raise Stop
    import oohmg_lite.prior as P
    pools = P.training_poses(config.seed)
    with pytest.raises(Stop):
        train.fit(P.PosePrior(config), P.make_batch_fn(pools, config), lambda m, b: P.prior_loss(m, b, config),
                  steps=config.steps, lr=config.lr, batch_size=config.batch_size, weight_decay=config.weight_decay,
                  ckpt_path=ckpt, config=config, ckpt_every=10, progress=False, seed=config.seed,
                  log_every=max(1, min(50, config.steps // 20)), callback=stop)
    assert_clean_error(run(*args), "config.w_kl: checkpoint 0.5 vs now", "delete the checkpoint")
    assert ckpt.exists() and not out.exists()


# --- 3. output paths checked before the work --------------------------------------------------------------

@pytest.mark.parametrize("args,needles", [
    (("train", "prior", "--set", "steps=100000", "--out", "DIR"), ["is a directory"]),
    (("train", "prior", "--set", "steps=100000", "--out", "/proc/x.pt"), ["cannot write /proc/x.pt"]),
    (("experiment", "lambda", "--config", "quick", "--json", "/proc/x.json"), ["cannot write /proc/x.json"]),
    (("experiment", "lambda", "--config", "quick", "--json", "DIR"), ["is a directory"]),
    (("motion", "kick", "--glb", "/proc/x.glb"), ["cannot write /proc/x.glb"]),
])
def test_bad_output_paths_fail_before_the_work(tmp_path, args, needles):
    (tmp_path / "d").mkdir()
    args = [str(tmp_path / "d") if a == "DIR" else a for a in args]
    clock = time.time()
    out = run(*args)
    assert_clean_error(out, *needles)
    assert time.time() - clock < 60 and out.stdout == ""   # 100000 steps would take minutes
    assert [p.name for p in tmp_path.iterdir()] == ["d"] and not any((tmp_path / "d").iterdir())


# --- 2. one command's outputs: all or nothing -----------------------------------------------------------

def test_motion_outputs_all_or_nothing(tmp_path):
    ok = tmp_path / "ok.bvh"
    ok.write_text("old")
    out = run("motion", "kick", "--bvh", str(ok), "--glb", "/proc/x.glb")
    assert_clean_error(out, "/proc/x.glb")
    assert ok.read_text() == "old" and out.stdout == ""
    (tmp_path / "m_1.bvh").mkdir()
    out = run("motion", "kick", "wave", "--bvh", str(tmp_path / "m.bvh"))
    assert_clean_error(out, "m_1.bvh", "is a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m_1.bvh", "ok.bvh"] and out.stdout == ""
    # and when everything can be written, everything is; a killed run's half-written file goes
    (tmp_path / ".n_0.bvh.k1ll3d.tmp").write_text("half")
    out = run("motion", "kick", "wave", "--frames", "20", "--bvh", str(tmp_path / "n.bvh"),
              "--glb", str(tmp_path / "n.glb"))
    assert out.returncode == 0, out.stderr
    assert len(out.stdout.splitlines()) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m_1.bvh", "n_0.bvh", "n_0.glb", "n_1.bvh", "n_1.glb",
                                                           "ok.bvh"]


def _file_size_limit(n_bytes):
    """In the child: writing a file past ``n_bytes`` fails with EFBIG (a full disk, for one file)."""
    def limit():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, n_bytes))
    return limit


def test_motion_write_failing_halfway_keeps_the_old_files(tmp_path):
    """Two motions: motion 0's BVH (18 KB) is written, then its GLB (140 KB) fails. The old BVH stays,
    nothing new appears, not even a JSON line."""
    bvh = tmp_path / "m.bvh"
    (tmp_path / "m_0.bvh").write_text("old 0")
    out = subprocess.run([sys.executable, "-m", "oohmg_lite", "motion", "kick", "wave", "--frames", "20",
                          "--bvh", str(bvh), "--glb", str(tmp_path / "m.glb")], capture_output=True, text=True,
                         timeout=300, env=ENV, preexec_fn=_file_size_limit(60_000))
    assert_clean_error(out, "cannot write", "m_0.glb", "too large")
    assert out.stdout == "" and (tmp_path / "m_0.bvh").read_text() == "old 0"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m_0.bvh"]


def test_demo_and_render_outputs(tmp_path):
    (tmp_path / "g.gif").mkdir()
    png = tmp_path / "demo.png"
    assert_clean_error(run("demo", "--png", str(png), "--gif", str(tmp_path / "g.gif"), "--size", "32"),
                       "is a directory")
    assert_clean_error(run("render", "--clip", "walk", "--out", str(tmp_path / "x.txt")), "must end in .png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.gif"]
    # a replaced file keeps its permissions
    png.write_bytes(b"old")
    png.chmod(0o600)
    out = run("render", "--clip", "walk", "--out", str(png), "--size", "32")
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.png", "g.gif"]


# --- 4. the last tracebacks, now one line -----------------------------------------------------------------

@pytest.mark.parametrize("args,needles", [
    ((b"retrieve", b"a \xff b"), ["not valid UTF-8"]),
    ((b"pose", b"a \xff b"), ["not valid UTF-8"]),
    ((b"motion", b"kick", b"--seed", b"99999999999999999999"), ["--seed", "2**63"]),
    ((b"train", b"prior", b"--set", b"lr=nan"), ["lr=nan", "finite"]),
    ((b"train", b"prior", b"--set", b"hidden=0"), ["hidden=0", "at least 1"]),
    ((b"train", b"prior", b"--set", b"seed=99999999999999999999"), ["seed", "2**63"]),
    ((b"train", b"motion", b"--quick", b"--set", b"heads=3", b"--out", b"OUT"), ["divisible by heads=3"]),
    ((b"train", b"prior", b"--quick", b"--set", b"frac_concept=2", b"--out", b"OUT"),     # caught by cmd_train
     ["--set frac_concept=2 failed", "check those values"]),
    ((b"train", b"prior", b"--ckpt-every", b"0"), ["--ckpt-every"]),
    ((b"train", b"teacher", b"--ckpt-every", b"5"), ["its own checkpoint"]),
    ((b"bench", b"--threads", b"-3"), ["--threads", "-3"]),
    ((b"bench", b"--threads", b"0"), ["--threads", "at least 1"]),
    ((b"pose", b"\xe2\x80\x8b"), ["only invisible characters"]),                   # a zero-width space
    ((b"motion", b"--key", b"1_0:arms up"), ["digits 0-9"]),
    ((b"motion", b"--key", b"0:standing", b"--key", b"1:arms up", b"--fps", b"60", b"--frames", b"30"),
     ["--key frames 0 and 1", "3 frames apart"]),
    ((b"pose", b"kick", b"--seed", b"7"), ["--seed changes nothing"]),
    ((b"motion", b"kick", b"--method", b"interpolation", b"--seed", b"3"), ["--method oohmg only"]),
    ((b"motion", b"kick", b"--method", b"matching-window", b"--no-root-path"), ["--no-root-path", "--method oohmg only"]),
    ((b"motion", b"kick", b"--method", b"interpolation", b"--no-fix-feet"), ["--no-fix-feet", "--method oohmg only"]),
    ((b"clip", b"walk", b"--list"), ["not both"]),
    ((b"motion", b"kick", b"--method", b"interpolation", b"--frames", b"100000"), ["at most"]),   # was 55 MB
])
def test_mistakes_are_one_line(tmp_path, args, needles):
    args = [str(tmp_path / "o.pt").encode() if a == b"OUT" else a for a in args]
    out = subprocess.run([os.fsencode(sys.executable), b"-m", b"oohmg_lite", *args], capture_output=True,
                         timeout=300, env=ENV)
    assert_clean_error(out, *needles)
    assert out.stdout == b"" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [("clip", "--list"), ("pose", "a person kicking")])
def test_full_disk_is_one_line(args):
    with open("/dev/full", "w") as full:
        out = subprocess.run([sys.executable, "-m", "oohmg_lite", *args], stdout=full, stderr=subprocess.PIPE,
                             text=True, timeout=300, env=ENV)
    assert_clean_error(out, "cannot write the output", "No space left")


def test_truncated_bank_is_refused(tmp_path):
    from oohmg_lite.assets import asset_path
    from oohmg_lite.teacher import load_bank
    whole = asset_path("bank/bank.npz").read_bytes()
    cut = tmp_path / "bank.npz"
    cut.write_bytes(whole[:len(whole) // 2])
    with pytest.raises(OohmgError, match=r"pose bank .* cannot be read: \S"):
        load_bank(cut)
    cut.write_bytes(b"")
    with pytest.raises(OohmgError, match="cannot be read"):
        load_bank(cut)


# --- 8. texts as typed ------------------------------------------------------------------------------------

def test_byte_order_mark_is_not_part_of_the_text(tmp_path):
    f = tmp_path / "t.txt"
    f.write_bytes("\ufeffarms raised above the head\nhands on the hips\n".encode("utf-8"))
    out = run("pose", "--file", str(f), "--method", "matching")
    assert out.returncode == 0, out.stderr
    assert [json.loads(line)["text"] for line in out.stdout.splitlines()] == ["arms raised above the head",
                                                                              "hands on the hips"]
    out = run("retrieve", "\ufeffhands on the hips")
    assert out.returncode == 0 and json.loads(out.stdout)["text"] == "hands on the hips"


def test_long_file_in_batches_gives_every_line_as_one_at_a_time(tmp_path):
    texts = [f"a person raising the left arm {i}" for i in range(cli.BATCH + 6)]
    f = tmp_path / "t.txt"
    f.write_text("\n".join(texts))
    out = run("retrieve", "--file", str(f))
    assert out.returncode == 0, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert [o["text"] for o in lines] == texts
    one = json.loads(run("retrieve", texts[-1]).stdout)
    assert one["score"] == lines[-1]["score"] and np.allclose(one["joints"], lines[-1]["joints"])  # batch-independent


def test_help_states_the_limits_and_what_each_flag_does(capsys):
    def help_of(*cmd):
        with pytest.raises(SystemExit):
            cli.main([*cmd, "--help"])
        return " ".join(capsys.readouterr().out.split())
    assert "the baselines never add one" in help_of("motion") and "oohmg only" in help_of("motion")
    assert "every pose method is deterministic" in help_of("pose")
    for cmd in ("retrieve", "pose", "motion"):
        assert "at most 1000 characters" in help_of(cmd) and f"{cli.BATCH} texts at a time" in help_of(cmd)
    assert "rerunning the same command after a crash resumes" in help_of("train", "prior")
