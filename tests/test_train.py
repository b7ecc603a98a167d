"""The shared training loop: loss falls, resume == uninterrupted, bad checkpoints, torchrun == one process."""
import dataclasses
import importlib.util
import math
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from oohmg_lite import train
from oohmg_lite.errors import OohmgError
from oohmg_lite.nets import ResNetMLP

HERE = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location("ddp_worker", HERE / "ddp_worker.py")
worker = importlib.util.module_from_spec(spec)
spec.loader.exec_module(worker)


def regression_batch(step, batch_size, g):
    x = torch.randn(batch_size, 3, generator=g)
    return x, torch.sin(x).sum(-1, keepdim=True)


def mse(model, batch):
    x, y = batch
    return ((model(x) - y) ** 2).mean()


def small_net(dropout=0.1):
    torch.manual_seed(0)
    return ResNetMLP(3, 1, hidden=32, blocks=2, dropout=dropout)


def params(model):
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def test_loss_falls_and_lr_follows_cosine():
    model = small_net()
    h = train.fit(model, regression_batch, mse, steps=150, lr=3e-3, batch_size=64, log_every=10, progress=False)
    assert h["step"] == list(range(10, 151, 10))
    assert h["loss"][-1] < 0.1 * h["loss"][0], h["loss"]
    # CosineAnnealingLR(T_max=steps): lr after s steps is lr (1 + cos(pi s / T)) / 2, reaching 0 at the end
    for s, lr in zip(h["step"], h["lr"]):
        assert lr == pytest.approx(3e-3 * (1 + math.cos(math.pi * s / 150)) / 2, abs=1e-9)
    assert h["lr"][-1] == pytest.approx(0.0, abs=1e-12)


def test_global_rng_restored_and_runs_reproducible():
    torch.manual_seed(123)
    want = torch.rand(3)
    torch.manual_seed(123)
    model_a = small_net()
    torch.manual_seed(123)
    train.fit(model_a, regression_batch, mse, steps=5, lr=1e-3, batch_size=8, progress=False)
    assert torch.equal(torch.rand(3), want)  # fit's per-step reseeding does not leak out
    model_b = small_net()
    train.fit(model_b, regression_batch, mse, steps=5, lr=1e-3, batch_size=8, progress=False)
    assert all(torch.equal(a, b) for a, b in zip(params(model_a).values(), params(model_b).values()))


class Stop(Exception):
    pass


def test_resume_equals_uninterrupted(tmp_path):
    """Kill a run at step 7 (last checkpoint at 6), rerun it: same parameters as a run never stopped.

    The net has dropout 0.1, so this also checks that the per-step reseeding makes dropout resumable.
    """
    kw = dict(steps=12, lr=2e-3, batch_size=16, weight_decay=0.01, log_every=1, seed=3, progress=False)
    ref = small_net()
    h_ref = train.fit(ref, regression_batch, mse, **kw)
    init = params(small_net())
    assert max((params(ref)[k] - init[k]).abs().max() for k in init) > 1e-3  # training moved the weights

    ckpt = tmp_path / "run.pt"

    def kill_at_7(step, model, logs):
        if step == 7:
            raise Stop

    with pytest.raises(Stop):
        train.fit(small_net(), regression_batch, mse, ckpt_path=ckpt, ckpt_every=3, callback=kill_at_7, **kw)
    assert torch.load(ckpt, weights_only=True)["step"] == 6
    resumed = small_net()
    h = train.fit(resumed, regression_batch, mse, ckpt_path=ckpt, ckpt_every=3, config={"name": "t"}, **kw)
    for k, v in params(ref).items():
        assert torch.allclose(params(resumed)[k], v, rtol=0, atol=1e-7), k
    assert h["step"] == list(range(1, 13))
    assert h["loss"] == pytest.approx(h_ref["loss"], rel=1e-6)

    ck = torch.load(ckpt, weights_only=True)
    assert ck["step"] == 12 and ck["config"] == {"name": "t"} and set(ck) >= {"optimizer", "scheduler"}
    # a finished checkpoint: fit loads it and returns without training
    again = small_net()
    h2 = train.fit(again, regression_batch, lambda m, b: 1 / 0, ckpt_path=ckpt, **kw)
    assert h2["loss"] == h["loss"]
    assert all(torch.equal(params(again)[k], v) for k, v in params(resumed).items())
    # other settings refuse to resume
    with pytest.raises(OohmgError, match="lr: checkpoint 0.002 vs now 0.001"):
        train.fit(small_net(), regression_batch, mse, ckpt_path=ckpt, **{**kw, "lr": 1e-3})
    with pytest.raises(OohmgError, match="does not fit this model"):
        train.fit(ResNetMLP(3, 1, hidden=8, blocks=1), regression_batch, mse, ckpt_path=ckpt, **kw)


