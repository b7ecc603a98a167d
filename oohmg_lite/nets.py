"""The paper's two network families (supplementary Sec. 1, "Fundamental neural network architectures").

**ResNet-based network** -- the TPA pose encoder, the text-to-pose generator and the cycle-loss regressor:

    "input poses are projected into embeddings by a linear layer, and then processed by 6 residual blocks.
    The intermediate results are normalized by a layer normalization layer and another linear layer to
    obtain the final results. The residual block will first normalize the input by a layer normalization,
    and then forward the normalized embeddings to a Linear-GELU-Dropout(0.1)-Linear-Dropout(0.1) networks
    to predict the residual which will be added to the normalized embeddings."

Note the residual is added to the *normalised* input, not to the raw input as in a pre-LN transformer.

**Transformer-based network** -- the motion model's encoder and generator:

    "we adopt a similar architecture as Bert. The architectures of the transformer encoder and decoder layer
    are implemented by PyTorch. The poses of a motion are first projected by a linear projection layer,
    then processed by an 8-layered transformer encoder/decoder, and finally fed to an estimation layer to
    obtain a prediction. The number of attention heads is 8, the hidden size is 1024 and the dropout rate
    is 0.1."

``TransformerNet`` is that network, kept generic: ``oohmg_lite.motion`` composes it into the encoder (with
the mean / std tokens as prefix tokens) and the generator (with the latent as a prefix token).

Parameter counts at the paper's sizes (measured with ``count_params``):

    ResNetMLP(126, 512)                         TPA pose encoder (126 = 21 joints x 6D)   13,264,384
    ResNetMLP(512, 32)                          text-to-pose generator -> VPoser latent   13,167,648
    ResNetMLP(126, 512, hidden=512, blocks=2,   cycle-loss regressor                        1,381,376
              dropout=0.0)
    TransformerNet(126, 126, hidden=1024,       motion model, one of encoder / generator   67,720,318
                   layers=8, heads=8, max_len=256)   (feed-forward 2048, PyTorch's default width)

A ResNetMLP has ``(in + 1) h + blocks (2 h^2 + 4 h) + 2 h + (h + 1) out`` parameters: at the paper's sizes
the six 1024 x 1024 blocks hold 95% of them, whatever the input and output.
"""
from __future__ import annotations

import torch
from torch import nn

from .errors import OohmgError


