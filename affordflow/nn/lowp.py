"""bf16-weight inference copies of networks, for small-batch inference on CPU.

A batch-1 forward of the paper-size ConditionalUnet1D (63.6M parameters) reads all 254 MB
of its fp32 weights and does little arithmetic per weight: its time is set by how fast
the kernels stream weights, so halving the bytes nearly halves the time. Here every
Conv1d, ConvTranspose1d and Linear is replaced by one bf16 matrix multiply against a
weight cast to bf16 and packed in oneDNN's blocked (AMX) layout once; activations are
rounded to bf16 at the multiply's input, everything else (bias, GroupNorm, Mish, FiLM)
stays fp32. Autocast, by contrast, re-casts the fp32 weights on every call: more bytes,
not fewer.

Optionally (`split=True`) the fp32 input of each multiply is split into a bf16 head and a
bf16 remainder, stacked as extra rows of the same multiply: the weights are still read
once and the activation rounding error mostly goes. On the paper-size U-Net that halves
the error of one raw network call, but not of whole flow chunks, and costs 14-35% more
time (docs/performance.md), so it is off by default.

A convolution becomes a matrix multiply by unfolding its input windows (im2col), and a
transposed convolution becomes a convolution over the zero-upsampled input with the
flipped kernel.

`InferenceCopy` keeps one such copy per source module and rebuilds it when any source
weight changed (EMA updates, optimizer steps, `load_state_dict`: each bumps the tensor's
version counter), so a cached copy is never stale.
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from affordflow.nn.im2col import im2col

DTYPE = torch.bfloat16


@functools.cache
def cpu_has_bf16_kernels() -> bool:
    """True on a CPU with bf16 matrix instructions, AMX bf16 tiles or AVX-512 bf16 dot
    products (Linux: /proc/cpuinfo), and a oneDNN build with bf16. Without either, oneDNN
    emulates bf16 and the copy is many times slower than fp32. Measured with both: a Xeon
    with AMX and an AMD EPYC with AVX-512 bf16 (docs/performance.md)."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        return False
    return (bool(flags & {"amx_bf16", "avx512_bf16"}) and torch.backends.mkldnn.is_available()
            and torch.ops.mkldnn._is_mkldnn_bf16_supported())


class Bf16Linear(nn.Module):
    """y = x W^T + b with W stored in bf16; x (N, ...) and y are fp32.

    split: multiply the bf16 head and remainder of x (see the module docstring) instead of
    x rounded to bf16.
    """

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None, split: bool = False):
        super().__init__()
        # a plain attribute, not a buffer: it may be a oneDNN (mkldnn-layout) tensor
        self.weight, self.packed = _pack(weight.detach().to(DTYPE).contiguous())
        self.register_buffer("bias", None if bias is None else bias.detach().float().clone(), persistent=False)
        self.split = split

    @classmethod
    def from_linear(cls, linear: nn.Linear, split: bool = False) -> "Bf16Linear":
        return cls(linear.weight, linear.bias, split)

    def _matmul(self, x: torch.Tensor) -> torch.Tensor:
        if self.packed:
            return torch.ops.mkldnn._linear_pointwise(x, self.weight, None, "none", [], "")
        return F.linear(x, self.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        head = x.to(DTYPE)
        if self.split:
            rest = (x - head).to(DTYPE)  # what bf16 rounding dropped from x (fp32 - bf16 is fp32)
            y = self._matmul(torch.cat([head, rest])).float()
            y = y[: len(x)] + y[len(x) :]
        else:
            y = self._matmul(head).float()
        return y if self.bias is None else y + self.bias


def _pack(weight: torch.Tensor) -> tuple[torch.Tensor, bool]:
    """(weight, packed): the bf16 weight in oneDNN's blocked (AMX) layout where this build
    has it (the op inductor's CPU freezing uses), else as it is. F.linear re-packs a plain
    weight on every call: on one core a 1024 x 5120 layer at 16 rows takes 0.48 ms packed
    against 0.79 ms plain, with identical results."""
    if weight.device.type == "cpu" and torch.backends.mkldnn.is_available():
        try:
            return torch.ops.mkldnn._reorder_linear_weight(weight, 16), True
        except (AttributeError, RuntimeError):
            pass
    return weight, False


class Bf16Conv1d(nn.Module):
    """Conv1d (B, C_in, T) -> (B, C_out, T') as im2col + one bf16 matrix multiply."""

    LINEAR = Bf16Linear  # the matrix multiply (int8.Int8Conv1d swaps it)

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None, stride: int, padding: int,
                 split: bool = False):
        super().__init__()
        out_channels, in_channels, kernel = weight.shape
        self.kernel, self.stride, self.padding = kernel, stride, padding
        # (C_out, C_in * k), in the (C_in, k) order that the unfolded windows have
        self.matmul = self.LINEAR(weight.reshape(out_channels, in_channels * kernel), bias, split)

    @classmethod
    def from_conv(cls, conv: nn.Conv1d, split: bool = False) -> "Bf16Conv1d":
        if conv.groups != 1 or conv.dilation != (1,) or conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise ValueError(f"Bf16Conv1d supports plain convolutions only, got {conv}")
        return cls(conv.weight, conv.bias, conv.stride[0], conv.padding[0], split)

    @classmethod
    def from_conv_transpose(cls, conv: nn.ConvTranspose1d, split: bool = False) -> "Bf16Conv1d":
        """The transposed convolution as a stride-1 convolution of the zero-upsampled input."""
        if conv.groups != 1 or conv.dilation != (1,) or conv.output_padding != (0,):
            raise ValueError(f"Bf16Conv1d supports plain transposed convolutions only, got {conv}")
        kernel = conv.kernel_size[0]
        weight = conv.weight.detach().flip(-1).transpose(0, 1)  # (C_in, C_out, k) -> (C_out, C_in, k)
        module = cls(weight, conv.bias, 1, kernel - 1 - conv.padding[0], split)
        module.upsample = conv.stride[0]
        return module

    upsample = 1  # > 1 for a transposed convolution: zeros inserted between input steps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.upsample > 1:
            batch, channels, length = x.shape
            spread = x.new_zeros(batch, channels, (length - 1) * self.upsample + 1)
            spread[..., :: self.upsample] = x
            x = spread
        y = self.matmul(im2col(x, self.kernel, self.stride, self.padding))  # (B * T', C_out), fp32
        return y.view(x.shape[0], -1, y.shape[-1]).transpose(1, 2)


