"""Stand-ins shared by tests: small models whose answers are known."""
import zlib

import torch
import torch.nn.functional as F

from oohmg_lite.eval import metrics as M
from oohmg_lite.errors import OohmgError
from oohmg_lite.skeleton import rest_joints


class FakeTeacher:
    """A teacher whose answers are known: a text is the sum of fixed random vectors of its words; a pose's
    "pipeline" feature a fixed linear map of its root-relative joints. Both unit-normalised."""
    name, dim, image_size = "fake", 16, 8

    def __init__(self, seed=0):
        g = torch.Generator().manual_seed(seed)
        self.W = torch.randn(72, self.dim, generator=g)
        self.b = 0.1 * torch.randn(self.dim, generator=g)  # so that the rest pose has a feature too
        self.calls = 0

    def encode_text(self, texts):
        if isinstance(texts, str):
            raise OohmgError("texts must be a list of strings")
        out = []
        for t in texts:
            v = torch.zeros(self.dim)
            for w in t.split():
                v += torch.randn(self.dim, generator=torch.Generator().manual_seed(zlib.crc32(w.encode())))
            out.append(v)
        return F.normalize(torch.stack(out), dim=-1)

    def original_pipeline(self, poses, batch_size=64):
        self.calls += len(poses)
        j = M.root_relative_joints(torch.as_tensor(poses, dtype=torch.float32)) - rest_joints()
        return F.normalize(j.flatten(1) @ self.W + self.b, dim=-1)
