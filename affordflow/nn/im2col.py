"""The input windows of a 1-D convolution as the rows of a matrix (im2col), so the
convolution becomes one matrix multiply with its weight reshaped to (C_out, C_in * k)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


class _ContiguousGradient(torch.autograd.Function):
    """Identity whose backward hands on a contiguous gradient.

    For a 1x1 layer (the U-Net's skip connections) the backward of im2col's transpose
    leaves x's gradient strided, (B, C, T) with strides (T * C, 1, C) (wider kernels'
    unfold already returns it contiguous); the elementwise backward ops it then flows
    through are many times slower on such a layout (Mish's backward of a
    (128, 256, 4) tensor: 3.7 ms strided, 0.27 ms contiguous, on a 2-core EPYC), while
    the copy costs about 0.04 ms."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        return grad.contiguous()


def im2col(x: torch.Tensor, kernel: int, stride: int = 1, padding: int = 0) -> torch.Tensor:
    """(B, C, T) -> (B * T', C * k): the input windows of a 1-D convolution as matrix rows,
    in the (C, k) order of a Conv1d weight reshaped to (C_out, C * k).

    Built from F.pad + Tensor.unfold (a strided view) + one copy; F.unfold on the input
    viewed as an image gives the same matrix 2-5x slower here. x's gradient comes back
    contiguous (see _ContiguousGradient).
    """
    batch, channels, _ = x.shape
    if x.requires_grad and torch.is_grad_enabled():
        x = _ContiguousGradient.apply(x)
    if kernel == 1 and padding == 0:
        rows = x[..., ::stride].transpose(1, 2)
    else:
        rows = F.pad(x, (padding, padding)).unfold(-1, kernel, stride).permute(0, 2, 1, 3)  # (B, T', C, k)
    return rows.reshape(-1, channels * kernel)
