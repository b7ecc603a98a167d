import os

# Every test runs offline: the embedded text tower must never try a model hub.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

# One thread: small batched ops (posing the mannequin) are slower with two on a shared two-core machine.
torch.set_num_threads(1)


import pytest  # noqa: E402


@pytest.fixture
def one_thread():
    """Training steps are tiny: a second intra-op thread only adds contention on a shared machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
