"""How well can *any* model trained here localise the ADL affordances? A diagnostic, not a method.

    python benchmarks/affordance_cnn_bound.py --steps 1200 --eval-every 400   # 25 min on 2 cores

The CPU affordance models (frozen ViT + prompts, docs/affordance.md) sit at 18.5-21 px held-out
centre error, against a target of 7.83 px. This asks whether that target is reachable by a
model that keeps full image resolution and is trained end to end, with more supervision than
an affordance model gets: a small convolutional U-Net (no pretraining) that maps the 128-px RGB
image to all 10 tasks' heatmaps at once (one output channel per task, so every training image
supervises every task; a task's map is its channel). Loss: the same MSE on the summed
heatmaps. Same split and the same 1000 held-out maps as the table (`affordance_table.held_out`),
scored with the project's metrics, next to the two references.

If this bound lands well under the table's rows, what the frozen ViT tokens hold is the limit;
if it does not, the data itself (objects a few pixels across at 128 px) is.
`--extra-data-dir` adds the labelled scenes of another generated set (another seed, so never a
held-out scene) to the training set: the data-scale lever.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from affordance_table import add_held_out_arguments, evaluate, held_out, references  # noqa: E402

from affordflow.datamodules.adl import ADLAffordanceDataModule  # noqa: E402
from affordflow.nn.unet2d import UNet2d  # noqa: E402
from affordflow.sim.adl.tasks import TASKS  # noqa: E402


class UNet(nn.Module):
    """RGB (B, 3, S, S) in [0, 1] -> (B, T, S, S) heatmaps, one channel per task: the shared
    2-D U-Net (affordflow/nn/unet2d.py; four downsamplings to S/16, the ViT's patch grid, and
    skip connections back up to full resolution)."""

    def __init__(self, tasks: int = len(TASKS)):
        super().__init__()
        self.net = UNet2d(3, tasks)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image - 0.5)


def training_tensors(data: ADLAffordanceDataModule) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 3, S, S) float images and (N, T, S, S) float16 summed heatmaps of every task, for
    the N scenes of the datamodule's training split."""
    scene_ids = sorted({s for s, _ in data.train_set.items})
    images = torch.stack([data.scenes.rgb(s) for s in scene_ids])
    maps = torch.stack([torch.stack([data.scenes.heatmaps(s, t)[0] for t in range(len(TASKS))]) for s in scene_ids])
    return images, maps.to(torch.float16)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_held_out_arguments(parser)
    parser.add_argument("--steps", type=int, default=1200)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument("--eval-every", type=int, default=400, help="steps between held-out evaluations")
    parser.add_argument("--extra-data-dir", default=None, help="another generated set whose scenes all train")
    parser.add_argument("--extra-scenes", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the measurements here as JSON (a new file)")
    args = parser.parse_args()
    if args.out and Path(args.out).exists():
        raise SystemExit(f"--out {args.out} already exists; pass a new path (results are never overwritten)")
    torch.manual_seed(args.seed)

    data = held_out(args)
    images, maps = training_tensors(data)
    if args.extra_data_dir:
        extra = ADLAffordanceDataModule(data_dir=args.extra_data_dir, num_scenes=args.extra_scenes,
                                        image_size=args.image_size, val_fraction=0.0)
        extra.setup("fit")
        extra_images, extra_maps = training_tensors(extra)
        images, maps = torch.cat([images, extra_images]), torch.cat([maps, extra_maps])
    print(f"training scenes: {len(images)} (x{len(TASKS)} tasks); held-out maps: {len(data.val_set.items)}", flush=True)

    model = UNet()
    print(f"U-Net parameters: {sum(p.numel() for p in model.parameters()) / 1e6:.2f}M", flush=True)
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=args.lr, total_steps=args.steps, pct_start=0.05)

    def predict(batch: dict) -> torch.Tensor:
        model.eval()
        out = model(batch["image"])
        model.train()
        return out[torch.arange(len(out)), batch["task_id"]]

    results = {"references": references(data), "curve": []}
    for name, ref in results["references"].items():
        print(f"{name}: MSE {ref['mse'] * 1e3:.3f}e-3, centre {ref['centre_px']:.2f} px", flush=True)
    start, generator = time.time(), torch.Generator().manual_seed(args.seed)
    for step in range(1, args.steps + 1):
        index = torch.randint(len(images), (args.batch_size,), generator=generator)
        image, target = images[index], maps[index].float()
        loss = F.mse_loss(model(image), target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        if step % 50 == 0:
            print(f"step {step} loss {loss.item() * 1e3:.3f}e-3 ({time.time() - start:.0f} s)", flush=True)
        if step % args.eval_every == 0 or step == args.steps:
            with torch.no_grad():
                metrics = evaluate(predict, data)
            metrics.update(step=step, minutes=(time.time() - start) / 60)
            results["curve"].append(metrics)
            print(f"held-out at step {step}: MSE {metrics['mse'] * 1e3:.3f}e-3, centre {metrics['centre_px']:.2f} px",
                  flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(dict(results, args=vars(args)), indent=1))


if __name__ == "__main__":
    main()
