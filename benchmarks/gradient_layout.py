"""What strided tensors around the matrix-multiply convolution cost in training, and what
the contiguous ones of `unet1d.Conv1d` now save, in the same run.

    python benchmarks/gradient_layout.py [--rounds 5]

Before, the matmul kernel returned its output as a transposed view, (B, C_out, T') with
strides (T' * C_out, 1, C_out), and for 1x1 layers (the skip connections) im2col's
backward handed the input's gradient back transposed too. The elementwise ops around the layer
(GroupNorm, FiLM, Mish, the skip sum) then run on that layout, forward and backward.
Now the output is copied to a contiguous tensor and the gradient too
(`affordflow.nn.im2col`).

1. Elementwise ops on a (128, 256, 4) tensor, the 4.6M U-Net's widest activation at batch
   128: strided against contiguous operands, fp32 and bf16, microseconds per call.
2. One training step of the 4.6M Push-T U-Net at batch 128 (that of
   benchmarks/train_roofline.py) with every convolution on the matmul kernel
   (AFFORDFLOW_CONV1D=matmul: on CPUs where the measurement picks it, as on the AMD EPYC
   with AVX2, or under bf16 autocast), "strided" being main's previous kernel put back;
   the two alternate within each round, ms per step, medians.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from contextlib import contextmanager, nullcontext

import torch
import torch.nn.functional as F

from train_roofline import make_step, median_seconds

from affordflow.nn import im2col as im2col_module
from affordflow.nn import unet1d
from affordflow.nn.lowp import cpu_has_bf16_kernels

SHAPE = (128, 256, 4)


def microseconds(fn, calls: int = 50) -> float:
    return 1e6 * median_seconds(fn, calls)


def elementwise_rows(dtype: torch.dtype) -> dict[str, tuple[float, float]]:
    """op -> (strided us, contiguous us)."""
    x = torch.randn(SHAPE, dtype=dtype)
    contiguous = torch.randn(SHAPE, dtype=dtype)
    strided = torch.randn(SHAPE[0], SHAPE[2], SHAPE[1], dtype=dtype).transpose(1, 2)  # as the old kernel's
    ops = {
        "Mish backward": lambda g: torch.ops.aten.mish_backward(g, x),
        "Mish forward": F.mish,
        "multiply (FiLM scale)": lambda g: g * x,
        "GroupNorm forward": lambda g: F.group_norm(g, 8),
    }
    return {name: (microseconds(lambda: op(strided)), microseconds(lambda: op(contiguous))) for name, op in ops.items()}


class _Identity:
    @staticmethod
    def apply(x: torch.Tensor) -> torch.Tensor:
        return x


def _strided_matmul_kernel(self, x, weight, bias):  # main's previous kernel: a transposed view out
    (kernel,), (stride,), (padding,) = self.kernel_size, self.stride, self.padding
    y = F.linear(im2col_module.im2col(x, kernel, stride, padding), weight.reshape(self.out_channels, -1), bias)
    return y.view(x.shape[0], -1, self.out_channels).transpose(1, 2)


@contextmanager
def strided_layouts():
    """Main's previous layouts: the kernel's output a transposed view, im2col's gradient strided."""
    saved = im2col_module._ContiguousGradient, unet1d.Conv1d._matmul_kernel
    im2col_module._ContiguousGradient, unet1d.Conv1d._matmul_kernel = _Identity, _strided_matmul_kernel
    try:
        yield
    finally:
        im2col_module._ContiguousGradient, unet1d.Conv1d._matmul_kernel = saved


def step_ms(rounds: int, bf16: bool, repeats: int = 6) -> dict[str, float]:
    _, step = make_step(128, bf16)
    variants = {"strided (before)": strided_layouts, "contiguous (now)": nullcontext}
    for layout in variants.values():
        with layout():
            step()  # warm-up
    runs = {name: [] for name in variants}
    for _ in range(rounds):
        for name, layout in variants.items():
            with layout():
                times = []
                for _ in range(repeats):
                    start = time.perf_counter()
                    step()
                    times.append(time.perf_counter() - start)
            runs[name].append(1e3 * statistics.median(times))
    return {name: statistics.median(values) for name, values in runs.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    os.environ["AFFORDFLOW_CONV1D"] = "matmul"  # every layer on the kernel compared here; nothing measured
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    dtypes = [torch.float32] + ([torch.bfloat16] if cpu_has_bf16_kernels() else [])

    print(f"\nelementwise ops on {SHAPE}, us per call (median of 50)")
    print(f"{'':>22} | " + " | ".join(f"{str(d).removeprefix('torch.') + ' strided':>16} | {'contiguous':>10}" for d in dtypes))
    rows = {dtype: elementwise_rows(dtype) for dtype in dtypes}
    for name in rows[torch.float32]:
        print(f"{name:>22} | " + " | ".join(f"{rows[d][name][0]:16.0f} | {rows[d][name][1]:10.0f}" for d in dtypes))

    print(f"\ntraining step, 4.6M U-Net, batch 128, every convolution on the matmul kernel, ms (median of {args.rounds} rounds)")
    for bf16 in [False] + ([True] if torch.bfloat16 in dtypes else []):
        ms = step_ms(args.rounds, bf16)
        before, now = ms["strided (before)"], ms["contiguous (now)"]
        print(f"{'bf16 autocast' if bf16 else 'fp32':>14} | strided (before) {before:6.1f} | contiguous (now) {now:6.1f} | "
              f"{before / now:.2f}x")


if __name__ == "__main__":
    main()
