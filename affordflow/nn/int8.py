"""int8-weight inference copies of networks, for small-batch inference on x86 CPUs without
bf16 matrix instructions (neither AMX nor AVX-512 bf16).

A batch-1 forward of the paper-size ConditionalUnet1D reads all 254 MB of its fp32
weights; where the CPU has no bf16 instructions (so the bf16 copy of affordflow/nn/lowp.py
has no fast kernel), a quarter of the bytes does it: every large layer becomes one int8 matrix
multiply (torch's fbgemm `quantized::linear_dynamic`) against weights quantized once per
output channel (symmetric, int8), with the activations quantized per call (per tensor, 7
bits: `reduce_range`, which fbgemm's AVX2 kernels need against overflow). Layers with
fewer than `min_weights` weights stay fp32: the first and last layers and the FiLM and
time-embedding projections hold little of the bytes and most of the error.

Measured on a 2-core AMD EPYC (AVX2) and a 2-core Xeon with AVX-512 but no AMX
(benchmarks/one_step_inference.py, docs/performance.md): the flow-1 chunk of the paper-size
U-Net at batch 1 takes 38-47% of the fp32 time of the previous kernels, with chunks within
2e-2 of fp32 in normalized action units.

torch marks its quantized tensor types as deprecated (pytorch issue 184982); the ops are
in torch 2.14, which this project pins.
"""

from __future__ import annotations

import functools
import warnings

import torch
from torch import nn

from affordflow.nn.lowp import Bf16Conv1d, convert_layers

#: layers with fewer weights stay fp32; at 1M the paper-size U-Net quantizes 88% of its
#: weights (its 512- and 1024-channel layers) and the 4.6M Push-T CPU U-Net none
MIN_WEIGHTS = 1_000_000


@functools.cache
def cpu_has_int8_kernels() -> bool:
    """True where torch's x86 (fbgemm) quantized engine runs."""
    return any(engine in torch.backends.quantized.supported_engines for engine in ("x86", "fbgemm"))


class Int8Linear(nn.Module):
    """y = x W^T + b with W stored as per-channel int8; x (N, in) and y are fp32."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None, split: bool = False):
        super().__init__()
        if split:
            raise ValueError("split is an option of the bf16 copy, not of the int8 one")
        weight = weight.detach().float().contiguous()
        scales = (weight.abs().amax(dim=1) / 127.0).clamp_min(1e-12).double()
        zero_points = torch.zeros(weight.shape[0], dtype=torch.long)
        with warnings.catch_warnings():  # the deprecation notice of quantized tensors (module docstring)
            warnings.simplefilter("ignore", UserWarning)
            quantized = torch.quantize_per_channel(weight, scales, zero_points, 0, torch.qint8)
        bias = None if bias is None else bias.detach().float().contiguous()
        # a plain attribute: the packed weight is an opaque fbgemm object, never in a state_dict
        self.packed = torch.ops.quantized.linear_prepack(quantized, bias)
        self.out_features = weight.shape[0]

    @classmethod
    def from_linear(cls, linear: nn.Linear) -> "Int8Linear":
        return cls(linear.weight, linear.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows = x.reshape(-1, x.shape[-1]).float().contiguous()
        y = torch.ops.quantized.linear_dynamic(rows, self.packed, True)  # reduce_range
        return y.view(*x.shape[:-1], self.out_features)


class Int8Conv1d(Bf16Conv1d):
    """Conv1d / ConvTranspose1d as im2col + one int8 matrix multiply (see Bf16Conv1d)."""

    LINEAR = Int8Linear


@torch.no_grad()
def int8_inference_copy(module: nn.Module, min_weights: int | None = None) -> nn.Module:
    """An eval-mode copy of `module` for inference whose Conv1d / ConvTranspose1d / Linear
    layers of at least `min_weights` (default MIN_WEIGHTS) weights hold int8 weights; the
    source is left as it is."""
    return convert_layers(module, Int8Linear, Int8Conv1d, MIN_WEIGHTS if min_weights is None else min_weights).eval()


def has_int8_layers(module: nn.Module, min_weights: int | None = None) -> bool:
    """Whether int8_inference_copy would convert any layer of `module`."""
    min_weights = MIN_WEIGHTS if min_weights is None else min_weights
    def converted(m: nn.Module) -> bool:  # the layers convert_layers replaces
        return type(m) in (nn.Linear, nn.ConvTranspose1d) or isinstance(m, nn.Conv1d)

    return any(converted(m) and m.weight.numel() >= min_weights for m in module.modules())
