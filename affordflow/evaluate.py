"""Evaluate a trained policy checkpoint in closed loop and print a table.

    python -m affordflow.evaluate --ckpt runs/x/checkpoints/last.ckpt --env pusht --episodes 50
    python -m affordflow.evaluate --ckpt ddpm.ckpt --env pusht --init_range a --episodes 500 \\
        --replications 10 --sampler ddim --num_inference_steps 16 --json results/ddim_a.json

Runs the same evaluation as `affordflow.callbacks.rollout.RolloutCallback` (same test
seeds by default), so the numbers are comparable with the ones logged in training.

The paper's protocol: `--episodes N` initial conditions (env seeds `seed .. seed + N - 1`;
`--init_range a|b` draws them from the paper's Push-T ranges) are each run in
`--replications K` replications that differ only in the policy's sampling noise.
Each episode draws its policy noise from its own generator, seeded from the episode's
seed and the replication's `noise_seed(seed, r)` (affordflow/envs/closed_loop.py), so a
result does not depend on `--n_envs` or `--vector_env`; replication 0 draws exactly as
the rollout callback does (so it reproduces the number logged in training). The table gives each replication's means over the N episodes and the
mean and standard deviation (ddof 1) over the K replications.

Sampling can differ from training: `--sampler ddim` runs a DDPM-trained model with the
DDIM schedule (the paper's DDIM rows; the trained noise schedule is carried over),
`--solver` picks another solver of the same method, `--num_inference_steps` sets the step
count (an adaptive solver such as dopri5 picks its own steps, so a step count needs
`--solver` with a fixed-step one), `--timestep_spacing` picks DDPM/DDIM's timesteps
(trailing, the default, or diffusers' leading), `--sampler_kwargs` sets any other
sampling option. `--vector_env async` steps the envs in worker processes (and
`--overlap` pipelines two halves of them with the policy). Bad input is one line and
exit code 2.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from affordflow.errors import UserError, run_cli
from affordflow.registry import ENVS, SAMPLERS

#: samplers that sample the same trained model: DDPM and DDIM share the epsilon model
TRAINED_ALIKE = {"ddpm": ("ddpm", "ddim"), "ddim": ("ddpm", "ddim")}
#: options fixed by training, per sampler: changing them at evaluation breaks the model
TRAINED_OPTIONS = {
    "ddpm": ("num_train_timesteps", "beta_schedule", "prediction_type"),
    "ddim": ("num_train_timesteps", "beta_schedule", "prediction_type"),
    "score": ("beta_min", "beta_max"),
}
METRICS = ("mean_max_score", "mean_final_score", "success_rate")


def noise_seed(seed: int, replication: int) -> int:
    """The engine's `noise_seed` of replication `replication`: 0 uses `seed`, as the rollout
    callback does, so replication 0 reproduces the number logged in training."""
    return seed if replication == 0 else seed + 1_000_003 * replication


def _sampler_options(name: str) -> list[str]:
    params = inspect.signature(SAMPLERS.get(name).__init__).parameters
    return [p for p in params if p != "self"]


def _trained_options(policy) -> dict[str, Any]:
    """The options the checkpoint's sampler was built with, read from the instance where
    defaults would otherwise be lost (diffusers' scheduler config)."""
    options = dict(policy.hparams.get("sampler_kwargs") or {})
    sampler = policy.sampler
    scheduler = getattr(sampler, "scheduler", None)
    if scheduler is not None:
        for key in ("num_train_timesteps", "beta_schedule", "prediction_type", "clip_sample", "timestep_spacing"):
            options[key] = scheduler.config[key]
    options["num_inference_steps"] = sampler.num_inference_steps
    if hasattr(sampler, "solver"):
        options["solver"] = sampler.solver
    return options


def configure_sampler(
    policy,
    sampler: str | None = None,
    sampler_kwargs: dict[str, Any] | None = None,
    num_inference_steps: int | None = None,
    solver: str | None = None,
) -> list[str]:
    """Replace `policy.sampler` as asked (nothing given: keep it); returns notes to print.

    Raises UserError for a sampler that cannot sample this model, a trained option changed,
    a step count that is not a positive integer, or a step count for an adaptive solver.
    """
    trained = policy.hparams.get("sampler") or "flow"
    sampler_kwargs = dict(sampler_kwargs or {})
    if sampler is None and not sampler_kwargs and num_inference_steps is None and solver is None:
        return []
    name = sampler or trained
    SAMPLERS.get(name)  # an unknown name: the valid ones
    if name not in TRAINED_ALIKE.get(trained, (trained,)):
        alike = TRAINED_ALIKE.get(trained, (trained,))
        raise UserError(
            f"--sampler {name}: this checkpoint is a {trained} model, which {name} cannot sample (they learn "
            f"different targets); choose one of {list(alike)}"
        )
    options = _trained_options(policy)
    for key in TRAINED_OPTIONS.get(trained, ()):
        if key in sampler_kwargs and key in options and sampler_kwargs[key] != options[key]:
            raise UserError(
                f"--sampler_kwargs {key}={sampler_kwargs[key]!r}: the model was trained with {key}={options[key]!r}, "
                "which sampling cannot change"
            )
    accepted = _sampler_options(name)
    unknown = sorted(set(sampler_kwargs) - set(accepted))
    if unknown:
        raise UserError(f"the {name} sampler has no option(s) {unknown}; its options are {accepted}")
    if solver is not None:
        if "solver" not in accepted:
            raise UserError(f"--solver: the {name} sampler has no solver option")
        sampler_kwargs["solver"] = solver
    if num_inference_steps is not None:
        if "num_inference_steps" not in accepted:
            raise UserError(f"--num_inference_steps {num_inference_steps}: {name} predicts in one network call, "
                            "so a step count does not apply")
        sampler_kwargs["num_inference_steps"] = num_inference_steps
    kwargs = {key: value for key, value in options.items() if key in accepted} | sampler_kwargs
    try:
        new = SAMPLERS.build(name, kwargs)
    except (ValueError, TypeError) as error:
        raise UserError(f"sampler {name} with {kwargs}: {' '.join(str(error).split())}") from error
    notes = []
    if num_inference_steps is not None:
        refused = None
        try:
            new.steps(num_inference_steps, name)  # the sampler's own check: adaptive solvers refuse
        except ValueError as error:
            refused = " ".join(str(error).split())
        if refused is not None:  # raised outside the except: run_cli reports this message, not the inner one
            module = sys.modules[type(new).__module__]
            fixed = [s for s in getattr(module, "SOLVERS", ()) if s != getattr(new, "solver", None)]
            raise UserError(f"--num_inference_steps {num_inference_steps}: {refused}; add --solver with one of "
                            f"{fixed} to sample with a fixed-step solver at that count")
    old_solver = getattr(policy.sampler, "solver", None)
    if getattr(policy.sampler, "adaptive", False) and not new.adaptive:
        notes.append(f"{name}: the checkpoint's adaptive {old_solver} solver is replaced by the fixed-step "
                     f"{new.solver} solver at {new.num_inference_steps} steps, as asked")
    if name != trained:
        notes.append(f"sampling the {trained}-trained model with the {name} sampler ({kwargs})")
    policy.sampler = new.to(policy.device)
    return notes


def summarize(replications: list[dict[str, Any]]) -> dict[str, float]:
    """Mean, standard deviation (ddof 1; 0 for one replication), min and max over the
    replications of each metric's per-replication mean."""
    out: dict[str, float] = {}
    rates = sorted((k for k in replications[0] if k[:1] == "p" and k[1:].isdigit()), key=lambda k: int(k[1:]))
    for key in rates:  # kitchen: p1..p4, the fraction of episodes with at least k tasks done
        out[key] = float(np.mean([r[key] for r in replications]))
    for key in METRICS:
        values = np.array([r[key] for r in replications], dtype=np.float64)
        out[key] = float(values.mean())
        out["std_" + key.removeprefix("mean_")] = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        out["max_" + key.removeprefix("mean_")] = float(values.max())
    return out


def parse_init_range(text: str | None):
    if text is None:
        return None
    if text.lstrip().startswith("{"):
        try:
            return json.loads(text)
        except json.JSONDecodeError as error:
            raise UserError(f"--init_range {text!r} is not valid JSON ({error}); e.g. "
                            '\'{"block": [200, 300]}\' or a name: a, b') from None
    return text


def build_parser() -> argparse.ArgumentParser:
    from affordflow.errors import ArgumentParser  # a bad command line is one line, exit 2
    from affordflow.envs.closed_loop import VECTOR_ENVS
    from affordflow.policies.policy import INFERENCE_COMPILE_MODES, INFERENCE_PRECISIONS

    parser = ArgumentParser(prog="python -m affordflow.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", required=True, type=Path, help="policy checkpoint (.ckpt)")
    parser.add_argument("--env", required=True, help=f"env name in affordflow's ENVS registry ({', '.join(ENVS.names())})")
    parser.add_argument("--env_kwargs", default="{}", help='env options as JSON, e.g. \'{"obs_type": "image"}\' (default: {})')
    parser.add_argument("--init_range", default=None,
                        help='pusht initial-state range: a | b (the paper\'s) or JSON {"agent": [lo, hi], "block": '
                             '[lo, hi], "angle": [lo, hi]} (default: gym-pusht\'s own draw)')
    parser.add_argument("--episodes", type=int, default=50, help="initial conditions (episodes) (default: 50)")
    parser.add_argument("--replications", type=int, default=1,
                        help="runs of the same initial conditions with other sampling noise (default: 1)")
    parser.add_argument("--seed", type=int, default=100000, help="seed of the first episode (default: 100000)")
    parser.add_argument("--n_envs", type=int, default=1, help="envs stepped side by side (default: 1)")
    parser.add_argument("--vector_env", choices=VECTOR_ENVS, default="sync",
                        help="sync: envs stepped in this process; async: one worker process per env (default: sync)")
    parser.add_argument("--overlap", action="store_true",
                        help="async only: step one half of the envs while the policy computes the other")
    parser.add_argument("--max_episode_steps", type=int, default=300, help="default: 300")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads while the policy runs (default: torch's own; with --overlap, the cores "
                             "the stepping workers leave)")
    parser.add_argument("--sampler", default=None, help="sample with this sampler (ddim for a DDPM model) (default: the policy's)")
    parser.add_argument("--solver", default=None, help="solver of the sampler, e.g. euler, rk4 (default: the policy's)")
    parser.add_argument("--num_inference_steps", type=int, default=None,
                        help="sampler steps per action chunk (default: the policy's own)")
    parser.add_argument("--timestep_spacing", default=None, choices=["trailing", "leading", "linspace"],
                        help="DDPM/DDIM: which trained timesteps a few-step run visits (default: the policy's)")
    parser.add_argument("--sampler_kwargs", default="{}", help="other sampling options as JSON (default: {})")
    parser.add_argument("--json", type=Path, default=None, help="write the results here (must not exist)")
    parser.add_argument("--videos", type=int, default=0, help="record this many first episodes (default: 0)")
    parser.add_argument("--video_dir", type=Path, default=Path("eval_videos"), help="default: ./eval_videos")
    parser.add_argument("--inference_precision", choices=INFERENCE_PRECISIONS, default=None,
                        help="weights the policy samples with on CPU (default: the checkpoint's; docs/performance.md)")
    parser.add_argument("--inference_compile", choices=INFERENCE_COMPILE_MODES, default=None,
                        help="torch.compile mode for sampling; reduce-overhead replays CUDA graphs on a GPU "
                             "(default: the checkpoint's, normally off; docs/performance.md)")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    return parser


def _json_object(text: str, flag: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise UserError(f"{flag} {text!r} is not valid JSON ({error}); pass an object such as '{{}}'") from None
    if not isinstance(value, dict):
        raise UserError(f"{flag} must be a JSON object, got {text!r}")
    return value


def check_args(args: argparse.Namespace) -> dict:
    """Every check that needs no checkpoint, so bad input fails at once; returns env_kwargs."""
    from affordflow.policies.policy import check_inference_options

    ENVS.get(args.env)
    env_kwargs = _json_object(args.env_kwargs, "--env_kwargs")
    for flag, value in (("--episodes", args.episodes), ("--replications", args.replications),
                        ("--n_envs", args.n_envs), ("--max_episode_steps", args.max_episode_steps)):
        if value < 1:
            raise UserError(f"{flag} must be >= 1, got {value}")
    if args.overlap and args.vector_env != "async":
        raise UserError("--overlap pipelines async workers; add --vector_env async")
    # the pair given on the command line (the checkpoint's own values are checked once it is loaded)
    check_inference_options(args.inference_precision or "auto", args.inference_compile or "off")
    if args.videos < 0:
        raise UserError(f"--videos must be >= 0, got {args.videos}")
    if args.threads is not None and args.threads < 1:
        raise UserError(f"--threads must be >= 1 (torch threads for the policy), got {args.threads}")
    if args.num_inference_steps is not None and args.num_inference_steps < 1:
        raise UserError(f"--num_inference_steps must be a positive integer (network evaluations per chunk), "
                        f"got {args.num_inference_steps}")
    init_range = parse_init_range(args.init_range)
    if init_range is not None:
        if args.env != "pusht":
            raise UserError(f"--init_range is a pusht option; env {args.env} has no initial-state ranges")
        if "init_range" in env_kwargs:
            raise UserError("give the initial-state range once: --init_range or --env_kwargs init_range, not both")
        from affordflow.envs.pusht import resolve_init_range

        try:
            resolve_init_range(init_range)
        except ValueError as error:
            raise UserError(f"--init_range: {error}") from error
        env_kwargs["init_range"] = init_range
    if args.json is not None:
        if args.json.exists():
            raise UserError(f"--json {args.json} exists; remove it or choose another path (results are never "
                            "overwritten)")
        if args.json.parent.exists() and not args.json.parent.is_dir():
            raise UserError(f"--json {args.json}: {args.json.parent} is not a directory")
    return env_kwargs


def run_replications(policy, env: str, env_kwargs: dict, episodes: int, replications: int, seed: int,
                     n_envs: int, max_episode_steps: int, n_videos: int = 0, on_episode_end=None,
                     vector_env: str = "sync", overlap: bool = False,
                     policy_threads: int | None = None) -> dict[str, Any]:
    """The protocol: `episodes` initial conditions x `replications` noise seeds; returns the
    summary (summarize), "replications" (each one's metrics and episodes) and "videos".
    `policy_threads`: torch's threads while the policy runs (evaluate_policy's option)."""
    from affordflow.envs.closed_loop import evaluate_policy

    runs, videos = [], []
    for replication in range(replications):
        seed_r = noise_seed(seed, replication)
        with torch.no_grad():  # each episode's noise: its own generator, from (seed_r, its seed)
            result = evaluate_policy(
                policy, env, env_kwargs, n_episodes=episodes, seed=seed, n_envs=n_envs,
                max_episode_steps=max_episode_steps, n_videos=n_videos if replication == 0 else 0,
                on_episode_end=on_episode_end, noise_seed=seed_r, vector_env=vector_env, overlap=overlap,
                policy_threads=policy_threads,
            )
        if replication == 0:
            videos = result["videos"]
        rates = {}
        if env == "kitchen":
            from affordflow.envs.kitchen import completion_rates, kitchen_n_success

            n_success = kitchen_n_success(env_kwargs)
            rates = completion_rates([e["max_score"] for e in result["episodes"]], n_success)
        runs.append({"replication": replication, "noise_seed": seed_r,
                     **{key: float(result[key]) for key in METRICS}, **rates,
                     "episodes": [dict(e, replication=replication) for e in result["episodes"]]})
    return {**summarize(runs), "n_episodes": episodes, "n_replications": replications,
            "replications": runs, "videos": videos}


def main(argv: list[str] | None = None) -> dict:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from affordflow.callbacks.video import write_mp4
    from affordflow.checkpoints import read_checkpoint
    from affordflow.policies import Policy

    args = build_parser().parse_args(argv)
    env_kwargs = check_args(args)
    sampler_kwargs = _json_object(args.sampler_kwargs, "--sampler_kwargs")
    if args.timestep_spacing is not None:
        sampler_kwargs["timestep_spacing"] = args.timestep_spacing
    if args.sampler is not None:
        SAMPLERS.get(args.sampler)
    read_checkpoint(args.ckpt, expect=Policy)
    policy = Policy.load_from_checkpoint(str(args.ckpt), map_location=args.device)
    policy.eval()
    policy.set_inference_options(args.inference_precision, args.inference_compile)  # a ValueError: one line (run_cli)
    console = Console()
    for note in configure_sampler(policy, args.sampler, sampler_kwargs, args.num_inference_steps, args.solver):
        console.print(note)

    start = time.perf_counter()
    total = args.episodes * args.replications
    with Progress(
        TextColumn(f"[bold]{args.env}[/bold] rollouts"), BarColumn(), MofNCompleteColumn(),
        TextColumn("mean max score {task.fields[score]:.3f}"), TimeElapsedColumn(), console=console,
    ) as progress:
        task = progress.add_task("rollouts", total=total, score=0.0)
        max_scores: list[float] = []

        def on_episode_end(n_done: int, n_total: int, episode: dict) -> None:
            max_scores.append(episode["max_score"])
            progress.update(task, completed=len(max_scores), score=sum(max_scores) / len(max_scores))

        result = run_replications(
            policy, args.env, env_kwargs, args.episodes, args.replications, args.seed, args.n_envs,
            args.max_episode_steps, n_videos=args.videos, on_episode_end=on_episode_end,
            vector_env=args.vector_env, overlap=args.overlap, policy_threads=args.threads,
        )
    seconds = time.perf_counter() - start

    where = f"{args.episodes} episodes, seeds {args.seed}+" + (f", range {args.init_range}" if args.init_range else "")
    if args.replications == 1:
        table = Table(title=f"{args.ckpt.name} on {args.env} ({where})")
        for column in ("episode", "seed", "max score", "final score", "success", "steps"):
            table.add_column(column, justify="right")
        for e in result["replications"][0]["episodes"]:
            table.add_row(str(e["episode"]), str(e["seed"]), f"{e['max_score']:.3f}", f"{e['final_score']:.3f}",
                          "yes" if e["success"] else "no", str(e["steps"]))
        table.add_section()
        table.add_row("mean", "", f"{result['mean_max_score']:.3f}", f"{result['mean_final_score']:.3f}",
                      f"{result['success_rate']:.2f}", "")
    else:
        table = Table(title=f"{args.ckpt.name} on {args.env} ({where}; {args.replications} replications)")
        for column in ("replication", "noise seed", "mean max score", "mean final score", "success rate"):
            table.add_column(column, justify="right")
        for r in result["replications"]:
            table.add_row(str(r["replication"]), str(r["noise_seed"]),
                          f"{r['mean_max_score']:.3f}", f"{r['mean_final_score']:.3f}", f"{r['success_rate']:.3f}")
        table.add_section()
        table.add_row("mean", "", f"{result['mean_max_score']:.3f}", f"{result['mean_final_score']:.3f}",
                      f"{result['success_rate']:.3f}")
        table.add_row("std", "", f"{result['std_max_score']:.3f}", f"{result['std_final_score']:.3f}",
                      f"{result['std_success_rate']:.3f}")
        table.add_row("max", "", f"{result['max_max_score']:.3f}", f"{result['max_final_score']:.3f}",
                      f"{result['max_success_rate']:.3f}")
    console.print(table)
    rates = [key for key in result if key[:1] == "p" and key[1:].isdigit()]
    if rates:
        console.print("episodes with at least k tasks done: " + ", ".join(f"{k} {result[k]:.3f}" for k in rates))
    for index, frames in enumerate(result["videos"]):
        path = write_mp4(args.video_dir / f"ep={index}.mp4", frames)
        console.print(f"video: {path}")
    console.print(f"{seconds:.1f} s")
    summary = {key: value for key, value in result.items() if key != "videos"}
    summary["episodes"] = [e for r in result["replications"] for e in r["episodes"]]
    if args.json is not None:
        sampler = policy.sampler
        record = {
            "command": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "env_kwargs": env_kwargs,
            "sampler": {"trained": policy.hparams.get("sampler") or "flow", "used": type(sampler).__name__,
                        "num_inference_steps": getattr(sampler, "num_inference_steps", None),
                        "solver": getattr(sampler, "solver", None),
                        "timestep_spacing": sampler.scheduler.config.timestep_spacing
                        if hasattr(sampler, "scheduler") else None},
            "seconds": seconds,
            **{k: v for k, v in summary.items() if k != "episodes"},
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "x") as f:  # "x": never replaces a file that appeared meanwhile
            json.dump(record, f, indent=1)
        console.print(f"results: {args.json}")
    return summary


def entry(argv: list[str] | None = None) -> int:
    """`python -m affordflow.evaluate`: user errors as one line, exit code 2."""
    return run_cli(main, argv, prog="affordflow.evaluate")


if __name__ == "__main__":
    sys.exit(entry())
