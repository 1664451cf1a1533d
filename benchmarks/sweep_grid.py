"""Run a wandb grid sweep's runs for real without a wandb server, evaluate each on held-out
scenes and plot the curve.

    AFFORDFLOW_MAE_CKPT=outputs/affordance_cpu_mae_pretrain/version_0/checkpoints/last.ckpt \\
    OMP_NUM_THREADS=1 python benchmarks/sweep_grid.py sweeps/prompt_depth_cpu.yaml sweeps/prompt_location_cpu.yaml \\
        [--max-steps 150] [--eval-scenes 100] [--out outputs/sweep_grid] [--plot docs/images/affordance_sweeps.png]

Each run is the exact command line `wandb agent` would run (`affordflow.sweep_commands`),
plus this script's options appended (steps, a CSV logger under --out). A finished run is
reused; its checkpoint is evaluated with benchmarks/affordance_table.py's measure (heatmap
MSE and GMM centre error over the first --eval-scenes held-out scenes of the base config's
data). Writes --out/results.json and one panel per sweep file (centre error per grid point).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from affordance_table import add_held_out_arguments, evaluate_checkpoint, held_out, latest_checkpoint  # noqa: E402

from affordflow.sweep_commands import agent_command, grid  # noqa: E402


def run_label(run: dict) -> str:
    """A short name for a grid point: the values of its parameters."""
    parts = []
    for value in run.values():
        try:
            value = json.loads(value) if isinstance(value, str) else value
        except json.JSONDecodeError:
            pass
        if isinstance(value, dict):
            if "location" in value and isinstance(value["location"], list):
                parts.append("layers " + ",".join(str(n) for n in value["location"]))
            else:
                parts.append(" ".join(f"{k} {v}" for k, v in value.items() if v is not None))
        else:
            parts.append(str(value))
    return "; ".join(parts)


def train(command: list[str], name: str, args: argparse.Namespace) -> Path:
    done = args.out / name / "done"
    if done.is_file():
        return latest_checkpoint(args.out, name)
    extra = [f"--trainer.max_steps={args.max_steps}", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
             f"--trainer.logger.save_dir={args.out}", f"--trainer.logger.name={name}", "--progress_bar.refresh_rate=0"]
    (args.out / name).mkdir(parents=True, exist_ok=True)
    print(f"{name}: {' '.join(command + extra)}", flush=True)
    start = time.perf_counter()
    with open(args.out / f"{name}.log", "w") as log:
        result = subprocess.run(command + extra, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, "WANDB_MODE": "disabled"})
    if result.returncode != 0:
        raise SystemExit(f"{name} failed (exit {result.returncode}); see {args.out / f'{name}.log'}")
    done.write_text(f"{time.perf_counter() - start:.1f}\n")
    return latest_checkpoint(args.out, name)


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = list(results["sweeps"].items())
    fig, axes = plt.subplots(1, len(sweeps), figsize=(5 * len(sweeps), 3.6), squeeze=False)
    for ax, (name, runs) in zip(axes[0], sweeps):
        labels = [r["label"] for r in runs]
        errors = [r["centre_px"] for r in runs]
        ax.plot(range(len(runs)), errors, "o-")
        ax.set_xticks(range(len(runs)), labels, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel("held-out centre error (px)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("sweeps", nargs="+", type=Path, help="grid sweep files")
    parser.add_argument("--max-steps", type=int, default=150)
    add_held_out_arguments(parser)
    parser.add_argument("--out", type=Path, default=Path("outputs/sweep_grid"))
    parser.add_argument("--plot", type=Path, default=Path("docs/images/affordance_sweeps.png"))
    args = parser.parse_args()
    args.out = args.out.resolve()
    data = held_out(args)
    results = {"max_steps": args.max_steps, "eval_scenes": args.eval_scenes, "sweeps": {}}
    for path in args.sweeps:
        sweep = yaml.safe_load(path.read_text())
        if sweep.get("method") != "grid":
            raise SystemExit(f"{path}: only grid sweeps can be expanded without a server (method: {sweep.get('method')})")
        rows = []
        for index, run in enumerate(grid(sweep)):
            name = f"{path.stem}_{index}"
            command = agent_command(sweep, run)
            ckpt = train(command, name, args)
            metrics = evaluate_checkpoint(ckpt, data)
            seconds = float((args.out / name / "done").read_text())
            row = dict(label=run_label(run), run=run, command=command, train_seconds=seconds, **metrics)
            print(json.dumps({k: v for k, v in row.items() if k != "command"}), flush=True)
            rows.append(row)
        results["sweeps"][path.stem] = rows
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    plot(results, args.plot)
    for name, rows in results["sweeps"].items():
        print(f"\n{name} ({args.max_steps} steps, {rows[0]['maps']} held-out maps)\n")
        print("| grid point | learnable params | heatmap MSE (x1e-3) | centre error (px) | train time |")
        print("|---|---:|---:|---:|---:|")
        for r in rows:
            print(f"| {r['label']} | {r['learnable_params'] / 1e6:.2f}M | {r['mse'] * 1e3:.3f} | {r['centre_px']:.2f} | "
                  f"{r['train_seconds'] / 60:.1f} min |")
    print(f"\nplot: {args.plot}; results: {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