def test_bad_checkpoints_raise(tmp_path):
    kw = dict(steps=4, lr=1e-3, batch_size=8, progress=False)
    good = tmp_path / "good.pt"
    train.fit(small_net(), regression_batch, mse, ckpt_path=good, **kw)
    data = good.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all" * 10)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    for p in (truncated, garbage):
        with pytest.raises(OohmgError, match="cannot be loaded"):
            train.fit(small_net(), regression_batch, mse, ckpt_path=p, **kw)
        with pytest.raises(OohmgError, match="cannot be loaded"):
            train.load_weights(small_net(), p)
    with pytest.raises(OohmgError, match="not a training checkpoint"):
        train.fit(small_net(), regression_batch, mse, ckpt_path=foreign, **kw)
    with pytest.raises(OohmgError, match="not an oohmg-lite weights file"):
        train.load_weights(small_net(), foreign)
    # resume=False ignores (and overwrites) whatever is there
    train.fit(small_net(), regression_batch, mse, ckpt_path=garbage, resume=False, **kw)
    assert torch.load(garbage, weights_only=True)["step"] == 4


@dataclasses.dataclass
class Cfg:
    hidden: int = 32
    name: str = "demo"
    sizes: tuple = (1, 2)


def test_save_and_load_weights(tmp_path):
    torch.manual_seed(0)
    src = ResNetMLP(3, 2, hidden=16, blocks=1).double()
    path = train.save_weights(src, tmp_path / "w" / "net.pt", Cfg(), steps=10, loss=0.5)
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"format", "model", "config", "meta"}
    assert all(v.dtype == torch.float32 for v in raw["model"].values())
    dst = ResNetMLP(3, 2, hidden=16, blocks=1)
    info = train.load_weights(dst, path)
    assert info == {"config": {"hidden": 32, "name": "demo", "sizes": (1, 2)}, "meta": {"steps": 10, "loss": 0.5}}
    x = torch.randn(4, 3)
    src.eval(), dst.eval()
    assert torch.allclose(dst(x), src(x.double()).float(), atol=1e-6)
    with pytest.raises(OohmgError, match="does not fit this model"):
        train.load_weights(ResNetMLP(3, 2, hidden=8, blocks=1), path)
    with pytest.raises(OohmgError, match="cannot go into a checkpoint"):
        train.save_weights(src, tmp_path / "bad.pt", {"fn": print})
    with pytest.raises(OohmgError, match="does not exist"):
        train.load_weights(dst, tmp_path / "missing.pt")


def test_shard_and_bad_losses():
    b = {"x": torch.arange(8).view(4, 2), "pair": (torch.arange(4), 5), "scalar": torch.tensor(1.0)}
    s = train.shard(b, 1, 2)
    assert s["x"].tolist() == [[4, 5], [6, 7]] and s["pair"][0].tolist() == [2, 3] and s["pair"][1] == 5
    assert s["scalar"].item() == 1.0
    with pytest.raises(OohmgError, match="split evenly"):
        train.shard(torch.zeros(5), 0, 2)
    kw = dict(steps=3, lr=1e-3, batch_size=8, progress=False)
    with pytest.raises(OohmgError, match="diverged"):
        train.fit(small_net(), regression_batch, lambda m, b: mse(m, b) * float("nan"), **kw)
    with pytest.raises(OohmgError, match="scalar"):
        train.fit(small_net(), regression_batch, lambda m, b: m(b[0]), **kw)
    with pytest.raises(OohmgError, match="steps"):
        train.fit(small_net(), regression_batch, mse, **{**kw, "steps": 0})


