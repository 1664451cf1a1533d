"""unet1d.Conv1d's matrix-multiply path equals nn.Conv1d in value and gradients (and hands
on contiguous ones), and the layer runs the kernel measured faster for each input shape
(affordflow/nn/conv_kernel.py)."""

import pytest
import torch
import torch.nn.functional as F

from affordflow.nn import conv_kernel
from affordflow.nn.im2col import im2col
from affordflow.nn.unet1d import ConditionalUnet1D, Conv1d

# (in, out, kernel, stride, padding, batch, length): the U-Net's block, downsample, skip and
# head convolutions, a short and a batch-1 input
LAYERS = [(8, 6, 5, 1, 2, 3, 8), (6, 6, 3, 2, 1, 3, 8), (6, 6, 3, 2, 1, 2, 7), (8, 6, 1, 1, 0, 3, 4),
          (8, 2, 1, 1, 0, 1, 8), (16, 6, 5, 1, 2, 1, 4), (16, 6, 5, 1, 2, 1, 16)]


@pytest.mark.parametrize("in_channels, out_channels, kernel, stride, padding, batch, length", LAYERS)
def test_matches_conv1d_forward_and_backward(in_channels, out_channels, kernel, stride, padding, batch, length,
                                            monkeypatch):
    monkeypatch.setenv(conv_kernel.ENV, "matmul")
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
    # strided tensors would slow the elementwise ops around the layer, forward and backward
    assert y.is_contiguous() and got[0].is_contiguous()
    # a drop-in: same parameters, same state_dict keys
    assert set(conv.state_dict()) == set(torch.nn.Conv1d(in_channels, out_channels, kernel).state_dict())


@pytest.fixture
def fresh_choices():
    conv_kernel.clear()
    yield
    conv_kernel.clear()


def spy_direct(monkeypatch) -> list:
    """Records (in_channels, batch, length) of every call that runs torch's convolution."""
    calls = []
    original = torch.nn.Conv1d.forward
    monkeypatch.setattr(torch.nn.Conv1d, "forward",
                        lambda self, x: calls.append((self.in_channels, *x.shape[::2])) or original(self, x))
    return calls


def test_each_shape_is_measured_once_and_runs_the_faster_kernel(monkeypatch, fresh_choices):
    """The first call with a new key times both kernels; later calls reuse the choice."""
    monkeypatch.delenv(conv_kernel.ENV, raising=False)
    timed = []

    def fastest(fn):  # stands in for the clock: the matrix multiply wins at batch 1 only
        timed.append(fn)
        return 0.0 if (len(timed) % 2 == 0) == current["batch1"] else 1.0
    current = {}
    monkeypatch.setattr(conv_kernel, "_fastest", fastest)
    direct = spy_direct(monkeypatch)
    conv = Conv1d(8, 4, 5, padding=2)
    for batch in (1, 3, 1, 3):
        current["batch1"] = batch == 1
        with torch.no_grad():
            conv(torch.randn(batch, 8, 8))
    assert len(timed) == 4  # two keys, each measured once (both kernels)
    assert direct == [(8, 3, 8), (8, 3, 8)]  # batch 3 took torch's convolution, batch 1 the matrix multiply
    # grad mode (a trainable layer) is its own key: timed as forward + backward
    current["batch1"] = False
    conv(torch.randn(1, 8, 8))
    assert len(timed) == 6 and direct[-1] == (8, 1, 8)


def test_measurement_leaves_values_and_graph_alone(monkeypatch, fresh_choices):
    monkeypatch.delenv(conv_kernel.ENV, raising=False)
    torch.manual_seed(0)
    conv = Conv1d(6, 4, 3, padding=1)
    x = torch.randn(2, 6, 8, requires_grad=True)
    y = conv(x)  # measured here
    ref = F.conv1d(x, conv.weight, conv.bias, padding=1)
    torch.testing.assert_close(y, ref, rtol=1e-5, atol=1e-5)
    assert x.grad is None and conv.weight.grad is None
    y.sum().backward()
    torch.testing.assert_close(conv.weight.grad, torch.autograd.grad(ref.sum(), conv.weight)[0], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("setting, expect_direct", [("direct", True), ("matmul", False)])
def test_the_environment_fixes_the_kernel(monkeypatch, fresh_choices, setting, expect_direct):
    monkeypatch.setenv(conv_kernel.ENV, setting)
    monkeypatch.setattr(conv_kernel, "_fastest", lambda fn: pytest.fail("a fixed setting measures nothing"))
    direct = spy_direct(monkeypatch)
    Conv1d(8, 4, 5, padding=2)(torch.randn(2, 8, 8))
    assert bool(direct) == expect_direct


def test_deterministic_algorithms_measure_nothing(monkeypatch, fresh_choices):
    monkeypatch.delenv(conv_kernel.ENV, raising=False)
    monkeypatch.setattr(conv_kernel, "_fastest", lambda fn: pytest.fail("deterministic runs measure nothing"))
    monkeypatch.setattr(torch, "are_deterministic_algorithms_enabled", lambda: True)
    direct = spy_direct(monkeypatch)
    Conv1d(8, 4, 5, padding=2)(torch.randn(2, 8, 8))
    assert direct == [(8, 2, 8)] and conv_kernel.state() == []


def test_an_unknown_setting_says_what_is_allowed(monkeypatch):
    monkeypatch.setenv(conv_kernel.ENV, "fast")
    with pytest.raises(ValueError, match="AFFORDFLOW_CONV1D='fast'.*measure, direct, matmul"):
        Conv1d(8, 4, 5, padding=2)(torch.randn(2, 8, 8))


def test_choices_round_trip_through_state(monkeypatch, fresh_choices):
    monkeypatch.delenv(conv_kernel.ENV, raising=False)
    monkeypatch.setattr(conv_kernel, "_fastest", lambda fn: 0.0)  # a tie: torch's convolution
    conv = Conv1d(8, 4, 5, padding=2)
    conv(torch.randn(2, 8, 8))
    saved = conv_kernel.state()
    assert len(saved) == 1 and saved[0][-1] is False
    conv_kernel.clear()
    conv_kernel.load_state([(*saved[0][:-1], True)])  # as a resumed run takes a checkpoint's choices over
    monkeypatch.setattr(conv_kernel, "_fastest", lambda fn: pytest.fail("a loaded choice is not measured again"))
    direct = spy_direct(monkeypatch)
    conv(torch.randn(2, 8, 8))
    assert direct == []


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
