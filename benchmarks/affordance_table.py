"""The paper's Table 1 at CPU scale: train each affordance method with its config in
configs/affordance_cpu/ and evaluate it on held-out scenes, next to two references measured
the same way (the all-zero map and the per-task mean training heatmap).

    python -m affordflow.sim.adl generate --scenes 1200 --out data/adl_1200_128 --seed 0 --image-size 128
    python -m affordflow.fit --config configs/affordance_cpu/mae_pretrain.yaml
    OMP_NUM_THREADS=1 python benchmarks/affordance_table.py \
        --mae-checkpoint outputs/affordance_cpu_mae_pretrain/version_0/checkpoints/last.ckpt \
        --rows pt_deep,pt_deep_random,decoder_only,pt_shallow

Each row is one `python -m affordflow.fit` run (the command is printed and stored), written to
`<out>/<row>/version_N/`. Results are kept in `<out>/results.json`, so rows can be trained in
separate invocations (a row already there is not retrained unless --retrain) and `--table-only`
prints what is there. Columns: learnable parameters, heatmap MSE (x1e-3), GMM centre error in
pixels at the data's size and scaled to 224 px, training wall time. Then the issue's checks:
PT-deep's centre error at most 1/3 of the per-task-mean reference, and the orderings.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from affordflow.datamodules.adl import ADLAffordanceDataModule  # noqa: E402
from affordflow.metrics.heatmap import CentreError, HeatmapMSE  # noqa: E402
from affordflow.sim.adl.tasks import TASKS  # noqa: E402

BASE = "configs/affordance_cpu/pt_deep.yaml"
# row -> (delta config or None, uses the MAE backbone, label)
ROWS = {
    "pt_deep": (None, True, "PT-deep (MAE backbone)"),
    "pt_deep_random": (None, False, "PT-deep (random frozen backbone)"),
    "pt_shallow": ("pt_shallow", True, "PT-shallow"),
    "decoder_only": ("decoder_only", True, "decoder-only"),
    "decoder_image_tokens": ("decoder_image_tokens", True, "PT-deep, decoder on image tokens only"),
    "full": ("full", True, "full fine-tuning"),
    "adapter": ("adapter", True, "adapter"),
    "lora": ("lora", True, "LoRA"),
    "mam": ("mam", True, "MAM adapter"),
    "side": ("side", True, "side network"),
    "xattn": ("xattn", True, "cross-attention"),
}
# (better, worse): the orderings the issue asks for
ORDERINGS = [("pt_deep", "pt_shallow"), ("pt_deep", "decoder_only"), ("pt_deep", "pt_deep_random"),
             ("pt_deep", "decoder_image_tokens")]


def fit_command(row: str, args: argparse.Namespace) -> list[str]:
    delta, uses_mae, _ = ROWS[row]
    name = row + args.tag
    command = [sys.executable, "-m", "affordflow.fit", "--config", BASE]
    if delta:
        command += ["--config", f"configs/affordance_cpu/{delta}.yaml"]
    if uses_mae:
        if not args.mae_checkpoint:
            raise SystemExit(f"row {row} uses the MAE backbone: pass --mae-checkpoint (or run pt_deep_random only)")
        command.append(f"--model.init_args.vit_checkpoint={args.mae_checkpoint}")
    command += [
        f"--data.init_args.data_dir={args.data_dir}", f"--data.init_args.num_scenes={args.num_scenes}",
        f"--trainer.max_steps={args.max_steps}", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
        f"--trainer.logger.save_dir={args.out}", f"--trainer.logger.name={name}", "--progress_bar.refresh_rate=0",
        *args.extra,
    ]
    return command


def latest_checkpoint(out: Path, row: str) -> Path:
    versions = sorted((out / row).glob("version_*"), key=lambda p: int(p.name.split("_")[1]))
    for version in reversed(versions):
        ckpt = version / "checkpoints" / "last.ckpt"
        if ckpt.is_file():
            return ckpt
    raise FileNotFoundError(f"no checkpoint under {out / row}")


def add_held_out_arguments(parser: argparse.ArgumentParser) -> None:
    """The options `held_out` reads (the dataset and how many held-out scenes to score)."""
    parser.add_argument("--data-dir", default="data/adl_1200_128")
    parser.add_argument("--num-scenes", type=int, default=1200)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--eval-scenes", type=int, default=100, help="held-out scenes evaluated (x10 tasks)")


def held_out(args: argparse.Namespace) -> ADLAffordanceDataModule:
    data = ADLAffordanceDataModule(data_dir=args.data_dir, num_scenes=args.num_scenes, seed=0,
                                   image_size=args.image_size, batch_size=50)
    data.setup("fit")
    val_scenes = sorted({s for s, _ in data.val_set.items})[: args.eval_scenes]
    data.val_set.items = [(s, t) for s, t in data.val_set.items if s in set(val_scenes)]
    return data


def evaluate(predict, data: ADLAffordanceDataModule) -> dict[str, float]:
    mse, centre = HeatmapMSE(), CentreError()
    for batch in data.val_dataloader():
        with torch.no_grad():
            prediction = predict(batch).float()
        mse.update(prediction, batch["heatmap"])
        centre.update(prediction, batch["heatmap"], batch["parts_uv"], batch["n_parts"])
    return {"mse": float(mse.compute()), "centre_px": float(centre.compute()), "maps": int(centre.count)}


def per_task_mean_heatmaps(data: ADLAffordanceDataModule) -> torch.Tensor:
    """(T, S, S) mean training heatmap of each task."""
    size = data.image_size
    sums, counts = torch.zeros(len(TASKS), size, size, dtype=torch.float64), torch.zeros(len(TASKS))
    for scene, task in data.train_set.items:
        sums[task] += data.scenes.heatmaps(scene, task)[0].double()
        counts[task] += 1
    return (sums / counts.clamp_min(1)[:, None, None]).float()


def references(data: ADLAffordanceDataModule) -> dict[str, dict[str, float]]:
    means = per_task_mean_heatmaps(data)
    return {
        "all_zero": evaluate(lambda b: torch.zeros_like(b["heatmap"]), data),
        "per_task_mean": evaluate(lambda b: means[b["task_id"]], data),
    }


def evaluate_checkpoint(ckpt: Path, data: ADLAffordanceDataModule) -> dict[str, float]:
    from affordflow.peft import AffordanceModule
    from affordflow.peft.module import count_parameters

    model = AffordanceModule.load_from_checkpoint(ckpt, map_location="cpu").eval()
    # learnable = what the method trains (requires_grad as built), the paper's column
    trainable, total = count_parameters(model)
    metrics = evaluate(lambda b: model.predict_heatmap(b["image"], b["text"]), data)
    return dict(metrics, learnable_params=trainable, total_params=total)


def _row_order(key: str) -> tuple[int, str]:
    row, _, tag = key.partition("@")
    return list(ROWS).index(row), tag


def print_table(results: dict, image_size: int) -> None:
    scale = 224 / image_size
    refs = results.get("references", {})
    print(f"\nheld-out scenes: {refs.get('all_zero', {}).get('maps', '?')} maps at {image_size} px "
          f"(centre error also scaled to 224 px, x{scale:.3f})\n")
    print("| row | learnable params | heatmap MSE (x1e-3) | centre error (px) | centre error @224 (px) | train steps | train time |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, label in (("all_zero", "all-zero map (reference)"), ("per_task_mean", "per-task mean training heatmap (reference)")):
        if name in refs:
            r = refs[name]
            print(f"| {label} | 0 | {r['mse'] * 1e3:.3f} | {r['centre_px']:.2f} | {r['centre_px'] * scale:.2f} | - | - |")
    for key, r in sorted(results.get("rows", {}).items(), key=lambda item: _row_order(item[0])):
        row, _, tag = key.partition("@")
        label = ROWS[row][2] + (f" [{tag}]" if tag else "")
        print(f"| {label} | {r['learnable_params'] / 1e6:.2f}M | {r['mse'] * 1e3:.3f} | {r['centre_px']:.2f} | "
              f"{r['centre_px'] * scale:.2f} | {r['steps']} | {r['train_s'] / 60:.1f} min |")
    print()
    # the target and orderings, once per family of rows: the untagged rows, then each tag
    # (a variant such as other steps or the image-guided decoder) among its own rows
    families: dict[str, dict[str, dict]] = {}
    for key, r in results.get("rows", {}).items():
        row, _, tag = key.partition("@")
        families.setdefault(tag, {})[row] = r
    for tag, rows in sorted(families.items()):
        family = f" [{tag}]" if tag else ""
        if "pt_deep" in rows and "per_task_mean" in refs:
            target = refs["per_task_mean"]["centre_px"] / 3
            got = rows["pt_deep"]["centre_px"]
            print(f"target PT-deep{family} centre error <= 1/3 of per-task mean ({target:.2f} px): {got:.2f} px -> "
                  f"{'reached' if got <= target else 'NOT reached'}")
        for better, worse in ORDERINGS:
            if better in rows and worse in rows:
                a, b = rows[better]["centre_px"], rows[worse]["centre_px"]
                print(f"ordering{family} {ROWS[better][2]} < {ROWS[worse][2]} (centre error): {a:.2f} vs {b:.2f} -> "
                      f"{'holds' if a < b else 'does NOT hold'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", default="pt_deep,pt_deep_random,decoder_only,pt_shallow",
                        help=f"comma-separated, of: {', '.join(ROWS)}")
    parser.add_argument("--mae-checkpoint", default=None, help="the MAE pretraining run's last.ckpt")
    add_held_out_arguments(parser)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--out", default="outputs/affordance_table")
    parser.add_argument("--retrain", action="store_true", help="train rows already in results.json again")
    parser.add_argument("--tag", default="", help="store the rows as <row>@<tag> (a variant: other steps or "
                        "options after --), beside the untagged rows; the target and orderings are checked "
                        "within each tag's rows")
    parser.add_argument("--table-only", action="store_true", help="print results.json, train nothing")
    parser.add_argument("extra", nargs="*", help="more options for every fit, after --")
    args = parser.parse_args()
    args.tag = f"@{args.tag}" if args.tag else ""
    os.chdir(REPO)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.is_file() else {"rows": {}}

    def save() -> None:
        results_path.write_text(json.dumps(results, indent=2))

    if not args.table_only:
        rows = [r.strip() for r in args.rows.split(",") if r.strip()]
        unknown = [r for r in rows if r not in ROWS]
        if unknown:
            raise SystemExit(f"unknown rows {unknown}; choose from {list(ROWS)}")
        data = held_out(args)
        if "references" not in results or args.retrain:
            results["references"] = references(data)
            save()
        for row in rows:
            key = row + args.tag
            if key in results["rows"] and not args.retrain:
                continue
            command = fit_command(row, args)
            print("$", " ".join(command[1:]), flush=True)
            start = time.perf_counter()
            subprocess.run(command, check=True)
            train_s = time.perf_counter() - start
            ckpt = latest_checkpoint(out, key)
            metrics = evaluate_checkpoint(ckpt, data)
            results["rows"][key] = dict(metrics, train_s=train_s, steps=args.max_steps, checkpoint=str(ckpt),
                                        command="python " + " ".join(command[1:]))
            save()
            print(json.dumps({key: results["rows"][key]}), flush=True)
    print_table(results, args.image_size)


if __name__ == "__main__":
    main()
