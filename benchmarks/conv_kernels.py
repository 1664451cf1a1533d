"""1-D convolution kernels on CPU: torch's direct convolution against im2col + one matrix
multiply, at the layer shapes of the action U-Nets, in the same run.

    python benchmarks/conv_kernels.py [--rounds 3] [--threads 2] [--only infer|train]

Kernel-5 layers of C channels over T steps (the 4.6M Push-T CPU U-Net has 64 / 128 / 256
channels at 16 / 8 / 4 steps, the paper-size one 256 / 512 / 1024 and 2048 inputs on the
way up). "direct" is F.conv1d (oneDNN, or torch's fallback kernel for small inputs);
"F.unfold" is im2col through F.unfold on the input viewed as an image (what
unet1d.Conv1d ran for 512+ input channels before); "strided" is
`affordflow.nn.im2col` (F.pad + Tensor.unfold + one copy), the matrix multiply of
unet1d.Conv1d now. Inference: no grad, batch 1 and 10; training: forward + backward, batch
64 and 128. Microseconds per call, medians over rounds; "x" is direct / that column.
"picks" is the kernel unet1d.Conv1d measured faster for the shape on this machine
(affordflow/nn/conv_kernel.py: a few calls, once per shape), to compare with the medians.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from affordflow.nn import conv_kernel
from affordflow.nn.unet1d import Conv1d

KERNEL, PADDING = 5, 2
SHAPES = [(64, 16), (128, 8), (256, 4), (256, 8), (256, 16), (512, 4), (512, 8), (1024, 4), (1024, 8), (1024, 16)]


def unfold_matmul(x, weight, bias):
    batch, channels, length = x.shape
    columns = F.unfold(x.unsqueeze(2), (1, KERNEL), padding=(0, PADDING)).transpose(1, 2)
    y = F.linear(columns.reshape(batch * length, channels * KERNEL), weight.reshape(weight.shape[0], -1), bias)
    return y.view(batch, length, -1).transpose(1, 2)


VARIANTS = {
    "direct": lambda x, w, b: F.conv1d(x, w, b, padding=PADDING),
    "F.unfold": unfold_matmul,
}


def time_call(fn, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def bench(mode: str, channels: int, length: int, batch: int, rounds: int) -> dict[str, float]:
    torch.manual_seed(0)
    train = mode == "train"
    weight = (torch.randn(channels, channels, KERNEL) / (channels * KERNEL) ** 0.5).requires_grad_(train)
    bias = torch.randn(channels).requires_grad_(train)
    x = torch.randn(batch, channels, length, requires_grad=train)
    conv = Conv1d(channels, channels, KERNEL, padding=PADDING)
    conv.weight.requires_grad_(train)
    variants = {**VARIANTS, "strided": conv._matmul_kernel}  # the layer's own matrix multiply
    reference = variants["direct"](x, weight, bias)
    calls = max(3, int((2e4 if not train else 1.5e3) / (channels * batch ** 0.5)))

    def make_call(variant):
        def call():
            if train:
                y = variant(x, weight, bias)
                y.backward(torch.ones_like(y))
            else:
                with torch.no_grad():
                    variant(x, weight, bias)
        return call

    calls_of = {name: make_call(variant) for name, variant in variants.items()}
    for name, variant in variants.items():  # same values, and a warm-up call
        with torch.no_grad():
            torch.testing.assert_close(variant(x, weight, bias), reference, rtol=1e-4, atol=1e-4)
        calls_of[name]()
    runs = {name: [] for name in variants}
    for _ in range(rounds):  # variants alternate within each round
        for name, call in calls_of.items():
            runs[name].append(time_call(call, calls))
    medians = {name: statistics.median(times) for name, times in runs.items()}
    with torch.enable_grad() if train else torch.no_grad():
        medians["picks"] = "matmul" if conv_kernel.use_matmul(conv, x, conv._direct_kernel, conv._matmul_kernel) else "direct"
    return medians


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--only", choices=["infer", "train"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.rounds} rounds, us per call")
    print(f"{'mode':>5} | {'C':>5} | {'T':>3} | {'batch':>5} | {'direct':>9} | {'F.unfold':>9} | {'x':>5} | {'strided':>9} | {'x':>5} | picks")
    for mode, batches in (("infer", (1, 10)), ("train", (64, 128))):
        if args.only not in (None, mode):
            continue
        for channels, length in SHAPES:
            for batch in batches:
                us = bench(mode, channels, length, batch, args.rounds)
                print(f"{mode:>5} | {channels:>5} | {length:>3} | {batch:>5} | {us['direct']:9.1f} | {us['F.unfold']:9.1f} | "
                      f"{us['direct'] / us['F.unfold']:5.2f} | {us['strided']:9.1f} | {us['direct'] / us['strided']:5.2f} | {us['picks']}",
                      flush=True)


if __name__ == "__main__":
    main()
