"""Record scripted-expert demonstrations in the robomimic hdf5 layout.

    python -m affordflow.envs.demos --env lift --episodes 100 --out data/lift.hdf5 --seed 0

Bad input (an env without an expert, --episodes < 1, an --out that exists or is not .hdf5)
is one line and exit code 2, and nothing is written.

Episode i is seeded `seed + i` (env reset and expert noise), so a demo replays exactly:
`env.reset(seed=demo.attrs["seed"])` and then its actions. Only successful episodes are
written; the expert's success rate over the attempted seeds is printed.

Layout (as robomimic's datasets, low-dim keys only):
    data                     attrs: env_args (json: env name, kwargs, expert), total
    data/demo_<i>/obs/<key>  (T, D) float32, the observation before action t
    data/demo_<i>/actions    (T, Da) float32
    data/demo_<i>/rewards, dones  (T,)
    data/demo_<i>            attrs: num_samples, seed, score
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from affordflow.envs.experts import EXPERTS
from affordflow.errors import ArgumentParser, UserError, run_cli
from affordflow.registry import ENVS


def make_expert(env_name: str, env, rng: np.random.Generator):
    if env_name not in EXPERTS:
        raise KeyError(f"no scripted expert for env {env_name!r}; experts exist for: {', '.join(sorted(EXPERTS))}")
    module, cls = EXPERTS[env_name][0].split(":")
    return getattr(importlib.import_module(module), cls)(env, rng)


def record_episode(env_name: str, env, seed: int, max_steps: int | None = None) -> dict[str, Any]:
    """One expert episode from `env.reset(seed=seed)`; returns its arrays and outcome."""
    _, default_max, settle_steps = EXPERTS[env_name]
    max_steps = max_steps or default_max
    expert = make_expert(env_name, env, np.random.default_rng(seed))
    obs, info = env.reset(seed=seed)
    expert.reset()
    frames: dict[str, list] = {k: [] for k in obs}
    actions, rewards, dones = [], [], []
    success_step = None
    for step in range(max_steps):
        action = np.asarray(expert.act(obs), dtype=np.float32)
        for key, value in obs.items():
            frames[key].append(value)
        obs, reward, terminated, _, info = env.step(action)
        actions.append(action)
        rewards.append(reward)
        dones.append(bool(info["success"]))
        if info["success"] and success_step is None:
            success_step = step
        if success_step is not None and (terminated or step - success_step >= settle_steps):
            break
    return {
        "obs": {k: np.stack(v).astype(np.float32) for k, v in frames.items()},
        "actions": np.stack(actions),
        "rewards": np.asarray(rewards, dtype=np.float32),
        "dones": np.asarray(dones, dtype=np.int64),
        "success": success_step is not None,
        "score": float(info["score"]),
        "seed": seed,
    }


def write_robomimic_hdf5(path: str | Path, episodes: list[dict[str, Any]], env_args: dict[str, Any]) -> None:
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps(env_args)
        data.attrs["total"] = int(sum(len(e["actions"]) for e in episodes))
        for i, episode in enumerate(episodes):
            demo = data.create_group(f"demo_{i}")
            demo.attrs["num_samples"] = len(episode["actions"])
            demo.attrs["seed"] = episode["seed"]
            demo.attrs["score"] = episode["score"]
            for key, values in episode["obs"].items():
                demo.create_dataset(f"obs/{key}", data=values)
            demo.create_dataset("actions", data=episode["actions"])
            demo.create_dataset("rewards", data=episode["rewards"])
            demo.create_dataset("dones", data=episode["dones"])


def main(argv: list[str] | None = None) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    parser = ArgumentParser(prog="python -m affordflow.envs.demos", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", required=True, choices=sorted(EXPERTS))
    parser.add_argument("--episodes", type=int, required=True, help="episodes to attempt (seeds seed..seed+N-1)")
    parser.add_argument("--out", required=True, help="output .hdf5 file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None, help="step limit per episode (default: per env)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    out = Path(args.out)
    if out.suffix not in (".hdf5", ".h5"):
        raise UserError(f"--out {out} must be an .hdf5 file (the robomimic layout)")
    if out.exists() and not args.overwrite:
        raise UserError(f"--out {out} exists; pass --overwrite to replace it or choose another path")

    env = ENVS.get(args.env)()
    kept, scores = [], []
    with Progress(
        TextColumn(f"[bold]{args.env} expert"), BarColumn(), MofNCompleteColumn(),
        TextColumn("success {task.fields[rate]}"), TimeRemainingColumn(),
    ) as progress:
        task = progress.add_task("episodes", total=args.episodes, rate="-")
        for i in range(args.episodes):
            episode = record_episode(args.env, env, args.seed + i, args.max_steps)
            scores.append(episode["score"])
            if episode["success"]:
                kept.append(episode)
            progress.update(task, advance=1, rate=f"{len(kept)}/{i + 1}")
    env.close()
    env_args = {"env_name": args.env, "type": "affordflow", "env_kwargs": {}, "expert": EXPERTS[args.env][0]}
    write_robomimic_hdf5(args.out, kept, env_args)
    seeds = f"seeds {args.seed}..{args.seed + args.episodes - 1}"
    print(
        f"{args.env} expert: success {len(kept)}/{args.episodes} = {len(kept) / args.episodes:.1%} ({seeds}), "
        f"mean score {np.mean(scores):.3f}; wrote {len(kept)} demos "
        f"({sum(len(e['actions']) for e in kept)} steps) to {args.out}"
    )


def entry(argv: list[str] | None = None) -> int:
    """The command line: a user error is one line on stderr and exit code 2."""
    return run_cli(main, argv, prog="affordflow.envs.demos")


if __name__ == "__main__":
    sys.exit(entry())
