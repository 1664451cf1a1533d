"""Milliseconds per action chunk (batch 1, CPU) for each sampler and step count, on the
same Push-T low-dim policy network, measured side by side in one process.

    python benchmarks/inference_steps.py [--down-dims 256 512 1024] [--rounds 5] [--threads 2]

Every variant runs once per round, in a shuffled order, so machine noise spreads over all
of them; the table reports the median and the spread over rounds. The weights are random:
speed does not depend on training (the adaptive solvers' step counts do — see nfe).
"""

from __future__ import annotations

import argparse
import random
import statistics
import time

import torch
from rich.console import Console
from rich.table import Table

from affordflow.policies import Policy

VARIANTS = [
    ("flow", {"solver": "euler"}, 1), ("flow", {"solver": "euler"}, 2), ("flow", {"solver": "euler"}, 4),
    ("flow", {"solver": "euler"}, 8), ("flow", {"solver": "euler"}, 16),
    ("ddpm", {}, 16), ("ddpm", {}, 100),
    ("ddim", {}, 1), ("ddim", {}, 4), ("ddim", {}, 8), ("ddim", {}, 16),
    ("regression", {}, 1),
]


def make_policy(sampler: str, sampler_kwargs: dict, down_dims: list[int]) -> Policy:
    torch.manual_seed(0)
    policy = Policy(shapes={"keypoint": [18], "agent_pos": [2]}, action_dim=2, sampler=sampler,
                    sampler_kwargs=sampler_kwargs, network_kwargs={"down_dims": down_dims})
    policy.normalizer.fit({"keypoint": torch.rand(100, 18) * 512, "agent_pos": torch.rand(100, 2) * 512,
                           "action": torch.rand(100, 2) * 512})
    return policy.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--down-dims", type=int, nargs="+", default=[256, 512, 1024])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3, help="chunks per variant per round")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    obs = {"keypoint": torch.rand(1, 2, 18) * 512, "agent_pos": torch.rand(1, 2, 2) * 512}
    # one trained-once model per training method: DDPM and DDIM share the epsilon model's
    # architecture, flow and regression have their own; the network is identical in size
    policies = {name: make_policy(name, kwargs, args.down_dims) for name, kwargs, _ in VARIANTS}
    timings: dict[int, list[float]] = {i: [] for i in range(len(VARIANTS))}
    for i, (name, _, steps) in enumerate(VARIANTS):  # warm-up
        policies[name].predict_action(obs, num_steps=steps)
    for _ in range(args.rounds):
        order = list(range(len(VARIANTS)))
        random.shuffle(order)
        for i in order:
            name, _, steps = VARIANTS[i]
            start = time.perf_counter()
            for _ in range(args.repeats):
                policies[name].predict_action(obs, num_steps=steps)
            timings[i].append((time.perf_counter() - start) / args.repeats * 1e3)

    params = sum(p.numel() for p in policies["flow"].model.parameters()) / 1e6
    table = Table(title=f"ms per action chunk, batch 1, CPU ({args.threads} threads), "
                        f"ConditionalUnet1D {args.down_dims} ({params:.1f}M params), Tp=16")
    for column in ("sampler", "steps", "median ms", "min ms", "max ms", "vs flow-1"):
        table.add_column(column, justify="right")
    base = statistics.median(timings[0])
    for i, (name, _, steps) in enumerate(VARIANTS):
        ms = timings[i]
        med = statistics.median(ms)
        table.add_row(name, str(steps), f"{med:.1f}", f"{min(ms):.1f}", f"{max(ms):.1f}", f"{med / base:.1f}x")
    Console().print(table)


if __name__ == "__main__":
    main()
