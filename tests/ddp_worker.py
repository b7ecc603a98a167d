"""A tiny regression trained by ``oohmg_lite.train.fit``, run by tests/test_train.py under torchrun.

``python -m torch.distributed.run --nproc_per_node=2 --standalone tests/ddp_worker.py OUT`` writes
``OUT/rank{r}.pt`` = {"params": state_dict, "history": history} per rank and ``OUT/ckpt.pt`` (rank 0).
The test imports ``make_model`` / ``batch_fn`` / ``loss_fn`` / ``FIT`` from here to run the same problem
in one process with the combined batch.
"""
import sys
from pathlib import Path

import torch

from oohmg_lite import train
from oohmg_lite.nets import ResNetMLP

FIT = dict(steps=6, lr=3e-3, batch_size=16, weight_decay=0.01, log_every=1, ckpt_every=3, seed=7,
           progress=False)


def make_model() -> torch.nn.Module:
    torch.manual_seed(0)
    return ResNetMLP(4, 2, hidden=16, blocks=2, dropout=0.0)


def batch_fn(step, batch_size, g):
    x = torch.randn(batch_size, 4, generator=g)
    w = torch.arange(8.0).view(4, 2) / 8
    # a nested batch (dict holding a tuple) exercises train.shard's recursion
    return {"x": x, "target": (x @ w + 0.1 * torch.randn(batch_size, 2, generator=g),)}


def loss_fn(model, batch):
    err = model(batch["x"]) - batch["target"][0]
    return (err ** 2).mean(), {"mae": err.abs().mean()}


def main(out: Path) -> None:
    torch.set_num_threads(1)
    model = make_model()
    history = train.fit(model, batch_fn, loss_fn, ckpt_path=out / "ckpt.pt", **FIT)
    rank, world = train.get_dist()
    torch.save({"params": model.state_dict(), "history": history, "world": world}, out / f"rank{rank}.pt")
    train.barrier()
    train.cleanup()


if __name__ == "__main__":
    main(Path(sys.argv[1]))
