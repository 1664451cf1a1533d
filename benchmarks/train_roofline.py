"""How close the Push-T CPU training step is to what this CPU can do: FLOPs per step, the
rate the convolutions reach against the fastest matrix product torch's libraries (MKL,
oneDNN) compute on this machine, and where the rest of the step goes, in fp32 and under
bf16 autocast.

    python benchmarks/train_roofline.py [--rounds 3] [--batch 128]

The step is that of `configs/pusht/lowdim.yaml` + `configs/pusht/lowdim_cpu.yaml` (the
4.6M-parameter ConditionalUnet1D 64/128/256, batch 128): flow-matching loss, backward,
gradient clipping at 1.0, fused AdamW, with the convolution kernels as `unet1d.Conv1d`
measures them. FLOPs are torch's FLOP counter over one forward + backward (matrix
multiplies and convolutions; the elementwise work is not counted). The peak is a 2048 x 2048
x 2048 product in the same dtype and thread count, run two ways: `torch.mm` (the BLAS torch
was built with, MKL in the PyPI wheels) and a 1x1 convolution, which oneDNN computes. The
two libraries need not agree: on a 2-core AMD EPYC with AVX-512, MKL's fp32 product ran at
about two thirds of oneDNN's, so `torch.mm` alone understates what the cores can do; the
convolutions' rate is read against the higher of the two. The op shares come from torch's
profiler over `--rounds` x 5 steps (self CPU time; its overhead makes the profiled step
slower than the timed one, so shares, not times, are what to read).
"""

from __future__ import annotations

import argparse
import statistics
import time
from contextlib import nullcontext

import torch
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode

from train_throughput import training_step

from affordflow.nn.lowp import cpu_has_bf16_kernels
from affordflow.policies import Policy

SHAPES = {"keypoint": [18], "agent_pos": [2]}
CPU_UNET = {"down_dims": [64, 128, 256], "kernel_size": 5, "n_groups": 8}
# profiler op names -> the parts of the step they belong to
PARTS = {
    "convolution forward": ("aten::mkldnn_convolution", "aten::slow_conv_transpose1d"),
    "convolution backward": ("aten::convolution_backward",),
    "Mish": ("aten::mish", "aten::mish_backward"),
    "GroupNorm": ("aten::native_group_norm", "aten::native_group_norm_backward"),
    "matrix multiplies": ("aten::mm", "aten::addmm", "aten::bmm"),
    "optimizer + clipping": ("aten::_fused_adamw_", "aten::linalg_vector_norm", "aten::_foreach_mul_",
                             "aten::_foreach_norm"),
}


def make_step(batch: int, bf16: bool):
    torch.manual_seed(0)
    policy = Policy(shapes=SHAPES, action_dim=2, network_kwargs=CPU_UNET, use_ema=False)
    policy.normalizer.fit({"keypoint": torch.randn(100, 18), "agent_pos": torch.randn(100, 2),
                           "action": torch.randn(100, 2)})
    generator = torch.Generator().manual_seed(0)
    data = {"obs": {key: torch.randn(batch, 2, *shape, generator=generator) for key, shape in SHAPES.items()},
            "action": torch.randn(batch, 16, 2, generator=generator)}
    params = list(policy.model.parameters())
    optimizer = torch.optim.AdamW(params, lr=1e-4, fused=True)

    def loss():
        with torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext():
            return policy.compute_loss(data, policy.model)

    return loss, training_step(loss, optimizer, params)


def flops_per_step(loss) -> dict[str, float]:
    with FlopCounterMode(display=False) as counter:
        loss().backward()
    counts = {str(op).removeprefix("aten."): n for op, n in counter.get_flop_counts()["Global"].items()}
    return {"total": counter.get_total_flops(),
            "convolution": counts.get("convolution", 0) + counts.get("convolution_backward", 0)}


def median_seconds(fn, calls: int) -> float:
    """Seconds of the median call after three warm-up calls (oneDNN builds its primitive on
    the first; this machine's noise is 10-20% from call to call)."""
    for _ in range(3):
        fn()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def product_as_convolution(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(input, weight) of the 1x1 convolution whose output, (1, N, M), is (a @ b).T for
    a: (M, K), b: (K, N): the K columns of a are the input channels of M time steps."""
    return a.t().contiguous()[None], b.t().contiguous()[..., None]


def peaks(dtype: torch.dtype, size: int = 2048, calls: int = 15) -> dict[str, float]:
    """FLOP/s of one size^3 product: by `torch.mm` (BLAS) and as a 1x1 convolution (oneDNN)."""
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    rows, weight = product_as_convolution(a, b)
    flops = 2 * size**3
    return {"torch.mm": flops / median_seconds(lambda: a @ b, calls),
            "1x1 convolution": flops / median_seconds(lambda: torch.nn.functional.conv1d(rows, weight), calls)}


def seconds_per_step(step, rounds: int, repeats: int = 10) -> float:
    medians = []
    for _ in range(rounds):
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            step()
            times.append(time.perf_counter() - start)
        medians.append(statistics.median(times))
    return statistics.median(medians)


def shares(step, steps: int) -> dict[str, float]:
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            step()
    self_us = {event.key: event.self_cpu_time_total for event in prof.key_averages()}
    total = sum(self_us.values())
    parts = {part: sum(self_us.get(op, 0) for op in ops) / total for part, ops in PARTS.items()}
    return parts | {"the rest": 1 - sum(parts.values())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--batch", type=int, default=128)
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU capability "
          f"{torch.backends.cpu.get_cpu_capability()}, bf16 kernels: {cpu_has_bf16_kernels()}")
    modes = ["fp32"] + (["bf16 autocast"] if cpu_has_bf16_kernels() else [])
    rows = {}
    for mode in modes:
        bf16 = mode != "fp32"
        loss, step = make_step(args.batch, bf16)
        for _ in range(5):  # measures the convolution kernels (before counting: those calls are not the step's)
            step()
        flops = flops_per_step(loss)
        seconds = seconds_per_step(step, args.rounds)
        part = shares(step, 5 * args.rounds)
        conv_seconds = seconds * (part["convolution forward"] + part["convolution backward"])
        peak = peaks(torch.bfloat16 if bf16 else torch.float32)
        conv_rate = flops["convolution"] / conv_seconds
        rows[mode] = {"ms": 1e3 * seconds, "step GFLOP/s": flops["total"] / seconds / 1e9,
                      "conv GFLOP/s": conv_rate / 1e9,
                      "peak GFLOP/s, torch.mm": peak["torch.mm"] / 1e9,
                      "peak GFLOP/s, 1x1 conv": peak["1x1 convolution"] / 1e9,
                      "conv % of the peak": 100 * conv_rate / max(peak.values()),
                      "GFLOP": flops["total"] / 1e9, **part}
    print(f"\none training step, 4.6M Push-T U-Net, batch {args.batch}, median of {args.rounds} rounds of 10 steps")
    print(f"{'':>22} | " + " | ".join(f"{mode:>13}" for mode in modes))
    for key in ["GFLOP", "ms", "step GFLOP/s", "conv GFLOP/s", "peak GFLOP/s, torch.mm", "peak GFLOP/s, 1x1 conv",
                "conv % of the peak"]:
        print(f"{key:>22} | " + " | ".join(f"{rows[mode][key]:13.1f}" for mode in modes))
    print("share of the step (profiler, self CPU time):")
    for key in [*PARTS, "the rest"]:
        print(f"{key:>22} | " + " | ".join(f"{100 * rows[mode][key]:12.1f}%" for mode in modes))


if __name__ == "__main__":
    main()