def convert_layers(module: nn.Module, linear_cls: type, conv_cls: type, min_weights: int = 0, **options) -> nn.Module:
    """A copy of `module` whose Linear / Conv1d / ConvTranspose1d layers with at least
    `min_weights` weights are `linear_cls` / `conv_cls` (built with `options`); every other
    module is a shallow copy that shares the source's tensors (never modified here)."""
    weights = getattr(module, "weight", None)
    if weights is None or weights.numel() >= min_weights:
        if type(module) is nn.Linear:
            return linear_cls.from_linear(module, **options)
        if isinstance(module, nn.Conv1d):  # unet1d.Conv1d included
            return conv_cls.from_conv(module, **options)
        if type(module) is nn.ConvTranspose1d:
            return conv_cls.from_conv_transpose(module, **options)
    if isinstance(module, nn.MultiheadAttention):
        return module  # reads its projection weights directly, not through Linear.forward
    # own dicts, so nothing done to the copy (eval(), a new child) reaches the source
    clone = copy.copy(module)
    clone._parameters, clone._buffers = dict(module._parameters), dict(module._buffers)
    clone._modules = {name: None if child is None else convert_layers(child, linear_cls, conv_cls, min_weights, **options)
                      for name, child in module._modules.items()}
    return clone


@torch.no_grad()
def bf16_inference_copy(module: nn.Module, split: bool = False) -> nn.Module:
    """An eval-mode copy of `module` for inference whose Conv1d / ConvTranspose1d / Linear
    layers hold bf16 weights; the source module is left as it is (its parameters keep their
    requires_grad: the copy shares the small ones). `split`: see Bf16Linear."""
    return convert_layers(module, Bf16Linear, Bf16Conv1d, split=split).eval()


def _weights_key(module: nn.Module) -> tuple:
    # every in-place change of a tensor (optimizer step, EMA lerp, load_state_dict's copy_)
    # bumps its version counter; identity catches replaced tensors
    tensors = [*module.parameters(), *module.buffers()]
    return tuple((id(t), t._version, t.device) for t in tensors)


class InferenceCopy:
    """An inference copy of one module (bf16 by default; `build` makes another kind, e.g.
    int8.int8_inference_copy), rebuilt whenever the module's weights change.

    A plain object, not an nn.Module, so the copy is never saved in checkpoints."""

    def __init__(self, split: bool = False, build=None):
        self.split = split
        self.build = build or functools.partial(bf16_inference_copy, split=split)
        self._key: tuple | None = None
        self._copy: nn.Module | None = None
        self._source: int | None = None

    def get(self, module: nn.Module) -> nn.Module:
        key = (_weights_key(module), self.split)
        if self._copy is None or self._source != id(module) or key != self._key:
            self._copy, self._key, self._source = self.build(module), key, id(module)
        return self._copy

    def clear(self) -> None:
        self._key = self._copy = self._source = None