def count_params(module: nn.Module, trainable_only: bool = False) -> int:
    """Number of scalar parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


class ResBlock(nn.Module):
    """One residual block: ``h = LayerNorm(x); return h + Dropout(Linear(Dropout(GELU(Linear(h)))))``.

    ``(..., hidden) -> (..., hidden)``. The inner width equals ``hidden`` (the paper gives one size).
    """

    def __init__(self, hidden: int, dropout: float = 0.1):
        super().__init__()
        self.norm = nn.LayerNorm(hidden)
        self.fc1 = nn.Linear(hidden, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.norm(x)
        return h + self.drop(self.fc2(self.drop(nn.functional.gelu(self.fc1(h)))))


class ResNetMLP(nn.Module):
    """ResNet-based network: ``Linear(in, hidden) -> blocks x ResBlock -> LayerNorm -> Linear(hidden, out)``.

    ``(..., in_dim) -> (..., out_dim)``. Paper sizes: hidden 1024, 6 blocks, dropout 0.1 (the authors'
    fragment counts "8 layers": the two linear layers plus 6 blocks).
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 1024, blocks: int = 6, dropout: float = 0.1):
        super().__init__()
        if min(in_dim, out_dim, hidden) < 1 or blocks < 0 or not 0.0 <= dropout < 1.0:
            raise OohmgError(f"ResNetMLP needs positive sizes, blocks >= 0 and 0 <= dropout < 1; got "
                             f"in_dim={in_dim}, out_dim={out_dim}, hidden={hidden}, blocks={blocks}, "
                             f"dropout={dropout}")
        self.in_dim, self.out_dim = in_dim, out_dim
        self.inp = nn.Linear(in_dim, hidden)
        self.blocks = nn.Sequential(*[ResBlock(hidden, dropout) for _ in range(blocks)])
        self.norm = nn.LayerNorm(hidden)
        self.out = nn.Linear(hidden, out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.in_dim:
            raise OohmgError(f"ResNetMLP expects inputs of shape (..., {self.in_dim}), got {tuple(x.shape)}")
        return self.out(self.norm(self.blocks(self.inp(x))))


class TransformerNet(nn.Module):
    """Transformer-based network: input projection + learned positions + encoder + estimation layer.

    ``forward(x (N, T, in_dim), prefix (N, P, hidden) | (P, hidden) | None, pad_mask (N, T) bool | None)
    -> (N, P + T, out_dim)``: rows ``[:, :P]`` are the outputs at the prefix tokens (the motion encoder
    reads its mean and std there), rows ``[:, P:]`` the per-frame estimates.

    - The frames get a learned positional embedding (BERT's choice) of ``max_len`` positions; prefix tokens
      get none: they are supplied already embedded by the caller (learned tokens or a projected latent) and
      differ by content, so attention tells them apart without a position.
    - ``pad_mask[n, t] = True`` marks frame ``t`` of sample ``n`` as padding: no token attends to it. Its
      output row is meaningless and must be masked out of any loss.
    - Post-LN layers (BERT and PyTorch's default), GELU, feed-forward width ``ff_mult * hidden`` (2 gives
      PyTorch's default 2048 at the paper's hidden 1024, the setting "implemented by PyTorch" implies).
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 1024, layers: int = 8, heads: int = 8,
                 dropout: float = 0.1, max_len: int = 256, ff_mult: int = 2, norm_first: bool = False):
        super().__init__()
        if hidden % heads:
            raise OohmgError(f"TransformerNet: hidden={hidden} must be divisible by heads={heads}")
        if min(in_dim, out_dim, hidden, layers, heads, max_len, ff_mult) < 1 or not 0.0 <= dropout < 1.0:
            raise OohmgError("TransformerNet needs positive sizes and 0 <= dropout < 1")
        self.in_dim, self.out_dim, self.hidden, self.max_len = in_dim, out_dim, hidden, max_len
        self.inp = nn.Linear(in_dim, hidden)
        self.pos = nn.Parameter(torch.zeros(max_len, hidden))
        nn.init.normal_(self.pos, std=0.02)  # BERT's initialiser for its position table
        layer = nn.TransformerEncoderLayer(hidden, heads, dim_feedforward=ff_mult * hidden, dropout=dropout,
                                           activation="gelu", batch_first=True, norm_first=norm_first)
        # enable_nested_tensor=False: the nested fast path zeroes padded rows in eval mode only, which would
        # make train and eval outputs differ in shape-irrelevant but surprising ways.
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.out = nn.Linear(hidden, out_dim)

    def forward(self, x: torch.Tensor, prefix: torch.Tensor | None = None,
                pad_mask: torch.Tensor | None = None) -> torch.Tensor:
        if x.dim() != 3 or x.shape[-1] != self.in_dim:
            raise OohmgError(f"TransformerNet expects x of shape (N, T, {self.in_dim}), got {tuple(x.shape)}")
        n, t, _ = x.shape
        if t > self.max_len:
            raise OohmgError(f"TransformerNet: sequence of {t} frames exceeds max_len={self.max_len}")
        h = self.inp(x) + self.pos[:t]
        p = 0
        if prefix is not None:
            if prefix.dim() == 2:
                prefix = prefix.unsqueeze(0).expand(n, -1, -1)
            if prefix.dim() != 3 or prefix.shape[0] != n or prefix.shape[-1] != self.hidden:
                raise OohmgError(f"TransformerNet expects prefix of shape (N={n}, P, {self.hidden}) or "
                                 f"(P, {self.hidden}), got {tuple(prefix.shape)}")
            p = prefix.shape[1]
            h = torch.cat([prefix.to(h.dtype), h], dim=1)
        mask = None
        if pad_mask is not None:
            if pad_mask.shape != (n, t):
                raise OohmgError(f"TransformerNet expects pad_mask of shape ({n}, {t}), got "
                                 f"{tuple(pad_mask.shape)}")
            mask = torch.cat([pad_mask.new_zeros(n, p), pad_mask], dim=1).bool()
            if bool(mask.all(dim=1).any()):
                raise OohmgError("TransformerNet: a sample has every token padded (nothing to attend to)")
        return self.out(self.encoder(h, src_key_padding_mask=mask))
