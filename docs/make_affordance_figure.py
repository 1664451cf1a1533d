"""Predicted heatmaps of affordance checkpoints next to the labels, on one held-out scene.

    python docs/make_affordance_figure.py --ckpt "MSE, 600 steps=A.ckpt" --ckpt "focal, 600 steps=B.ckpt" \\
        [--data-dir data/adl_1200_128 --num-scenes 1200 --image-size 128] --out docs/images/affordance_predictions.png

Rows: the image with the task prompt, the label map, then one row per checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from affordflow.datamodules.adl import ADLAffordanceDataModule  # noqa: E402
from affordflow.peft import AffordanceModule  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", action="append", required=True, help="LABEL=path/to/last.ckpt (repeatable)")
    parser.add_argument("--data-dir", default="data/adl_1200_128")
    parser.add_argument("--num-scenes", type=int, default=1200)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--out", type=Path, default=Path("docs/images/affordance_predictions.png"))
    args = parser.parse_args()
    data = ADLAffordanceDataModule(data_dir=args.data_dir, num_scenes=args.num_scenes, seed=0,
                                   image_size=args.image_size, batch_size=10)
    data.setup("fit")
    batch = next(iter(data.val_dataloader()))  # the first held-out scene, its 10 tasks
    models = [(label, AffordanceModule.load_from_checkpoint(path, map_location="cpu").eval())
              for label, _, path in (c.partition("=") for c in args.ckpt)]
    n = len(batch["text"])
    fig, axes = plt.subplots(2 + len(models), n, figsize=(1.6 * n, 1.7 * (2 + len(models))))
    image = batch["image"][0].permute(1, 2, 0).clamp(0, 1)
    for i in range(n):
        axes[0, i].imshow(image)
        axes[0, i].set_title(batch["text"][i], fontsize=6)
        axes[1, i].imshow(batch["heatmap"][i], vmin=0, vmax=1)
    axes[1, 0].set_ylabel("label", fontsize=7)
    for row, (label, model) in enumerate(models, start=2):
        with torch.no_grad():
            heatmaps = model.predict_heatmap(batch["image"], batch["text"]).float()
        for i in range(n):
            axes[row, i].imshow(heatmaps[i])  # each map on its own scale: where the mass is
        axes[row, 0].set_ylabel(label, fontsize=7)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=60)
    print(args.out)


if __name__ == "__main__":
    main()