def _loopback_up() -> bool:
    """True when 127.0.0.1 accepts connections. A fresh network namespace (``unshare -n``, some sandboxes)
    has its loopback down; as root we bring it up -- harmless, since only such a namespace has lo down."""
    def ok():
        try:
            with socket.socket() as srv:
                srv.bind(("127.0.0.1", 0))
                srv.listen(1)
                socket.create_connection(srv.getsockname(), timeout=2).close()
            return True
        except OSError:
            return False
    if ok():
        return True
    if hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("ip"):
        subprocess.run(["ip", "link", "set", "lo", "up"], capture_output=True)
    return ok()


def test_torchrun_two_processes_equal_one_process_with_combined_batch(tmp_path):
    if not _loopback_up():
        pytest.skip("torchrun needs a working loopback interface (127.0.0.1) and none could be brought up")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo",
           "PYTHONPATH": os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")])}
    # --standalone: a local c10d rendezvous on localhost port 0, i.e. a free port chosen by the OS itself
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--standalone",
           str(HERE / "ddp_worker.py"), str(tmp_path)]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    ranks = [torch.load(tmp_path / f"rank{i}.pt", weights_only=True) for i in range(2)]
    assert [d["world"] for d in ranks] == [2, 2]
    for k, v in ranks[0]["params"].items():
        assert torch.equal(v, ranks[1]["params"][k]), k  # DDP keeps the replicas identical

    single = worker.make_model()
    h = train.fit(single, worker.batch_fn, worker.loss_fn, **worker.FIT)
    for k, v in single.state_dict().items():
        assert torch.allclose(ranks[0]["params"][k], v, rtol=1e-4, atol=1e-6), k
    for key in ("loss", "mae"):
        assert ranks[0]["history"][key] == pytest.approx(h[key], rel=1e-5)
        assert ranks[1]["history"][key] == ranks[0]["history"][key]  # logged values are all-reduced
    init = worker.make_model().state_dict()
    assert max((init[k] - v).abs().max() for k, v in single.state_dict().items()) > 1e-3  # it trained
    ck = torch.load(tmp_path / "ckpt.pt", weights_only=True)  # written once, by rank 0
    assert ck["step"] == worker.FIT["steps"]
    assert all(torch.equal(v, ranks[0]["params"][k]) for k, v in ck["model"].items())


def test_nonfinite_lr_and_other_config_refused(tmp_path, monkeypatch):
    kw = dict(steps=4, lr=1e-3, batch_size=8, progress=False)
    for lr in (float("nan"), float("inf"), 0.0):
        with pytest.raises(OohmgError, match="lr > 0"):
            train.fit(small_net(), regression_batch, mse, **{**kw, "lr": lr})
    ckpt = tmp_path / "run.pt"
    monkeypatch.setattr(train, "CKPT_EVERY", 2)  # the default interval (the CLI's --ckpt-every)

    def stop_at_3(step, model, logs):
        if step == 3:
            raise Stop
    with pytest.raises(Stop):
        train.fit(small_net(), regression_batch, mse, ckpt_path=ckpt, config={"hidden": 32, "kl": 0.1},
                  callback=stop_at_3, log_every=1, **kw)
    assert torch.load(ckpt, weights_only=True)["step"] == 2
    # same shapes, another loss weight: resuming would mix two runs
    with pytest.raises(OohmgError, match=r"config.kl: checkpoint 0.1 vs now 0.2.*delete the checkpoint"):
        train.fit(small_net(), regression_batch, mse, ckpt_path=ckpt, config={"hidden": 32, "kl": 0.2}, **kw)


# ---------------------------------------------------------------------------------------------
# Stage helpers: the device, the held-out split, the recall a stage reports
# ---------------------------------------------------------------------------------------------

