import os

# Every test runs offline: the embedded text tower must never try a model hub.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

# One thread: small batched ops (posing the mannequin) are slower with two on a shared two-core machine.
torch.set_num_threads(1)
