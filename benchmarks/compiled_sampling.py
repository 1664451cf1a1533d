"""Chunk latency of compiled sampling against eager, side by side in one run.

    python benchmarks/compiled_sampling.py                  # a GPU if there is one, else the CPU
    python benchmarks/compiled_sampling.py --device cpu --size small --cases "flow 1" --rounds 1

Each row times `Policy.predict_chunk` (normalization, the sampling loop, unnormalization)
of the Push-T low-dim policy for one sampler and step count, the variants interleaved in
each round; the table shows the median over rounds of the per-call median, in ms per
chunk. Variants (`Policy(inference_compile=...)`, fp32 weights in all):
    eager            inference_compile=off
    compiled         inference_compile=default: inductor's kernels for the encoder and network
    CUDA graphs      inference_compile=reduce-overhead (GPU only): each network call replays
                     a captured CUDA graph, so a chunk launches one graph per step instead
                     of every kernel of the network
The sampler's loop and its noise stay eager in every variant, and all draw the same
noise, so `max |diff|` (against eager, normalized action units) is the numerical
difference alone. The first call of each compiled variant compiles; its seconds are
printed apart and not in the table. On a GPU every timed call ends with a synchronize.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from one_step_inference import PAPER_UNET, SHAPES, identity_normalization, observation

from affordflow.policies import Policy
from affordflow.registry import NETWORKS

SIZES = {
    "paper": PAPER_UNET,  # 63,554,434 parameters
    "cpu": {"down_dims": [64, 128, 256], "kernel_size": 5, "n_groups": 8},  # configs/pusht/*_cpu.yaml: 4.6M
    "small": NETWORKS.get("unet1d").SMALL_OPTIONS,  # tests
}
VARIANTS = {"eager": "off", "compiled": "default", "CUDA graphs": "reduce-overhead"}


def parse_cases(text: str) -> list[tuple[str, int]]:
    """"flow 1, ddim 16" -> [("flow", 1), ("ddim", 16)]."""
    cases = []
    for item in text.split(","):
        sampler, _, steps = item.strip().partition(" ")
        if sampler not in ("flow", "ddim") or not steps.strip().isdigit():
            raise SystemExit(f"--cases: {item.strip()!r} is not '<flow|ddim> <steps>', e.g. 'flow 1, ddim 16'")
        cases.append((sampler, int(steps)))
    return cases


def build(sampler: str, size: str, mode: str, device: str) -> Policy:
    torch.manual_seed(0)  # the same weights in every variant and under both samplers
    policy = Policy(shapes=SHAPES, action_dim=2, network_kwargs=SIZES[size], sampler=sampler,
                    sampler_kwargs={}, use_ema=False, inference_precision="fp32", inference_compile=mode)
    return identity_normalization(policy).to(device).eval()


def chunk_seconds(policy: Policy, obs: dict, steps: int, calls: int) -> float:
    """Median seconds of `calls` chunks (each with its own noise), synchronized on a GPU."""
    cuda = obs["agent_pos"].is_cuda
    times = []
    for call in range(calls):
        generator = torch.Generator().manual_seed(call)
        if cuda:
            torch.cuda.synchronize()
        start = time.perf_counter()
        policy.predict_chunk(obs, num_steps=steps, generator=generator)
        if cuda:
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--size", choices=SIZES, default="paper", help="the U-Net: paper 63.6M, cpu 4.6M, small (tests)")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--cases", default="flow 1, flow 4, flow 16, ddim 16", help="sampler and steps per row")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=10, help="timed chunks per round and variant")
    args = parser.parse_args()
    cases = parse_cases(args.cases)
    device = torch.device(args.device)
    variants = {name: mode for name, mode in VARIANTS.items() if device.type == "cuda" or name != "CUDA graphs"}
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    tf32 = f", cuDNN TF32 {torch.backends.cudnn.allow_tf32}" if device.type == "cuda" else ""
    print(f"torch {torch.__version__}, {where}{tf32}; U-Net {args.size}, batch {args.batch}")

    rows = []
    for sampler, steps in cases:
        policies = {name: build(sampler, args.size, mode, args.device) for name, mode in variants.items()}
        obs = {key: value.to(device) for key, value in observation(policies["eager"], args.batch).items()}
        first = {}
        for name, policy in policies.items():  # the first call compiles (and warms the eager kernels)
            start = time.perf_counter()
            policy.predict_chunk(obs, num_steps=steps, generator=torch.Generator().manual_seed(0))
            first[name] = time.perf_counter() - start
        reference = policies["eager"].predict_chunk(obs, num_steps=steps, generator=torch.Generator().manual_seed(0))
        diff = {name: float((policy.predict_chunk(obs, num_steps=steps, generator=torch.Generator().manual_seed(0))
                             - reference).abs().max()) for name, policy in policies.items() if name != "eager"}
        times = {name: [] for name in policies}
        for _ in range(args.rounds):
            for name, policy in policies.items():
                times[name].append(chunk_seconds(policy, obs, steps, args.calls))
        ms = {name: 1000 * statistics.median(values) for name, values in times.items()}
        rows.append((f"{sampler} {steps}", ms, diff, first))
        print(f"{sampler} {steps}: first call (compiles) " + ", ".join(f"{n} {s:.1f} s" for n, s in first.items()), flush=True)

    names = list(variants)
    print()
    print("| chunk | " + " | ".join(f"{n} ms" for n in names) + " | " + " | ".join(f"{n} vs eager" for n in names[1:])
          + " | " + " | ".join(f"{n} max abs diff" for n in names[1:]) + " |")
    print("|---" * (1 + 2 * len(names) - 1 + len(names) - 1) + "|")
    for label, ms, diff, _ in rows:
        print(f"| {label} | " + " | ".join(f"{ms[n]:.2f}" for n in names) + " | "
              + " | ".join(f"{ms['eager'] / ms[n]:.2f}x" for n in names[1:]) + " | "
              + " | ".join(f"{diff[n]:.1e}" for n in names[1:]) + " |")


if __name__ == "__main__":
    main()
