"""benchmarks/train_roofline.py counts the step's own FLOPs, not those of the kernel
measurements that the first steps make, its op shares add up, and its oneDNN peak times
the same product as its torch.mm peak."""

import pytest
import torch

from affordflow.nn import conv_kernel


@pytest.fixture
def roofline(load_benchmark, monkeypatch):
    monkeypatch.setattr(conv_kernel, "_choices", {})  # this test's measurements stay its own
    return load_benchmark("train_roofline")


def test_flops_are_the_steps_own(roofline, monkeypatch):
    monkeypatch.delenv(conv_kernel.ENV, raising=False)
    loss, step = roofline.make_step(batch=4, bf16=False)
    step()  # measures every layer's kernels
    measured = roofline.flops_per_step(loss)
    monkeypatch.setenv(conv_kernel.ENV, "direct")  # nothing measured
    fixed = roofline.flops_per_step(roofline.make_step(batch=4, bf16=False)[0])
    assert measured["total"] == fixed["total"] > 0
    assert 0 < fixed["convolution"] <= fixed["total"]


def test_shares_add_up(roofline, monkeypatch):
    monkeypatch.setenv(conv_kernel.ENV, "direct")
    _, step = roofline.make_step(batch=4, bf16=False)
    step()
    parts = roofline.shares(step, steps=1)
    assert set(parts) == {*roofline.PARTS, "the rest"}
    assert sum(parts.values()) == pytest.approx(1.0)
    assert parts["convolution forward"] > 0 and parts["convolution backward"] > 0


def test_both_peaks_time_the_same_product(roofline):
    a, b = torch.randn(6, 5, dtype=torch.float64), torch.randn(5, 3, dtype=torch.float64)
    rows, weight = roofline.product_as_convolution(a, b)
    torch.testing.assert_close(torch.nn.functional.conv1d(rows, weight)[0].t(), a @ b)
    rates = roofline.peaks(torch.float32, size=32, calls=1)
    assert set(rates) == {"torch.mm", "1x1 convolution"} and min(rates.values()) > 0
