"""unet1d.Conv1d's matrix-multiply path equals nn.Conv1d in value and gradients."""

import pytest
import torch
import torch.nn.functional as F

from affordflow.nn.im2col import im2col
from affordflow.nn.unet1d import ConditionalUnet1D, Conv1d

# (in, out, kernel, stride, padding, batch, length): the U-Net's block, downsample, skip and
# head convolutions, a short and a batch-1 input
LAYERS = [(8, 6, 5, 1, 2, 3, 8), (6, 6, 3, 2, 1, 3, 8), (6, 6, 3, 2, 1, 2, 7), (8, 6, 1, 1, 0, 3, 4),
          (8, 2, 1, 1, 0, 1, 8), (16, 6, 5, 1, 2, 1, 4), (16, 6, 5, 1, 2, 1, 16)]


@pytest.mark.parametrize("in_channels, out_channels, kernel, stride, padding, batch, length", LAYERS)
def test_matches_conv1d_forward_and_backward(in_channels, out_channels, kernel, stride, padding, batch, length):
    torch.manual_seed(0)
    conv = Conv1d(in_channels, out_channels, kernel, stride=stride, padding=padding)
    x = torch.randn(batch, in_channels, length, requires_grad=True)
    y = conv(x)
    ref = F.conv1d(x, conv.weight, conv.bias, stride=stride, padding=padding)
    assert y.shape == ref.shape
    torch.testing.assert_close(y, ref, rtol=1e-5, atol=1e-5)
    grad = torch.randn_like(y)
    got = torch.autograd.grad(y, (x, conv.weight, conv.bias), grad)
    expected = torch.autograd.grad(ref, (x, conv.weight, conv.bias), grad)
    for g, e in zip(got, expected):
        torch.testing.assert_close(g, e, rtol=1e-5, atol=1e-5)
    # a drop-in: same parameters, same state_dict keys
    assert set(conv.state_dict()) == set(torch.nn.Conv1d(in_channels, out_channels, kernel).state_dict())


def test_which_inputs_take_the_matrix_multiply(monkeypatch):
    """Up to 8 steps, and batches of wide layers, run as a matrix multiply; at 16+ steps a
    single sequence, a layer of 64 channels or fewer and a 1x1 layer keep torch's
    convolution (faster there, docs/performance.md)."""
    direct = []
    original = torch.nn.Conv1d.forward
    monkeypatch.setattr(torch.nn.Conv1d, "forward", lambda self, x: direct.append((self.in_channels, *x.shape[::2])) or original(self, x))
    wide, thin, pointwise = Conv1d(128, 4, 5, padding=2), Conv1d(64, 4, 5, padding=2), Conv1d(128, 4, 1)
    for conv, shape in [(wide, (2, 128, 16)), (wide, (1, 128, 8)), (thin, (2, 64, 8)), (pointwise, (2, 128, 8)),
                        (wide, (1, 128, 16)), (thin, (2, 64, 16)), (pointwise, (2, 128, 32))]:
        conv(torch.randn(shape))
    assert direct == [(128, 1, 16), (64, 2, 16), (128, 2, 32)]


def test_im2col_rows_are_the_windows():
    x = torch.arange(2 * 3 * 5, dtype=torch.float32).reshape(2, 3, 5)
    rows = im2col(x, kernel=3, stride=2, padding=1)  # output steps 0, 2, 4 -> 3 per item
    assert rows.shape == (2 * 3, 3 * 3)
    # item 1, output step 1 (centre 2): channel c's window is x[1, c, 1:4]
    torch.testing.assert_close(rows[3 + 1].view(3, 3), x[1, :, 1:4])


def test_unet_state_dict_loads_into_plain_conv_layers():
    """Checkpoints of the U-Net hold plain Conv1d tensors: a network built with nn.Conv1d in
    their place loads them and computes the same."""
    torch.manual_seed(0)
    net = ConditionalUnet1D(input_dim=2, global_cond_dim=3, horizon=8, **ConditionalUnet1D.SMALL_OPTIONS).eval()
    plain = ConditionalUnet1D(input_dim=2, global_cond_dim=3, horizon=8, **ConditionalUnet1D.SMALL_OPTIONS).eval()
    for module in plain.modules():
        if type(module) is Conv1d:
            module.__class__ = torch.nn.Conv1d
    plain.load_state_dict(net.state_dict())
    x, t, cond = torch.randn(3, 8, 2), torch.rand(3), torch.randn(3, 3)
    with torch.no_grad():
        torch.testing.assert_close(net(x, t, cond), plain(x, t, cond), rtol=1e-5, atol=1e-5)
