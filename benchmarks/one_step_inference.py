"""Chunk latency on CPU: main's previous fp32 kernels, fp32 eager and affordflow's int8 and
bf16 inference copies, side by side.

    python benchmarks/one_step_inference.py                      # paper-size U-Net, random weights
    python benchmarks/one_step_inference.py --ckpt path/last.ckpt   # a trained policy

The network is the paper-size ConditionalUnet1D of the Push-T low-dim policy (63,554,434
parameters, down_dims 256/512/1024; To = 2 steps of 18 + 2 observation features). Each
row times `Policy.predict_chunk` (normalization, sampling loop, unnormalization) for one
sampler and step count, the paths interleaved in each round; the table shows the median
over rounds of the per-call median. "before" is fp32 with main's previous convolution
kernels (benchmarks/conv_before.py: torch's direct convolution below 512 input channels,
F.unfold + matmul above), "fp32" fp32 eager as it runs now (unet1d.Conv1d: per shape,
the kernel measured faster), "int8" the int8 inference copy (affordflow/nn/int8.py; x86
CPUs), "bf16" the bf16 one (CPUs with AMX or AVX-512 bf16 only: elsewhere its kernels are
emulated); speedups are against "before". All paths draw the same noise, so `max |err|` (against "before") is the
numerical difference alone, in normalized action units (actions span [-1, 1]).
"split" is the bf16 path with the head/remainder split of the activations
(affordflow/nn/lowp.py, off by default): more operations, less activation rounding.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from conv_before import use_before_convs

from affordflow.nn.int8 import cpu_has_int8_kernels
from affordflow.nn.lowp import InferenceCopy, cpu_has_bf16_kernels
from affordflow.policies import Policy

SHAPES = {"keypoint": [18], "agent_pos": [2]}
PAPER_UNET = {"down_dims": [256, 512, 1024], "kernel_size": 5, "n_groups": 8}
CASES = [("flow", 1, 1), ("flow", 4, 1), ("flow", 16, 1), ("ddim", 16, 1), ("flow", 1, 10)]


def build(sampler: str, ckpt: str | None) -> Policy:
    if ckpt:
        policy = Policy.load_from_checkpoint(ckpt, map_location="cpu", sampler=sampler, sampler_kwargs={})
    else:
        torch.manual_seed(0)
        policy = identity_normalization(Policy(shapes=SHAPES, action_dim=2, network_kwargs=PAPER_UNET, sampler=sampler))
    return policy.eval()


def identity_normalization(policy: Policy) -> Policy:
    """`policy` with its normalizer fitted to [-1, 1] for every key: chunk errors then read
    in normalized units."""
    policy.normalizer.fit({key: torch.tensor([[-1.0] * d[0], [1.0] * d[0]]) for key, d in {**SHAPES, "action": [2]}.items()})
    return policy


def observation(policy: Policy, batch: int) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    return {key: torch.rand(batch, policy.n_obs_steps, *shape, generator=generator) * 2 - 1
            for key, shape in policy.shapes.items()}


def time_call(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", help="a trained Policy checkpoint (default: the paper-size U-Net, random weights)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5, help="calls per round and path")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU capability "
          f"{torch.backends.cpu.get_cpu_capability()}, bf16 kernels (AMX or AVX-512 bf16): {cpu_has_bf16_kernels()}")

    flow = build("flow", args.ckpt)
    ddim = build("ddim", args.ckpt)
    ddim.load_state_dict(flow.state_dict())  # the same weights under both samplers
    before = {"flow": use_before_convs(build("flow", args.ckpt)), "ddim": use_before_convs(build("ddim", args.ckpt))}
    for old in before.values():
        old.load_state_dict(flow.state_dict())
        old.inference_precision = "fp32"
    print(f"network parameters: {sum(p.numel() for p in flow.model['network'].parameters()):,}")

    if cpu_has_bf16_kernels():  # the first bf16 call builds the bf16 copy (cast once, reused until the weights change)
        flow.inference_precision = "bf16"
        start = time.perf_counter()
        flow.predict_chunk(observation(flow, 1), num_steps=1)
        print(f"building the bf16 copy + first call: {1e3 * (time.perf_counter() - start):.0f} ms")

    paths = ("before", "fp32") + (("int8",) if cpu_has_int8_kernels() else ())
    if cpu_has_bf16_kernels():
        paths += ("bf16", "split")  # split: bf16 with the head/remainder split of the activations
    else:  # emulated bf16 kernels: many times slower, not worth timing
        print("no bf16 kernels on this CPU (neither AMX nor AVX-512 bf16): the bf16 paths are left out")
    header = f"{'sampler':>8} {'steps':>5} {'batch':>5} | {'before ms':>9} | " + " | ".join(
        f"{path + ' ms':>{10 if path == 'split' else 8}} {'speedup':>7} {'max |err|':>9}" for path in paths[1:])
    print(header + "\n" + "-" * len(header))
    for sampler, steps, batch in CASES:
        policy = flow if sampler == "flow" else ddim
        obs = observation(policy, batch)
        copies = {False: policy._inference_copy, True: InferenceCopy(split=True)}

        def chunk(path: str) -> torch.Tensor:
            if path == "before":
                return before[sampler].predict_chunk(obs, num_steps=steps, generator=torch.Generator().manual_seed(1))
            policy.inference_precision = "bf16" if path == "split" else path
            policy._inference_copy = copies[path == "split"]
            return policy.predict_chunk(obs, num_steps=steps, generator=torch.Generator().manual_seed(1))

        reference = chunk("before")
        errors = {path: float((chunk(path) - reference).abs().max()) for path in paths[1:]}
        rounds = {path: [] for path in paths}
        for _ in range(args.rounds):
            for path in paths:
                chunk(path)  # warm
                rounds[path].append(time_call(lambda: chunk(path), args.repeats))
        ms = {path: 1e3 * statistics.median(rounds[path]) for path in paths}
        cells = [f"{ms[path]:{10 if path == 'split' else 8}.1f} {ms['before'] / ms[path]:6.2f}x {errors[path]:9.2e}"
                 for path in paths[1:]]
        print(f"{sampler:>8} {steps:>5} {batch:>5} | {ms['before']:9.1f} | " + " | ".join(cells))
        policy._inference_copy = copies[False]

if __name__ == "__main__":
    main()
