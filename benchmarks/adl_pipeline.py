"""What the heatmaps are worth: the paper's Table 3 on generated ADL at CPU scale, one command.

    python benchmarks/adl_pipeline.py --affordance outputs/affordance_cpu_pt_deep/version_0/checkpoints/last.ckpt \\
        [--work_dir runs/adl_pipeline] [--spaces 2d 3d] [--max_steps 1000] [--train_fraction 0.25] [--eval_batches N]
        [--prediction shipped|sample] [--seeds N] [--rows gt predicted trained_on_predicted e2e ddpm bc
        flow_transformer ddpm_transformer]
        [--demonstrations K] [--heatmap_shift_px S] [--flow_steps N] [--task_input]

On the held-out scenes of the affordance model's own split (read from the config.yaml
saved next to its checkpoint, so no held-out scene was seen by either model), the
trajectory error (2D: pixels at the policy's image size, also scaled to 224 px; 3D: cm) of
    flow, ground-truth heatmaps      the policy with the generator's labels
    flow, predicted heatmaps         the same policy, validated on the affordance model's maps
    flow, trained on predicted       a flow policy trained and validated on the affordance
                                     model's maps (it learns how far to trust them)
    flow, end to end                 RGB + the task as an embedding, no heatmap
    DDPM-16, ground-truth heatmaps   DDPM sampled with 16 steps
    transformer BC, ground truth     one deterministic prediction
    flow / DDPM-16 (transformer)     opt-in (--rows flow_transformer ddpm_transformer): the two
                                     samplers on BC's own network, ground-truth heatmaps
    flow-1, ground-truth heatmaps    opt-in (--rows flow_1): the first row's policy sampled
                                     with one Euler step instead of the config's 16
`--flow_steps N` samples every flow row (ground truth, predicted, trained on predicted, end to
end) with N Euler steps instead of the config's 16: `--flow_steps 1` is the table in the
setting `affordflow.predict` runs by default and the latency section measures.
`--task_input` gives every policy that reads heatmaps the task as well, as a learned embedding
(the end-to-end row's input; the pipeline knows the task, it maps the instruction to it): a
summed map does not say which blob is which part, and a predicted map can miss a part.
Policies are trained with the shipped configs (`configs/adl_flow.yaml` + `configs/adl/*.yaml`)
(each trained once into --work_dir and reused; a killed run resumes), on the affordance model's data and
split (`--train_fraction` of its training scenes; its validation scenes are the held-out set).
`--seeds N` trains every row N times (seed 0 is the configs' own; see seed_overrides) and
reports the mean and the standard deviation over seeds; `--rows` runs some rows only.
`--demonstrations K` adds the error to the nearest of K demonstrations of each held-out scene
and task (the stored one and K - 1 more from the generator): a demonstration takes random
modes, and the stored one alone rewards a prediction between them (the mean a regression
policy learns) over a valid one of another mode.
Targets (the paper's claims): predicted-heatmap error <= 1.5x the ground-truth error and below
end to end; flow < DDPM < BC. Writes adl_pipeline.{json,md} and one overlay per task
(instruction -> predicted heatmap -> trajectory on a held-out scene) to --figures.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from adl_scoring import (  # noqa: E402  (the scoring, shared with heatmap_cost.py)
    PAPER_IMAGE_SIZE, demonstration_targets, error_columns, eval_items, trajectory_errors, validation_data)

ROOT = Path(__file__).resolve().parents[1]
GT, PREDICTED, TRAINED_ON_PREDICTED = "gt", "predicted", "trained_on_predicted"
ROWS = [  # label, model, heatmaps (gt; predicted for validation only; predicted for both), sampler steps, key
    ("flow, ground-truth heatmaps", "flow", GT, None, "gt"),
    # the ground-truth flow policy (the "gt" row's run, reused) sampled with one Euler step (opt-in)
    ("flow-1, ground-truth heatmaps", "flow", GT, 1, "flow_1"),
    ("flow, predicted heatmaps", "flow", PREDICTED, None, "predicted"),
    ("flow, trained on predicted heatmaps", "flow", TRAINED_ON_PREDICTED, None, "trained_on_predicted"),
    ("flow, end to end (RGB + task)", "flow_e2e", GT, None, "e2e"),
    ("DDPM-16, ground-truth heatmaps", "ddpm", GT, 16, "ddpm"),
    ("transformer BC, ground-truth heatmaps", "bc", GT, None, "bc"),
    # the samplers on BC's network (opt-in with --rows): is it the objective or the network?
    ("flow (transformer), ground-truth heatmaps", "flow_transformer", GT, None, "flow_transformer"),
    ("DDPM-16 (transformer), ground-truth heatmaps", "ddpm_transformer", GT, 16, "ddpm_transformer"),
]
ROW_KEYS = [row[-1] for row in ROWS]
SAME_NETWORK_ROWS = ("flow_transformer", "ddpm_transformer")
OPT_IN_ROWS = (*SAME_NETWORK_ROWS, "flow_1")
DEFAULT_ROWS = [key for key in ROW_KEYS if key not in OPT_IN_ROWS]
BASE = "configs/adl_flow.yaml"
DELTAS = {"flow": [], "flow_e2e": ["configs/adl/flow_e2e.yaml"], "ddpm": ["configs/adl/ddpm.yaml"],
          "bc": ["configs/adl/bc.yaml"], "flow_transformer": ["configs/adl/flow_transformer.yaml"],
          "ddpm_transformer": ["configs/adl/ddpm.yaml", "configs/adl/flow_transformer.yaml"]}
DELTA_3D = "configs/adl/flow_rgbd_3d.yaml"
# --prediction sample: flow and DDPM networks predict the clean chunk (the shipped configs:
# velocity and noise, as in the paper and Diffusion Policy); BC predicts it anyway
SAMPLE_PREDICTION = {"flow": "--model.init_args.sampler_kwargs.prediction=sample",
                     "flow_e2e": "--model.init_args.sampler_kwargs.prediction=sample",
                     "ddpm": "--model.init_args.sampler_kwargs.prediction_type=sample",
                     "flow_transformer": "--model.init_args.sampler_kwargs.prediction=sample",
                     "ddpm_transformer": "--model.init_args.sampler_kwargs.prediction_type=sample"}


def prediction_overrides(model: str, prediction: str) -> list[str]:
    """The fit options for `model` under --prediction (none for the shipped configs, or for BC)."""
    return [SAMPLE_PREDICTION[model]] if prediction == "sample" and model in SAMPLE_PREDICTION else []


def shift_overrides(model: str, heatmaps: str, shift_px: float) -> list[str]:
    """--heatmap_shift_px: the flow policy trained on ground-truth heatmaps (the rows "flow,
    ground-truth heatmaps" and "flow, predicted heatmaps", one run) learns on labels whose
    blobs move at random (ADLPolicyDataModule's heatmap_shift_px); no option at 0, so its runs
    are the default table's."""
    return [f"--data.init_args.heatmap_shift_px={shift_px}"] if shift_px and model == "flow" and heatmaps != TRAINED_ON_PREDICTED else []


def task_overrides(model: str, task_input: bool) -> list[str]:
    """--task_input: the fit options that add the task id to a heatmap policy's observation
    (none for the end-to-end row, which reads the task already, or without the flag, so the
    default table's runs are reused)."""
    from affordflow.sim.adl.tasks import TASKS

    if not task_input or model == "flow_e2e":
        return []
    return ["--data.init_args.include_task_id=true", f"--model.init_args.obs_encoder_kwargs.num_tasks={len(TASKS)}"]


def affordance_data(ckpt: Path) -> dict:
    """The data section (data_dir, num_scenes, seed, val_fraction, ...) the affordance model was trained on."""
    for folder in (ckpt.parent, *ckpt.parents[:3]):
        config = folder / "config.yaml"
        if config.is_file():
            data = dict(yaml.safe_load(config.read_text())["data"]["init_args"])
            if data.get("data_dir") and not Path(data["data_dir"]).is_absolute():
                # relative to where that run was started: a folder above its outputs/, or here
                for base in (*ckpt.parents, Path.cwd()):
                    if (base / data["data_dir"]).is_dir():
                        data["data_dir"] = str((base / data["data_dir"]).resolve())
                        break
            return data
    raise SystemExit(f"no config.yaml next to {ckpt}: pass the checkpoint inside its run folder "
                     "(outputs/<run>/version_N/checkpoints/last.ckpt)")


def data_overrides(data: dict, train_fraction: float) -> list[str]:
    keys = ("data_dir", "num_scenes", "seed", "val_fraction")
    out = [f"--data.init_args.{k}={data[k]}" for k in keys if data.get(k) is not None]
    return out + [f"--data.init_args.train_fraction={train_fraction}"]


def train(model: str, space: str, work_dir: Path, overrides: list[str], deltas: dict | None = None) -> Path:
    """Train `model` in `space` once with the shipped configs (BASE + `deltas[model]`, default
    DELTAS); later calls reuse the run.

    Each run lives in `work_dir/<model>_<space>_<hash>/outputs/<run>/version_0/`, the hash of
    the config paths, their text and the overrides. A run killed midway resumes exactly from
    its last.ckpt (saved every 500 steps) on the next call; a `done` file marks a finished one.
    """
    configs = [BASE, *(deltas or DELTAS)[model]] + ([DELTA_3D] if space == "3d" else [])
    # one folder per (configs and their contents, overrides): an edited config, other data or
    # other steps never reuse a run
    contents = [(ROOT / config).read_text() for config in configs]
    key = hashlib.sha1(json.dumps([configs, contents, overrides]).encode()).hexdigest()[:8]
    run_dir = work_dir / f"{model}_{space}_{key}"
    done = run_dir / "done"
    checkpoints = sorted(run_dir.glob("outputs/*/version_*/checkpoints/last.ckpt"))
    if done.is_file() and checkpoints:
        return checkpoints[-1]
    extra = list(overrides)
    if model == "flow_e2e" and space == "3d":  # RGB-D and the task embedding, still no heatmap
        extra.append("--data.init_args.heatmaps=none")
    if checkpoints:  # interrupted earlier: continue it
        extra.append(f"--ckpt_path={checkpoints[-1]}")
    command = [sys.executable, "-m", "affordflow.fit"]
    for config in configs:
        command += ["--config", str(ROOT / config)]
    command += extra
    run_dir.mkdir(parents=True, exist_ok=True)
    print(f"training {model} {space}: {' '.join(command[3:])}", flush=True)
    with open(run_dir / "fit.log", "a") as log:
        result = subprocess.run(command, cwd=run_dir, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, "WANDB_MODE": "disabled"})
    if result.returncode != 0:
        raise SystemExit(f"training {model} {space} failed (exit {result.returncode}); see {run_dir / 'fit.log'}")
    (checkpoint,) = sorted(run_dir.glob("outputs/*/version_*/checkpoints/last.ckpt"))[-1:]
    done.write_text(str(checkpoint) + "\n")
    return checkpoint


FLOW_MODELS = ("flow", "flow_e2e", "flow_transformer")


def sampling(label: str, model: str, steps: int | None, key: str, flow_steps: int | None) -> tuple[str, int | None]:
    """A row's label and sampler steps under --flow_steps: every flow row but the opt-in
    flow_1 (one step already) takes `flow_steps` and says so in its label ("flow-1, ...")."""
    if flow_steps is None or model not in FLOW_MODELS or key == "flow_1":
        return label, steps
    return label.replace("flow", f"flow-{flow_steps}", 1), flow_steps


def policy_overrides(model: str, heatmaps: str, args: argparse.Namespace, affordance: Path) -> list[str]:
    """The fit options that make a row's policy, all but the seed's: written once, so the table's
    rows and the overlays' policy are the same runs and a new option reaches both."""
    # trained on predicted maps: its saved config validates on them too (one run per affordance model)
    trained_on = [f"--data.init_args.heatmap_source={affordance}"] if heatmaps == TRAINED_ON_PREDICTED else []
    return (prediction_overrides(model, args.prediction) + shift_overrides(model, heatmaps, args.heatmap_shift_px)
            + trained_on + task_overrides(model, args.task_input))


def seed_overrides(seed: int) -> list[str]:
    """Seed 0 is the shipped configs' own `seed_everything: 0` (no option, so its runs are the
    default table's); seed s > 0 trains the same row again with `--seed_everything=s`."""
    return [f"--seed_everything={seed}"] if seed else []


# the stored demonstration's errors, then (with --demonstrations) the nearest demonstration's
ERROR_COLUMNS = ("error_2d_px", "error_3d_cm", "nearest_2d_px", "nearest_3d_cm")


def table_checks(rows: dict[str, dict]) -> tuple[dict, dict]:
    """The paper's claims on the rows present (keyed as ROW_KEYS), per error column: each
    check and ratio only where all of its rows were run."""
    claims = {  # name: (the rows it compares, in order; whether it holds for their errors)
        "predicted <= 1.5 x ground truth": (("predicted", "gt"), lambda pred, gt: pred <= 1.5 * gt),
        "predicted < end to end": (("predicted", "e2e"), lambda pred, e2e: pred < e2e),
        "trained on predicted <= 1.5 x ground truth": (("trained_on_predicted", "gt"),
                                                       lambda trained, gt: trained <= 1.5 * gt),
        "flow < DDPM < BC": (("gt", "ddpm", "bc"), lambda flow, ddpm, bc: flow < ddpm < bc),
        "on BC's network: flow < DDPM < BC": (("flow_transformer", "ddpm_transformer", "bc"),
                                              lambda flow, ddpm, bc: flow < ddpm < bc),
        "flow-1 < DDPM < BC": (("flow_1", "ddpm", "bc"), lambda flow, ddpm, bc: flow < ddpm < bc),
    }
    quotients = {"predicted / ground truth": ("predicted", "gt"),
                 "trained on predicted / ground truth": ("trained_on_predicted", "gt")}
    checks, ratios = {}, {}
    for column in ERROR_COLUMNS:
        values = {key: row[column] for key, row in rows.items() if column in row}
        if not values:
            continue
        checks[column] = {name: holds(*(values[key] for key in needed))
                          for name, (needed, holds) in claims.items() if all(key in values for key in needed)}
        ratios[column] = {name: values[top] / values[bottom]
                          for name, (top, bottom) in quotients.items() if top in values and bottom in values}
    return checks, ratios


def overlays(affordance: Path, policy: Path, datamodule, out_dir: Path, num_steps: int | None = None) -> list[Path]:
    """One picture per task: a held-out scene, the task's prompt, predicted heatmap and
    trajectory (sampled with `num_steps`; None: the policy's configured steps)."""
    from affordflow.datamodules.adl import storage
    from affordflow.predict import Pipeline, draw_overlay
    from affordflow.sim.adl.tasks import TASKS

    pipeline = Pipeline.from_checkpoints(affordance, policy, device="cpu")
    root = Path(datamodule.dataset_root())
    _, val_scenes = datamodule.split_scenes(storage.read_meta(root)["num_scenes"])
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, task in enumerate(TASKS):
        scene = storage.read_scene(root, val_scenes[index % len(val_scenes)])
        prediction = pipeline.predict(scene["rgb"], task, depth=scene["depth"], num_steps=num_steps,
                                      generator=torch.Generator().manual_seed(index))
        path = out_dir / f"{index:02d}_{task.replace(' ', '_')}.png"
        draw_overlay(scene["rgb"], prediction, path)
        paths.append(path)
    return paths


def markdown_report(results: list[dict], checks: dict, ratios: dict, args: argparse.Namespace) -> str:
    """The table (one line per row, the spaces run), then the checks and ratios, as markdown."""
    size, count = results[0].get("image_size"), args.demonstrations
    columns = {  # key: header, for the spaces run (and the nearest-demonstration columns when asked)
        "error_2d_px": f"2D error (px at {size})", "error_2d_px_224": "2D error (scaled to 224 px)",
        "error_3d_cm": "3D error (cm)", "nearest_2d_px": f"2D, nearest of {count} demonstrations (px)",
        "nearest_2d_px_224": "(at 224 px)", "nearest_3d_cm": f"3D, nearest of {count} (cm)"}
    keys = [key for key in columns  # "<kind>_<space>_<unit>[_224]"
            if key.split("_")[1] in args.spaces and (count or key.startswith("error_"))]
    lines = ["| method | " + " | ".join(columns[key] for key in keys) + " |", "|" + "---|" * (len(keys) + 1)]

    def cell(row: dict, key: str) -> str:  # the mean, and its spread over seeds where there are several
        if key not in row:
            return "-"
        spread = row.get(f"{key.removesuffix('_224')}_std")
        if spread is not None and key.endswith("_224"):
            spread *= PAPER_IMAGE_SIZE / row["image_size"]
        return f"{row[key]:.2f}" + (f" ± {spread:.2f}" if spread is not None else "")

    for row in results:
        lines.append(f"| {row['method']} | " + " | ".join(cell(row, key) for key in keys) + " |")
    lines.append("")
    for key, check in checks.items():
        parts = [*(f"{name} = {value:.2f}" for name, value in ratios[key].items()),
                 *(f"{name}: {'yes' if ok else 'NO'}" for name, ok in check.items())]
        if parts:  # none where the rows run have no claim or ratio between them
            lines.append(f"{key}: " + "; ".join(parts))
    if args.seeds > 1:
        lines.append(f"(mean ± standard deviation over seeds 0-{args.seeds - 1})")
    if args.flow_steps is not None:
        lines.append(f"(every flow row sampled with {args.flow_steps} Euler step{'s' if args.flow_steps > 1 else ''})")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--affordance", type=Path, required=True, help="trained affordance checkpoint")
    parser.add_argument("--work_dir", type=Path, default=Path("runs/adl_pipeline"))
    parser.add_argument("--spaces", nargs="+", choices=("2d", "3d"), default=["2d", "3d"])
    parser.add_argument("--max_steps", type=int, default=1000, help="optimizer steps per policy (default: 1000)")
    parser.add_argument("--train_fraction", type=float, default=0.25,
                        help="fraction of the affordance model's training scenes the policies train on")
    parser.add_argument("--eval_batches", type=int, default=None,
                        help="evaluate on the first N held-out batches only (default: all held-out scenes)")
    parser.add_argument("--prediction", choices=("shipped", "sample"), default="shipped",
                        help="what the flow and DDPM networks predict: as the configs ship (velocity, noise) "
                             "or the clean chunk (sample)")
    parser.add_argument("--seeds", type=int, default=1,
                        help="train every row with seeds 0..N-1 and report the mean (and spread) over them")
    parser.add_argument("--rows", nargs="+", choices=ROW_KEYS, default=DEFAULT_ROWS,
                        help="run these rows only (the checks and ratios need their rows; default: all but "
                             f"{' and '.join(SAME_NETWORK_ROWS)}, the flow and DDPM samplers on BC's transformer, "
                             "and flow_1, the ground-truth flow policy sampled with one step)")
    parser.add_argument("--demonstrations", type=int, default=0,
                        help="also report the error to the nearest of this many demonstrations of each held-out "
                             "scene and task (the stored one and more drawn from the generator; 0: off)")
    parser.add_argument("--heatmap_shift_px", type=float, default=0.0,
                        help="train the ground-truth-heatmap flow policy on blobs moved by a Gaussian offset of this "
                             "standard deviation (pixels at the policy's image size; default 0: the labels as they are)")
    parser.add_argument("--flow_steps", type=int, default=None,
                        help="sample every flow row with this many Euler steps (default: the config's 16; "
                             "1: the setting affordflow.predict runs by default)")
    parser.add_argument("--task_input", action="store_true",
                        help="every policy that reads heatmaps also reads the task (a learned embedding)")
    parser.add_argument("--figures", type=Path, default=Path("docs/images/pipeline"))
    args = parser.parse_args()
    if args.flow_steps is not None and args.flow_steps < 1:
        parser.error(f"--flow_steps must be at least 1 Euler step, got {args.flow_steps}")
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1, got {args.seeds}")
    if not args.heatmap_shift_px >= 0:
        parser.error(f"--heatmap_shift_px must be >= 0 pixels, got {args.heatmap_shift_px}")
    if args.demonstrations < 0 or args.demonstrations == 1:
        parser.error(f"--demonstrations must be 0 (off) or at least 2 (the stored one and more), "
                     f"got {args.demonstrations}")
    start = time.perf_counter()
    affordance = args.affordance.resolve()
    work_dir = args.work_dir.resolve()
    overrides = [*data_overrides(affordance_data(affordance), args.train_fraction),
                 f"--trainer.max_steps={args.max_steps}", "--trainer.max_epochs=-1",
                 # evaluated once at the end, below: no sampling during training (DDPM-100 would dominate)
                 "--trainer.limit_val_batches=0", "--trainer.callbacks=[]"]

    from affordflow.policies import Policy

    results, by_key, targets = [], {}, {}
    for label, model, heatmaps, steps, key in ROWS:
        if key not in args.rows:
            continue
        label, steps = sampling(label, model, steps, key, args.flow_steps)
        label += " + task" if task_overrides(model, args.task_input) else ""
        row = {"method": label}
        for space in args.spaces:
            errors, datamodule = [], None
            for seed in range(args.seeds):
                ckpt = train(model, space, work_dir, overrides + policy_overrides(model, heatmaps, args, affordance)
                             + seed_overrides(seed))
                # the seeds differ in seed_everything only, not in the data: one validation set
                # per row and space (its predicted maps, where used, are made once)
                if datamodule is None:
                    datamodule = validation_data(ckpt, str(affordance) if heatmaps == PREDICTED else None)
                    if args.demonstrations and space not in targets:  # the same items in every row
                        targets[space] = demonstration_targets(datamodule, eval_items(datamodule, args.eval_batches),
                                                               args.demonstrations)
                policy = Policy.load_from_checkpoint(ckpt, map_location="cpu").eval()
                errors.append(trajectory_errors(policy, datamodule, steps, args.eval_batches, targets.get(space)))
            for kind in errors[0]:
                row.update(error_columns([e[kind] for e in errors], space, datamodule, args.eval_batches, kind))
        print(json.dumps(row), flush=True)
        results.append(row)
        by_key[key] = row

    checks, ratios = table_checks(by_key)
    figures = []
    if "2d" in args.spaces and "gt" in args.rows:
        flow_2d = train("flow", "2d", work_dir, overrides + policy_overrides("flow", GT, args, affordance))
        figures = [str(p) for p in overlays(affordance, flow_2d, validation_data(flow_2d, None), args.figures,
                                            args.flow_steps)]
    work_dir.mkdir(parents=True, exist_ok=True)
    (work_dir / "adl_pipeline.json").write_text(json.dumps({"rows": results, "checks": checks, "ratios": ratios,
                                                             "figures": figures, "overrides": overrides,
                                                             "prediction": args.prediction, "seeds": args.seeds,
                                                             "flow_steps": args.flow_steps, "task_input": args.task_input,
                                                             "demonstrations": args.demonstrations,
                                                             "heatmap_shift_px": args.heatmap_shift_px},
                                                            indent=1))
    text = markdown_report(results, checks, ratios, args)
    (work_dir / "adl_pipeline.md").write_text(text)
    print(text)
    print(f"adl_pipeline: {(time.perf_counter() - start) / 60:.1f} min; results in {work_dir}")


if __name__ == "__main__":
    main()
