"""Rollout throughput: closed-loop Push-T with the policy in the loop, main's engine before
this change against affordflow's sync and async engines, side by side in one run.

    python benchmarks/rollout_throughput.py [--rounds 3] [--episodes 20] [--ckpt last.ckpt]
    python benchmarks/rollout_throughput.py --only policy     # predict_action ms against batch size
    python benchmarks/rollout_throughput.py --only rollout

The policy is the flow policy of `configs/pusht/lowdim.yaml + configs/pusht/lowdim_cpu.yaml`
(4.6M-parameter ConditionalUnet1D 64/128/256, To=2, Tp=16, Ta=8, 16 Euler steps), untrained
(seeded random weights, the normalizer fitted on the 512 px workspace) unless `--ckpt` is
given: throughput does not depend on the weights, except that an untrained policy never
succeeds, so every episode runs its full `--max-steps` (300) env steps. That is the
worst case; a trained policy ends successful episodes early.

1. Rollouts: `--episodes` episodes on seeds 100000+ (the callback's and CLI's defaults).
   "before" is main's engine before this change, put back here (`before_evaluate`:
   gymnasium's SyncVectorEnv with autoreset off, all sub-envs stepped and batched, idle
   ones included, the policy noise drawn from the global RNG), and its policy runs main's
   previous convolution kernels (benchmarks/conv_before.py: torch's direct convolution
   below 512 input channels; same weights). "sync" and "async" are
   `evaluate_policy(vector_env=...)`, "overlap" adds `overlap=True` (two halves pipelined),
   "1 thread" `policy_threads=1`. Columns: wall time, env-steps/s, speed against
   "before" with 1 env, and the split of the wall time: the policy (`predict_action`),
   the envs (stepping and resets; for async only the time the main process waits for the
   workers), observation handling (batching observations for the policy; inside the
   vector env's step for "before", so counted as env there) and the rest (python loop).
2. Policy: `predict_action` ms per call against batch size, fp32 with torch's default
   intra-op threads and with 1 thread, main's previous convolution kernels ("before",
   default threads), and "auto" where the default is a bf16 or int8 copy of the weights
   (see docs/performance.md; the 4.6M network has no layer the int8 copy converts).

Variants alternate within each round; tables show medians over rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from contextlib import closing
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import yaml

from conv_before import use_before_convs

from affordflow.envs.closed_loop import check_actions, evaluate_policy
from affordflow.envs.multistep import MultiStepWrapper
from affordflow.metrics.coverage import aggregate
from affordflow.policies import Policy
from affordflow.registry import ENVS

REPO = Path(__file__).resolve().parents[1]
CONFIGS = [REPO / "configs" / "pusht" / "lowdim.yaml", REPO / "configs" / "pusht" / "lowdim_cpu.yaml"]
ENV_KWARGS = {"obs_type": "keypoint"}


def build_policy(ckpt: str | None) -> Policy:
    if ckpt:
        return Policy.load_from_checkpoint(ckpt, map_location="cpu").eval()
    init_args: dict = {}
    for config in CONFIGS:
        for key, value in yaml.safe_load(config.read_text())["model"]["init_args"].items():
            init_args[key] = value
    torch.manual_seed(0)
    policy = Policy(shapes={"keypoint": [18], "agent_pos": [2]}, action_dim=2, n_obs_steps=2, horizon=16,
                    n_action_steps=8, **init_args)
    g = torch.Generator().manual_seed(0)
    policy.normalizer.fit({"keypoint": torch.rand(1000, 18, generator=g) * 512,
                           "agent_pos": torch.rand(1000, 2, generator=g) * 512,
                           "action": torch.rand(1000, 2, generator=g) * 512})
    return policy.eval()


def before_evaluate(policy, n_episodes: int, seed: int, n_envs: int, max_episode_steps: int) -> dict:
    """main's evaluate_policy before this change (videos left out), timed like the new one."""
    timing = {"policy": 0.0, "env": 0.0, "obs": 0.0, "total": 0.0, "env_steps": 0}
    n_envs = min(n_envs, n_episodes)

    def make_env():
        return MultiStepWrapper(ENVS.build("pusht", ENV_KWARGS), n_obs_steps=policy.n_obs_steps,
                                n_action_steps=policy.n_action_steps, max_episode_steps=max_episode_steps)

    envs = gym.vector.SyncVectorEnv([make_env] * n_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    episodes = [None] * n_episodes
    running = [-1] * n_envs
    next_episode = n_done = 0

    def assign(i):
        nonlocal next_episode
        if next_episode < n_episodes:
            running[i] = next_episode
            next_episode += 1
            return seed + running[i]
        running[i] = -1
        return None

    with torch.random.fork_rng(), closing(envs):
        torch.manual_seed(seed)
        start = time.perf_counter()
        obs, _ = envs.reset(seed=[assign(i) for i in range(n_envs)])
        timing["env"] += time.perf_counter() - start
        while n_done < n_episodes:
            t0 = time.perf_counter()
            actions = check_actions(policy.predict_action(obs), n_envs)
            t1 = time.perf_counter()
            obs, _, terminated, truncated, info = envs.step(actions)
            timing["env"] += time.perf_counter() - t1
            timing["policy"] += t1 - t0
            finished = np.logical_or(terminated, truncated)
            for i in np.flatnonzero(finished):
                if running[i] < 0:
                    continue
                episodes[running[i]] = {"max_score": float(info["max_score"][i]), "final_score": float(info["score"][i]),
                                        "success": bool(info["success"][i]), "steps": int(info["steps"][i])}
                timing["env_steps"] += int(info["steps"][i])
                n_done += 1
            if finished.any() and n_done < n_episodes:
                t = time.perf_counter()
                seeds = [assign(i) if finished[i] else None for i in range(n_envs)]
                obs, _ = envs.reset(seed=seeds, options={"reset_mask": finished})
                timing["env"] += time.perf_counter() - t
        timing["total"] = time.perf_counter() - start
    result = aggregate([e["max_score"] for e in episodes], [e["final_score"] for e in episodes],
                       [e["success"] for e in episodes])
    result["timing"] = timing
    return result


ROLLOUT_VARIANTS = [  # (name, engine, n_envs, evaluate_policy options)
    ("before, 1 env", "before", 1, {}),
    ("before, 10 envs", "before", 10, {}),
    ("sync, 1 env", "sync", 1, {}),
    ("sync, 10 envs", "sync", 10, {}),
    ("sync, 10 envs, 1 thread", "sync", 10, {"policy_threads": 1}),
    ("async, 10 envs", "async", 10, {}),
    ("async, 10 envs, overlap", "async", 10, {"overlap": True}),
]


def rollout_once(policy, engine: str, n_envs: int, args, options: dict | None = None, before_policy=None) -> dict:
    kwargs = dict(n_episodes=args.episodes, seed=args.seed, n_envs=n_envs, max_episode_steps=args.max_steps)
    with torch.no_grad():
        if engine == "before":
            return before_evaluate(before_policy or policy, **kwargs)
        return evaluate_policy(policy, "pusht", ENV_KWARGS, vector_env=engine, **(options or {}), **kwargs)


def bench_rollouts(policy, before_policy, args) -> None:
    variants = [v for v in ROLLOUT_VARIANTS if args.variants is None or v[0] in args.variants]
    runs: dict[str, list[dict]] = {name: [] for name, _, _, _ in variants}
    rollout_once(policy, "sync", 2, argparse.Namespace(**{**vars(args), "episodes": 2, "max_steps": 16}))  # warm-up
    for r in range(args.rounds):
        for name, engine, n_envs, options in variants:
            result = rollout_once(policy, engine, n_envs, args, options, before_policy)
            t = result["timing"]
            runs[name].append(t | {"score": result["mean_max_score"]})
            print(f"  round {r}: {name}: {t['total']:.1f} s, policy {t['policy']:.1f} s, env {t['env']:.1f} s, "
                  f"obs {t['obs']:.2f} s, load {os.getloadavg()[0]:.1f}", flush=True)

    def med(name, key):
        return statistics.median(run[key] for run in runs[name])

    base = "before, 1 env" if "before, 1 env" in runs else next(iter(runs))
    print(f"\nrollouts: {args.episodes} Push-T episodes x {args.max_steps} steps, flow policy 4.6M, 16 Euler steps, "
          f"median of {args.rounds} rounds")
    print(f"{'':>23} | {'seconds':>7} | {'env-steps/s':>11} | {'vs ' + base:>19} | {'policy':>6} | {'env':>6} | "
          f"{'obs':>5} | {'other':>5} | mean max score | rounds (s)")
    for name in runs:
        total, policy_s, env_s, obs_s = (med(name, k) for k in ("total", "policy", "env", "obs"))
        steps = runs[name][0]["env_steps"]
        other = max(total - policy_s - env_s - obs_s, 0.0)
        print(f"{name:>23} | {total:7.1f} | {steps / total:11.0f} | {med(base, 'total') / total:18.2f}x | "
              f"{100 * policy_s / total:5.0f}% | {100 * env_s / total:5.0f}% | {100 * obs_s / total:4.1f}% | "
              f"{100 * other / total:4.1f}% | {runs[name][0]['score']:14.3f} | "
              + ", ".join(f"{run['total']:.1f}" for run in runs[name]))


def bench_policy(policy, before_policy, args) -> None:
    """predict_action ms against batch size and intra-op threads, main's previous kernels
    (and the bf16 or int8 copy where the CPU makes it the default)."""
    batches = [1, 2, 5, 10]
    threads = torch.get_num_threads()
    auto_is_copy = policy._inference_model() is not policy._eval_model()  # bf16 or int8 weights by default
    columns = [("fp32", n) for n in sorted({threads, 1}, reverse=True)] + [("before", threads)]
    if auto_is_copy:
        columns += [("auto", n) for n in sorted({threads, 1}, reverse=True)]
    times = {(c, b): [] for c in columns for b in batches}
    rng = np.random.default_rng(0)
    default = policy.inference_precision
    try:
        for _ in range(args.rounds):
            for precision, n_threads in columns:
                runner = before_policy if precision == "before" else policy
                if precision != "before":
                    policy.inference_precision = precision
                torch.set_num_threads(n_threads)
                for batch in batches:
                    obs = {"keypoint": rng.uniform(0, 512, (batch, 2, 18)).astype(np.float32),
                           "agent_pos": rng.uniform(0, 512, (batch, 2, 2)).astype(np.float32)}
                    runner.predict_action(obs)
                    start = time.perf_counter()
                    for _ in range(args.calls):
                        runner.predict_action(obs)
                    times[((precision, n_threads), batch)].append((time.perf_counter() - start) / args.calls * 1000)
    finally:
        policy.inference_precision = default
        torch.set_num_threads(threads)
    names = [f"{p}, {n} thr" for p, n in columns]
    print(f"\npredict_action, flow policy 4.6M, 16 Euler steps, ms per call (median of {args.rounds} rounds of "
          f"{args.calls} calls); the default inference precision here: {'a bf16 or int8 copy (auto)' if auto_is_copy else 'fp32'}")
    print(f"{'batch':>5} | " + " | ".join(f"{name:>13} | {'ms/row':>6}" for name in names))
    for batch in batches:
        cells = []
        for column in columns:
            ms = statistics.median(times[(column, batch)])
            cells.append(f"{ms:10.1f} ms | {ms / batch:6.1f}")
        print(f"{batch:>5} | " + " | ".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=300, help="env steps per episode")
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--calls", type=int, default=20, help="predict_action calls per round (--only policy)")
    parser.add_argument("--ckpt", default=None, help="a trained checkpoint instead of the untrained policy")
    parser.add_argument("--only", choices=["rollout", "policy"], default=None)
    parser.add_argument("--variants", nargs="+", default=None, help="a subset of the rollout variants, by name")
    args = parser.parse_args()
    policy = build_policy(args.ckpt)
    before_policy = use_before_convs(build_policy(args.ckpt))  # the same weights, main's previous kernels
    before_policy.inference_precision = "fp32"  # fp32 weights through those kernels, on any CPU
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} cores, "
          f"{sum(p.numel() for p in policy.model.parameters()):,} parameters, "
          f"inference_precision={policy.inference_precision}, load {os.getloadavg()[0]:.1f}", flush=True)
    if args.only in (None, "policy"):
        bench_policy(policy, before_policy, args)
    if args.only in (None, "rollout"):
        bench_rollouts(policy, before_policy, args)


if __name__ == "__main__":
    main()
