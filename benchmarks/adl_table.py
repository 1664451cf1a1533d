"""The paper's Table 2 on generated ADL at CPU scale, one command.

    python benchmarks/adl_table.py [--work_dir runs/adl_table] [--spaces 2d 3d] [--max_steps 1000]
        [--data_dir data/adl_1200_128 --num_scenes 1200] [--train_fraction 1.0] [--eval_batches N] [--timing_repeats 20]

Rows (every policy on ground-truth heatmaps, trained with the shipped configs
`configs/adl_flow.yaml` + `configs/adl/*.yaml`, same data, steps and seed):
    flow (CNN)           the U-Net flow policy at 1, 4, 8, 16 Euler steps
    flow (transformer)   configs/adl/flow_transformer.yaml at 16 steps
    DDPM                 configs/adl/ddpm.yaml (100 training timesteps) at 1, 4, 8, 16 steps
    DDIM                 the same DDPM model with the DDIM schedule at 1, 4, 8, 16 steps
    transformer BC       configs/adl/bc.yaml, one deterministic prediction
Columns: trajectory error on the held-out scenes (2D: pixels at the policy's image size and
scaled to 224 px; 3D: cm) and milliseconds per chunk at batch 1 (median over
--timing_repeats calls, 2D policy, this machine's threads). Each policy trains once into
--work_dir (the runs are those of benchmarks/adl_pipeline.py's `train`: cached by configs
and overrides, a killed run resumes). Writes adl_table.{json,md} to --work_dir.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from adl_pipeline import DELTAS, data_overrides, train  # noqa: E402
from adl_scoring import error_columns, trajectory_errors, validation_data  # noqa: E402

TABLE_DELTAS = {**DELTAS, "flow_transformer": ["configs/adl/flow_transformer.yaml"]}
STEPS = (1, 4, 8, 16)
ROWS = [  # label, trained model, sampler override (None = the trained one), sampler steps
    *[(f"flow (CNN), {n} steps", "flow", None, n) for n in STEPS],
    ("flow (transformer), 16 steps", "flow_transformer", None, 16),
    *[(f"DDPM, {n} steps", "ddpm", None, n) for n in STEPS],
    *[(f"DDIM, {n} steps", "ddpm", "ddim", n) for n in STEPS],
    ("transformer BC", "bc", None, None),
]


def sampled_with(policy, sampler: str | None):
    """The policy sampling with `sampler` (the DDIM schedule for a DDPM model), as evaluate does."""
    from affordflow.evaluate import configure_sampler

    if sampler is not None:
        configure_sampler(policy, sampler=sampler)
    return policy


def ms_per_chunk(policy, datamodule, steps: int | None, repeats: int) -> float:
    """Median wall time of one batch-1 chunk prediction (after two warm-up calls)."""
    batch = next(iter(datamodule.val_dataloader()))
    obs = {key: value[:1] for key, value in batch["obs"].items()}
    times = []
    with torch.inference_mode():
        for index in range(repeats + 2):
            start = time.perf_counter()
            policy.predict_chunk(obs, num_steps=steps, generator=torch.Generator().manual_seed(index))
            times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times[2:])


def markdown(results: list[dict], spaces: list[str]) -> str:
    size = next((row["image_size"] for row in results if "image_size" in row), "?")
    header = ["method"]
    if "2d" in spaces:
        header += [f"2D error (px at {size})", "2D error (px at 224)"]
    if "3d" in spaces:
        header += ["3D error (cm)"]
    header += ["ms / chunk"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in results:
        cells = [row["method"]]
        if "2d" in spaces:
            cells += [f"{row['error_2d_px']:.2f}", f"{row['error_2d_px_224']:.2f}"]
        if "3d" in spaces:
            cells += [f"{row['error_3d_cm']:.2f}"]
        cells += [f"{row['ms_per_chunk']:.1f}" if "ms_per_chunk" in row else "-"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--work_dir", type=Path, default=Path("runs/adl_table"))
    parser.add_argument("--spaces", nargs="+", choices=("2d", "3d"), default=["2d", "3d"])
    parser.add_argument("--max_steps", type=int, default=1000, help="optimizer steps per policy (default: 1000)")
    parser.add_argument("--data_dir", default=None, help="generated ADL dataset (default: the config's embedded one)")
    parser.add_argument("--num_scenes", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0, help="the dataset's split seed (default: 0)")
    parser.add_argument("--val_fraction", type=float, default=0.2, help="held-out share of the scenes (default: 0.2)")
    parser.add_argument("--train_fraction", type=float, default=1.0,
                        help="fraction of the training scenes the policies train on (default: 1.0)")
    parser.add_argument("--eval_batches", type=int, default=None,
                        help="evaluate on the first N held-out batches only (default: all held-out scenes)")
    parser.add_argument("--timing_repeats", type=int, default=20)
    args = parser.parse_args()
    start = time.perf_counter()
    work_dir = args.work_dir.resolve()
    data = {}
    if args.data_dir is not None:
        data = dict(data_dir=str(Path(args.data_dir).resolve()), num_scenes=args.num_scenes, seed=args.seed,
                    val_fraction=args.val_fraction)
    # the same overrides, in the same order, as benchmarks/adl_pipeline.py: runs of the same
    # data and steps are shared between the two tables (train() caches by configs + overrides)
    overrides = [*data_overrides(data, args.train_fraction),
                 f"--trainer.max_steps={args.max_steps}", "--trainer.max_epochs=-1",
                 # evaluated once at the end, below: no sampling during training
                 "--trainer.limit_val_batches=0", "--trainer.callbacks=[]"]

    from affordflow.policies import Policy

    results = []
    for label, model, sampler, steps in ROWS:
        row = {"method": label, "model": model, "sampler": sampler or model, "steps": steps}
        for space in args.spaces:
            ckpt = train(model, space, work_dir, overrides, deltas=TABLE_DELTAS)
            datamodule = validation_data(ckpt, None)
            policy = sampled_with(Policy.load_from_checkpoint(ckpt, map_location="cpu").eval(), sampler)
            error = trajectory_errors(policy, datamodule, steps, args.eval_batches)["error"]
            row.update(error_columns([error], space, datamodule, args.eval_batches))
            if space == args.spaces[0]:
                row["ms_per_chunk"] = ms_per_chunk(policy, datamodule, steps, args.timing_repeats)
                row["timed_space"] = space
        print(json.dumps(row), flush=True)
        results.append(row)

    text = markdown(results, args.spaces)
    work_dir.mkdir(parents=True, exist_ok=True)
    (work_dir / "adl_table.json").write_text(json.dumps({"rows": results, "overrides": overrides,
                                                          "torch_threads": torch.get_num_threads()}, indent=1))
    (work_dir / "adl_table.md").write_text(text)
    print(text)
    print(f"adl_table: {(time.perf_counter() - start) / 60:.1f} min; results in {work_dir}")


if __name__ == "__main__":
    main()
