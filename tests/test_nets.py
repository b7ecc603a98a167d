"""The ResNet-based and Transformer-based networks of the supplementary, Sec. 1."""
import pytest
import torch
import torch.nn.functional as F

from oohmg_lite.errors import OohmgError
from oohmg_lite.nets import ResNetMLP, TransformerNet, count_params


def resnet_count(i, o, h, b):
    return (i + 1) * h + b * (2 * h * h + 4 * h) + 2 * h + (h + 1) * o


def transformer_count(i, o, h, layers, f, max_len):
    layer = 3 * h * h + 3 * h + h * h + h + h * f + f + f * h + h + 4 * h
    return (i + 1) * h + max_len * h + layers * layer + (h + 1) * o


def test_resnet_shapes_and_leading_dims():
    torch.manual_seed(0)
    net = ResNetMLP(126, 512, hidden=64, blocks=3).eval()
    assert net(torch.randn(5, 126)).shape == (5, 512)
    x = torch.randn(2, 3, 126)
    y = net(x)
    assert y.shape == (2, 3, 512)
    # rows are independent: the batched result equals the row-by-row one
    assert torch.allclose(y[1, 2], net(x[1, 2]), atol=1e-5)


def test_resnet_parameter_counts():
    assert count_params(ResNetMLP(126, 512)) == resnet_count(126, 512, 1024, 6) == 13_264_384
    assert count_params(ResNetMLP(512, 32)) == 13_167_648
    assert count_params(ResNetMLP(126, 512, hidden=512, blocks=2, dropout=0.0)) == 1_381_376
    assert count_params(ResNetMLP(7, 3, hidden=10, blocks=0)) == resnet_count(7, 3, 10, 0)


def test_resnet_block_formula_matches_manual_computation():
    """x = LayerNorm(x); x = x + Dropout(Linear(Dropout(GELU(Linear(x))))), dropout off."""
    torch.manual_seed(1)
    net = ResNetMLP(6, 4, hidden=8, blocks=2, dropout=0.1).eval()
    for p in net.parameters():  # move LayerNorm off its identity init so the norms are really tested
        torch.nn.init.normal_(p, std=0.5)
    x = torch.randn(9, 6)
    h = x @ net.inp.weight.T + net.inp.bias
    for blk in net.blocks:
        mu, var = h.mean(-1, keepdim=True), h.var(-1, unbiased=False, keepdim=True)
        h = (h - mu) / torch.sqrt(var + 1e-5) * blk.norm.weight + blk.norm.bias
        r = F.gelu(h @ blk.fc1.weight.T + blk.fc1.bias) @ blk.fc2.weight.T + blk.fc2.bias
        h = h + r  # added to the *normalised* input
    mu, var = h.mean(-1, keepdim=True), h.var(-1, unbiased=False, keepdim=True)
    h = (h - mu) / torch.sqrt(var + 1e-5) * net.norm.weight + net.norm.bias
    want = h @ net.out.weight.T + net.out.bias
    assert torch.allclose(net(x), want, atol=1e-5)


def test_resnet_dropout_only_in_train_mode_and_gradients_finite():
    torch.manual_seed(2)
    net = ResNetMLP(10, 3, hidden=32, blocks=2, dropout=0.5)
    x = torch.randn(16, 10)
    net.train()
    assert not torch.allclose(net(x), net(x))
    net.eval()
    assert torch.equal(net(x), net(x))
    net.train()
    net(x).pow(2).mean().backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0


def test_resnet_bad_input():
    with pytest.raises(OohmgError, match=r"\(\.\.\., 126\)"):
        ResNetMLP(126, 8, hidden=16, blocks=1)(torch.randn(2, 125))
    with pytest.raises(OohmgError):
        ResNetMLP(4, 4, dropout=1.5)


def test_transformer_shapes_prefix_and_count():
    torch.manual_seed(3)
    net = TransformerNet(12, 5, hidden=32, layers=2, heads=4, dropout=0.0, max_len=20).eval()
    assert count_params(net) == transformer_count(12, 5, 32, 2, 64, 20)
    x = torch.randn(3, 7, 12)
    assert net(x).shape == (3, 7, 5)
    tokens = torch.randn(2, 32)
    y = net(x, prefix=tokens)  # (P, hidden) broadcasts over the batch
    assert y.shape == (3, 9, 5)
    assert torch.allclose(y, net(x, prefix=tokens.expand(3, 2, 32)), atol=1e-6)
    # the prefix is attended to: it changes the frame outputs
    assert (y[:, 2:] - net(x, prefix=torch.randn(2, 32))[:, 2:]).abs().max() > 1e-3


def test_transformer_paper_size_count():
    net = TransformerNet(126, 126, hidden=1024, layers=8, heads=8, max_len=256)
    assert count_params(net) == transformer_count(126, 126, 1024, 8, 2048, 256) == 67_720_318


def test_transformer_padding_mask_equals_shorter_sequence():
    torch.manual_seed(4)
    net = TransformerNet(6, 4, hidden=16, layers=2, heads=2, dropout=0.0, max_len=10).eval()
    x = torch.randn(2, 8, 6)
    prefix = torch.randn(2, 2, 16)
    pad = torch.zeros(2, 8, dtype=torch.bool)
    pad[0, 5:] = True  # sample 0 has 5 real frames
    y = net(x, prefix=prefix, pad_mask=pad)
    short = net(x[:1, :5], prefix=prefix[:1])
    assert torch.allclose(y[0, :7], short[0], atol=1e-5)
    # what sits in the padded frames does not matter
    x2 = x.clone()
    x2[0, 5:] = 100.0
    assert torch.allclose(net(x2, prefix=prefix, pad_mask=pad)[0, :7], y[0, :7], atol=1e-5)
    # ... while without the mask it does
    assert (net(x2, prefix=prefix)[0, :7] - net(x, prefix=prefix)[0, :7]).abs().max() > 1e-3


def test_transformer_gradients_finite_with_mask():
    torch.manual_seed(5)
    net = TransformerNet(6, 4, hidden=16, layers=2, heads=2, dropout=0.1, max_len=10).train()
    pad = torch.zeros(3, 6, dtype=torch.bool)
    pad[1, 3:] = True
    y = net(torch.randn(3, 6, 6), prefix=torch.randn(1, 16), pad_mask=pad)
    y[:, 1:][~pad].pow(2).mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


def test_transformer_bad_input():
    net = TransformerNet(6, 4, hidden=16, layers=1, heads=2, max_len=5)
    with pytest.raises(OohmgError, match="max_len"):
        net(torch.randn(1, 6, 6))
    with pytest.raises(OohmgError, match="prefix"):
        net(torch.randn(1, 4, 6), prefix=torch.randn(1, 1, 8))
    with pytest.raises(OohmgError, match="pad_mask"):
        net(torch.randn(1, 4, 6), pad_mask=torch.zeros(1, 5, dtype=torch.bool))
    with pytest.raises(OohmgError, match="every token"):
        net(torch.randn(1, 4, 6), pad_mask=torch.ones(1, 4, dtype=torch.bool))
    with pytest.raises(OohmgError, match="divisible"):
        TransformerNet(6, 4, hidden=10, heads=3)
