"""The paper's Table 4 column for Push-T (keypoints) at CPU scale, and its steps study.

    python benchmarks/pusht_table.py                       # CPU defaults (see below)
    python benchmarks/pusht_table.py --paper --device cuda # the paper's sizes, for a GPU
    python benchmarks/pusht_table.py --max_steps 1000 --episodes 20 --replications 2   # reduced

Table: flow, DDPM, DDIM (the DDPM model sampled with the DDIM schedule) and score-based
(VP-SDE) policies, trained alike -- configs/pusht/lowdim.yaml with each sampler's delta
and configs/pusht/lowdim_cpu.yaml (or the paper's network and length with --paper), the
same network, optimizer steps and seed -- each evaluated with 16 sampler steps (score: a
fixed-step solver, --score_solver) on the paper's initial-state ranges a and b
(affordflow/envs/pusht.py) over N initial conditions x K replications of the sampling
noise (affordflow.evaluate's protocol). A cell is "max / avg": max = the best of the K
replications' mean max scores, avg = their mean (std beside it). The paper's "max" is the
best over training checkpoints; here it is over replications of the last checkpoint.

Steps study: mean max score (range --steps_range, N episodes, one replication) and
milliseconds per action chunk (batch 1, median of --timing_repeats calls after a warm-up)
of flow (Euler) and DDIM with trailing and leading timestep spacing at 1/2/4/8/16 steps,
as a markdown table and a PNG.

Everything is cached under --out/cache, keyed by what determines it: a trained model
(resumed from its last checkpoint when the run was cut short) and each evaluation (one
JSON per range x variant x N x K). A rerun, or a run with other evaluation sizes, reuses
what is already there. Outputs: --out/table.md, steps.md, steps.png, results.json.

CPU defaults (3000 steps of batch 128 on the 4.6M-parameter U-Net for each of 3 trained
models, N = 50, K = 3) finish within 2 hours on 2 cores (measured: 1 h 36 min,
docs/results.md); --paper sets the paper's sizes (256/512/1024 U-Net, 3000 epochs of batch 256 as configs/pusht/lowdim.yaml,
N = 500, K = 10).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's affordflow, not another installed copy
CONFIGS = REPO / "configs" / "pusht"
#: trained models: the sampler delta applied over configs/pusht/lowdim.yaml
TRAINED = {"flow": None, "ddpm": "ddpm.yaml", "score": "score.yaml"}
#: table rows: name -> (trained model, sampling override for evaluate.configure_sampler)
ROWS = {
    "flow": ("flow", {"sampler": "flow", "solver": "euler"}),
    "DDPM": ("ddpm", {"sampler": "ddpm"}),
    "DDIM": ("ddpm", {"sampler": "ddim"}),
    "score": ("score", {"sampler": "score"}),
}
#: steps-study series: name -> (trained model, override)
SERIES = {
    "flow (Euler)": ("flow", {"sampler": "flow", "solver": "euler"}),
    "DDIM trailing": ("ddpm", {"sampler": "ddim", "sampler_kwargs": {"timestep_spacing": "trailing"}}),
    "DDIM leading": ("ddpm", {"sampler": "ddim", "sampler_kwargs": {"timestep_spacing": "leading"}}),
}
STEP_COUNTS = (1, 2, 4, 8, 16)
RANGES = ("a", "b")


def _key(payload: dict[str, Any]) -> str:
    return hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:10]


def _log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


# ------------------------------------------------------------------------------ training
def train_spec(method: str, args: argparse.Namespace) -> dict[str, Any]:
    spec = {"method": method, "seed": args.seed, "paper": args.paper, "max_steps": args.max_steps,
            "batch_size": args.batch_size, "zarr": str(args.zarr)}
    return spec


def train(method: str, args: argparse.Namespace) -> Path:
    """Train (or reuse, or resume) one model; returns its last checkpoint."""
    spec = train_spec(method, args)
    name = f"{method}_{_key(spec)}"
    folder = args.out / "cache" / "models" / name
    done = folder / "done.json"
    if done.exists():
        return Path(json.loads(done.read_text())["ckpt"])
    folder.mkdir(parents=True, exist_ok=True)
    configs = [CONFIGS / "lowdim.yaml"] + ([CONFIGS / TRAINED[method]] if TRAINED[method] else [])
    if not args.paper:
        configs.append(CONFIGS / "lowdim_cpu.yaml")
    trainer: dict[str, Any] = {
        "default_root_dir": str(folder),
        "logger": [{"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(folder.parent), "name": name}}],
        "callbacks": [],  # no rollouts during training: the table evaluates the last checkpoint
        "enable_model_summary": False,
        "num_sanity_val_steps": 0,
    }
    if args.max_steps is not None:
        trainer.update({"max_steps": args.max_steps, "max_epochs": -1})
    data: dict[str, Any] = {"zarr_path": str(args.zarr)}
    if not args.paper:
        data["num_workers"] = 0
    if args.batch_size is not None:
        data["batch_size"] = args.batch_size
    delta = {"seed_everything": args.seed, "trainer": trainer, "data": {"init_args": data}}
    delta_path = folder / f"{name}.yaml"  # the run is named after the last config file
    delta_path.write_text(json.dumps(delta, indent=1))
    command = [sys.executable, "-m", "affordflow.fit"]
    for config in configs + [delta_path]:
        command += ["--config", str(config)]
    previous = sorted(folder.glob("version_*/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime)
    if previous:
        command += ["--ckpt_path", str(previous[-1])]  # a cut-short run resumes exactly
    _log(f"training {method}: {' '.join(command)} (log: {folder / 'fit.log'})")
    start = time.perf_counter()
    env = dict(os.environ, WANDB_MODE="disabled", AFFORDFLOW_PUSHT_ZARR=str(args.zarr),
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    with open(folder / "fit.log", "a") as log:
        code = subprocess.call(command, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO)
    if code != 0:
        raise SystemExit(f"training {method} failed (exit {code}); see {folder / 'fit.log'}")
    ckpts = sorted(folder.glob("version_*/checkpoints/last.ckpt"), key=lambda p: p.stat().st_mtime)
    seconds = time.perf_counter() - start
    done.write_text(json.dumps({"ckpt": str(ckpts[-1]), "spec": spec, "command": command,
                                "train_seconds_last_session": seconds}, indent=1))
    _log(f"trained {method} in {seconds / 60:.1f} min -> {ckpts[-1]}")
    return ckpts[-1]


# ---------------------------------------------------------------------------- evaluation
def _load(ckpt: Path, override: dict[str, Any], steps: int, args: argparse.Namespace):
    import torch

    from affordflow.evaluate import configure_sampler
    from affordflow.policies import Policy

    policy = Policy.load_from_checkpoint(str(ckpt), map_location=args.device).eval()
    override = dict(override)
    if override["sampler"] == "score":
        override["solver"] = args.score_solver
    notes = configure_sampler(policy, override["sampler"], override.get("sampler_kwargs"), steps, override.get("solver"))
    torch.set_num_threads(args.threads)
    return policy, notes


def evaluate(model: str, ckpt: Path, override: dict[str, Any], steps: int, init_range: str, episodes: int,
             replications: int, args: argparse.Namespace) -> dict[str, Any]:
    """Closed-loop scores of one variant (cached)."""
    from affordflow.evaluate import run_replications

    spec = {"ckpt": str(ckpt), "override": override, "steps": steps, "range": init_range, "episodes": episodes,
            "replications": replications, "seed": args.eval_seed, "score_solver": args.score_solver,
            "max_episode_steps": args.max_episode_steps}
    path = args.out / "cache" / "evals" / f"{model}_{_key(spec)}.json"
    if path.exists():
        return json.loads(path.read_text())
    policy, notes = _load(ckpt, override, steps, args)
    start = time.perf_counter()
    result = run_replications(policy, "pusht", {"init_range": init_range}, episodes, replications, args.eval_seed,
                              min(episodes, args.n_envs), args.max_episode_steps)
    result.pop("videos")
    for run in result["replications"]:
        run.pop("episodes")
    record = {"spec": spec, "notes": notes, "seconds": time.perf_counter() - start, **result}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1))
    _log(f"{model} {override} steps={steps} range {init_range}: mean max score {record['mean_max_score']:.3f} "
         f"(max {record['max_max_score']:.3f}, std {record['std_max_score']:.3f}) in {record['seconds']:.0f} s")
    return record


def time_chunk(model: str, ckpt: Path, override: dict[str, Any], steps: int, args: argparse.Namespace) -> float:
    """Median milliseconds per action chunk at batch 1 (cached)."""
    import torch

    spec = {"ckpt": str(ckpt), "override": override, "steps": steps, "repeats": args.timing_repeats,
            "threads": args.threads, "device": args.device}
    path = args.out / "cache" / "timing" / f"{model}_{_key(spec)}.json"
    if path.exists():
        return json.loads(path.read_text())["ms"]
    policy, _ = _load(ckpt, override, steps, args)
    obs = {"keypoint": torch.rand(1, 2, 18) * 512, "agent_pos": torch.rand(1, 2, 2) * 512}
    times = []
    with torch.no_grad():
        for i in range(args.timing_repeats + 2):
            start = time.perf_counter()
            policy.predict_action(obs)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            if i >= 2:  # two warm-up calls
                times.append((time.perf_counter() - start) * 1e3)
    ms = statistics.median(times)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"spec": spec, "ms": ms, "all_ms": times}, indent=1))
    return ms


# ------------------------------------------------------------------------------- reports
def table_markdown(cells: dict[str, dict[str, dict]], ms: dict[str, float], args: argparse.Namespace) -> str:
    lines = [
        f"Push-T keypoints, {args.table_steps} sampler steps; max / avg of the mean max score over "
        f"{args.episodes} initial conditions x {args.replications} replications (std over replications in brackets); "
        f"ms per chunk at batch 1.",
        "",
        "| method | range a | range b | ms / chunk |",
        "|---|---|---|---|",
    ]
    for row in ROWS:
        out = [row]
        for init_range in RANGES:
            r = cells[row][init_range]
            out.append(f"{r['max_max_score']:.3f} / {r['mean_max_score']:.3f} ({r['std_max_score']:.3f})")
        out.append(f"{ms[row]:.1f}")
        lines.append("| " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"


def steps_markdown(study: dict[str, dict[int, dict]], args: argparse.Namespace) -> str:
    header = "| series | " + " | ".join(f"{s} steps" for s in STEP_COUNTS) + " |"
    lines = [
        f"Mean max score on range {args.steps_range} ({args.steps_episodes} initial conditions, one replication) "
        "and ms per action chunk (batch 1).",
        "",
        header,
        "|---|" + "---|" * len(STEP_COUNTS),
    ]
    for series, by_steps in study.items():
        lines.append(f"| {series} score | " + " | ".join(f"{by_steps[s]['score']:.3f}" for s in STEP_COUNTS) + " |")
        lines.append(f"| {series} ms | " + " | ".join(f"{by_steps[s]['ms']:.1f}" for s in STEP_COUNTS) + " |")
    return "\n".join(lines) + "\n"


def steps_plot(study: dict[str, dict[int, dict]], path: Path, args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for series, by_steps in study.items():
        left.plot(STEP_COUNTS, [by_steps[s]["score"] for s in STEP_COUNTS], marker="o", label=series)
        right.plot(STEP_COUNTS, [by_steps[s]["ms"] for s in STEP_COUNTS], marker="o", label=series)
    for axis, label in ((left, f"mean max score (range {args.steps_range}, N={args.steps_episodes})"),
                        (right, "ms per action chunk (batch 1)")):
        axis.set_xscale("log", base=2)
        axis.set_xticks(STEP_COUNTS, [str(s) for s in STEP_COUNTS])
        axis.set_xlabel("sampler steps")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    left.legend()
    fig.suptitle("Push-T keypoints: quality and time against inference steps")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    from affordflow.datamodules.pusht import default_zarr_path

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "pusht_table",
                        help="outputs and the cache (default: outputs/pusht_table)")
    parser.add_argument("--zarr", type=Path, default=default_zarr_path(), help="pusht_cchi_v7_replay.zarr")
    parser.add_argument("--paper", action="store_true",
                        help="the paper's sizes: lowdim.yaml's network and length, N=500, K=10 (a GPU job)")
    parser.add_argument("--max_steps", type=int, default=None, help="optimizer steps per model (default: the recipe's)")
    parser.add_argument("--batch_size", type=int, default=None, help="default: the recipe's")
    parser.add_argument("--seed", type=int, default=42, help="training seed, the same for every model")
    parser.add_argument("--episodes", type=int, default=None, help="initial conditions N (default 50; --paper 500)")
    parser.add_argument("--replications", type=int, default=None, help="replications K (default 3; --paper 10)")
    parser.add_argument("--eval_seed", type=int, default=100000, help="seed of the first initial condition")
    parser.add_argument("--table_steps", type=int, default=16)
    parser.add_argument("--score_solver", default="euler", choices=["euler", "rk4"],
                        help="fixed-step solver of the score model at a step count (default: euler, one network "
                             "call per step like the others)")
    parser.add_argument("--steps_range", default="a", choices=RANGES)
    parser.add_argument("--steps_episodes", type=int, default=None, help="N of the steps study (default: --episodes)")
    parser.add_argument("--max_episode_steps", type=int, default=300)
    parser.add_argument("--n_envs", type=int, default=50, help="envs stepped side by side")
    parser.add_argument("--timing_repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--only", choices=["table", "steps"], default=None, help="run one part only")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    args.episodes = args.episodes or (500 if args.paper else 50)
    args.replications = args.replications or (10 if args.paper else 3)
    args.steps_episodes = args.steps_episodes or args.episodes
    if not args.zarr.exists():
        raise SystemExit(f"--zarr {args.zarr} does not exist; pass the path of pusht_cchi_v7_replay.zarr")
    args.out.mkdir(parents=True, exist_ok=True)
    _log(f"pusht_table: {vars(args)}")
    needed = {ROWS[r][0] for r in ROWS} if args.only != "steps" else set()
    if args.only != "table":
        needed |= {SERIES[s][0] for s in SERIES}
    ckpts = {method: train(method, args) for method in TRAINED if method in needed}
    results: dict[str, Any] = {"args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
                               "ckpts": {k: str(v) for k, v in ckpts.items()}}

    if args.only != "steps":
        cells: dict[str, dict[str, dict]] = {}
        ms: dict[str, float] = {}
        for row, (model, override) in ROWS.items():
            cells[row] = {r: evaluate(model, ckpts[model], override, args.table_steps, r, args.episodes,
                                      args.replications, args) for r in RANGES}
            ms[row] = time_chunk(model, ckpts[model], override, args.table_steps, args)
        text = table_markdown(cells, ms, args)
        (args.out / "table.md").write_text(text)
        print(text)
        results["table"] = {row: {r: {k: v for k, v in cell.items() if k != "spec"} for r, cell in by.items()}
                            for row, by in cells.items()}
        results["table_ms"] = ms

    if args.only != "table":
        study: dict[str, dict[int, dict]] = {}
        for series, (model, override) in SERIES.items():
            study[series] = {}
            for steps in STEP_COUNTS:
                record = evaluate(model, ckpts[model], override, steps, args.steps_range, args.steps_episodes, 1, args)
                study[series][steps] = {"score": record["mean_max_score"], "success": record["success_rate"],
                                        "ms": time_chunk(model, ckpts[model], override, steps, args)}
        text = steps_markdown(study, args)
        (args.out / "steps.md").write_text(text)
        steps_plot(study, args.out / "steps.png", args)
        print(text)
        results["steps"] = study
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    _log(f"done: {args.out}")
    return results


if __name__ == "__main__":
    main()
