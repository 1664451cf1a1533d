"""benchmarks/gradient_layout.py's baseline is main's previous layout (a strided output and
input gradient of the matmul kernel) and is put back only inside its context."""

import torch

from affordflow.nn.unet1d import Conv1d


def kernel_layouts(conv: Conv1d, x: torch.Tensor) -> tuple[bool, bool]:
    """(output contiguous, input gradient contiguous) of the layer's matmul kernel."""
    y = conv._matmul_kernel(x, conv.weight, conv.bias)
    (grad,) = torch.autograd.grad(y, x, torch.ones_like(y))
    return y.is_contiguous(), grad.is_contiguous()


def test_baseline_is_the_strided_layout_and_only_inside_its_context(load_benchmark):
    bench = load_benchmark("gradient_layout")
    torch.manual_seed(0)
    for kernel, padding in [(1, 0), (5, 2)]:
        conv = Conv1d(8, 6, kernel, padding=padding)
        x = torch.randn(3, 8, 4, requires_grad=True)
        with bench.strided_layouts():
            strided = conv._matmul_kernel(x, conv.weight, conv.bias)
            assert kernel_layouts(conv, x) == (False, kernel != 1)  # unfold's backward was contiguous already
        assert kernel_layouts(conv, x) == (True, True)
        torch.testing.assert_close(strided, conv._matmul_kernel(x, conv.weight, conv.bias))  # same values