def test_resolve_device():
    net = torch.nn.Linear(2, 2)
    assert train.resolve_device() == torch.device("cpu")
    assert train.resolve_device(None, net) == torch.device("cpu")       # where the model is
    assert train.resolve_device("cpu") == torch.device("cpu")
    assert train.resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(OohmgError, match="no CUDA GPU"):
            train.resolve_device("cuda")


def test_holdout_split_rule_and_generators():
    import numpy as np
    tr, va = train.holdout_split(100, 0.1, torch.Generator().manual_seed(0))
    assert isinstance(tr, torch.Tensor) and len(va) == 10 and len(tr) == 90
    assert sorted(tr.tolist() + va.tolist()) == list(range(100)) and tr.tolist() == sorted(tr.tolist())
    tr, va = train.holdout_split(100, 0.1, np.random.default_rng(0))
    assert isinstance(tr, np.ndarray) and len(va) == 10 and sorted([*tr, *va]) == list(range(100))
    assert len(train.holdout_split(100, 0.001, np.random.default_rng(0), at_least=8)[1]) == 8  # a minimum
    assert len(train.holdout_split(5, 0.5, np.random.default_rng(0), at_least=8)[0]) == 1     # never all
    assert len(train.holdout_split(100, 0.0, torch.Generator(), at_least=0)[1]) == 0
    a = train.holdout_split(50, 0.2, torch.Generator().manual_seed(3))
    b = train.holdout_split(50, 0.2, torch.Generator().manual_seed(3))
    assert all(torch.equal(x, y) for x, y in zip(a, b))                                     # seeded


def test_recall_at_counts_and_breaks_ties_at_random_in_expectation():
    sim = torch.eye(4)
    assert train.recall_at(sim, (1, 2)) == {"R@1": 1.0, "R@2": 1.0}
    assert train.recall_at(-sim, (1, 3, 4)) == {"R@1": 0.0, "R@3": 0.0, "R@4": 1.0}     # own answer last
    # every candidate equal: chance level k / N, neither 0 nor 1
    assert train.recall_at(torch.ones(4, 4), (1, 2), name="top") == {"top1": 0.25, "top2": 0.5}


def test_preset_takes_a_config_or_the_name_of_a_preset():
    @dataclasses.dataclass
    class Cfg:
        size: int = 3

        @classmethod
        def paper(cls):
            return cls()

        @classmethod
        def lite(cls):
            return cls(size=1)

    assert train.preset(Cfg, "lite", "toy") == Cfg(1) and train.preset(Cfg, "paper", "toy") == Cfg(3)
    given = Cfg(7)
    assert train.preset(Cfg, given, "toy") is given and train.preset(Cfg, None, "toy") is None
    with pytest.raises(OohmgError, match="unknown toy config 'big': use 'lite' or 'paper'"):
        train.preset(Cfg, "big", "toy")


def test_torch_threads_restores_the_callers_count():
    was = torch.get_num_threads()
    with train.torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == was
    with pytest.raises(RuntimeError), train.torch_threads(1):
        raise RuntimeError("a failed stage")
    assert torch.get_num_threads() == was
    with train.torch_threads(0):                       # 0: leave as is
        assert torch.get_num_threads() == was


def test_log_interval():
    assert train.log_interval(12000) == 100 and train.log_interval(150) == 7 and train.log_interval(3) == 1
    assert train.log_interval(1200, rows=10, most=50) == 50 and train.log_interval(40, rows=10, most=50) == 4


def test_asset_name(tmp_path, monkeypatch):
    monkeypatch.setenv("OOHMG_ASSETS", str(tmp_path / "assets"))
    inside, outside = tmp_path / "assets" / "tpa" / "x.pt", tmp_path / "runs" / "x.pt"
    assert train.asset_name(inside) == "tpa/x.pt" and train.asset_name(outside) is None   # default: inside assets/
    assert train.asset_name(inside, register=False) is None
    with pytest.raises(OohmgError, match="not inside"):
        train.asset_name(outside, register=True)
