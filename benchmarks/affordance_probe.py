"""What the frozen CPU backbone's patch tokens hold for affordances (a diagnostic, not a method).

    python benchmarks/affordance_probe.py --mae-checkpoint outputs/affordance_cpu_mae_pretrain/version_0/checkpoints/last.ckpt

The CPU affordance models all land 3-5 px below the per-task-mean reference
(docs/affordance.md). This asks where the limit is, with the affordance datamodule's split
(training scenes / the first --eval-scenes held-out scenes, all 10 tasks):

- "patch labels": the ground truth reduced to the patch grid (8x8 for 16-px patches) (a Gaussian blob at the
  centre of every patch holding a labelled part) -- what a model that recognises the right
  patches, and nothing finer, would score;
- a probe per feature set: a 2-layer MLP on each frozen patch token alone, 10 outputs (does
  this patch hold a part of task t?), trained with BCE on the training scenes; scored by
  average precision, by how often its top patch holds a part, and as maps (probability x the
  same blobs) with the project's centre error. Feature sets: the raw 16x16x3 patch pixels,
  the CPU config's ViT with random weights and with the MAE checkpoint's (final-layer tokens,
  no prompts).

Centre errors use `affordflow.metrics.heatmap.centre_error` (GMM centres matched to parts),
as the table does; compare with the references it prints.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import yaml
from sklearn.metrics import average_precision_score

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from affordance_table import add_held_out_arguments, held_out  # noqa: E402  (the table's split and held-out scenes)

from affordflow.metrics.heatmap import centre_error  # noqa: E402
from affordflow.peft import AffordanceModule  # noqa: E402
from affordflow.sim.adl.tasks import TASKS  # noqa: E402

BLOB_SIGMA = 3.0  # px at 128, about the labels' blobs


def labelled_parts(scenes, scene: int, task: int) -> np.ndarray:
    """(n, 2) (u, v) pixel centres of the task's labelled parts in the scene."""
    return scenes.parts_uv(scene, task)[: scenes.n_parts(scene, task)]


def patch_labels(scenes, scene_ids: list[int], grid: int, patch: int) -> np.ndarray:
    """(S, grid*grid, T) 1 where a patch holds a labelled part of task t."""
    labels = np.zeros((len(scene_ids), grid * grid, len(TASKS)), np.float32)
    for row, scene in enumerate(scene_ids):
        for task in range(len(TASKS)):
            for u, v in labelled_parts(scenes, scene, task):
                labels[row, min(int(v // patch), grid - 1) * grid + min(int(u // patch), grid - 1), task] = 1
    return labels


def patch_blobs(grid: int, patch: int) -> np.ndarray:
    """(grid*grid, S, S) a Gaussian blob at every patch centre."""
    size = grid * patch
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    centres = [((j % grid + 0.5) * patch, (j // grid + 0.5) * patch) for j in range(grid * grid)]
    return np.stack([np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * BLOB_SIGMA**2)) for u, v in centres])


def maps_centre_error(weights: np.ndarray, blobs: np.ndarray, scenes, scene_ids: list[int]) -> float:
    """Mean centre error of maps sum_j weights[s, j, t] * blob_j over scenes and tasks."""
    errors = []
    for row, scene in enumerate(scene_ids):
        for task in range(len(TASKS)):
            errors.append(centre_error(np.tensordot(weights[row, :, task], blobs, 1), labelled_parts(scenes, scene, task)))
    return float(np.mean(errors))


def probe(train_x: torch.Tensor, train_y: np.ndarray, eval_x: torch.Tensor, steps: int, seed: int) -> np.ndarray:
    """Per-token MLP probe; returns (S, N, T) probabilities on the evaluation tokens."""
    mean, std = train_x.mean((0, 1)), train_x.std((0, 1)) + 1e-6
    x = ((train_x - mean) / std).reshape(-1, train_x.shape[-1])
    y = torch.from_numpy(train_y).reshape(-1, train_y.shape[-1])
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 512), torch.nn.GELU(), torch.nn.Linear(512, 512),
                              torch.nn.GELU(), torch.nn.Linear(512, y.shape[1]))
    optimizer = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    for _ in range(steps):
        index = torch.randint(len(x), (1024,))
        loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x[index]), y[index])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return torch.sigmoid(net((eval_x - mean) / std)).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mae-checkpoint", default=None, help="the MAE pretraining run's last.ckpt")
    add_held_out_arguments(parser)
    parser.add_argument("--steps", type=int, default=1500, help="probe training steps (batch 1024 tokens)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--patch-size", type=int, default=None,
                        help="the ViT's patch size (default: the CPU config's); must match --mae-checkpoint's")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    config = yaml.safe_load((REPO / "configs" / "affordance_cpu" / "pt_deep.yaml").read_text())["model"]["init_args"]
    if args.patch_size:
        config["patch_size"] = args.patch_size
    data = held_out(args)
    train_ids = sorted({s for s, _ in data.train_set.items})
    eval_ids = sorted({s for s, _ in data.val_set.items})
    scenes = data.scenes
    size, patch = data.image_size, config["patch_size"]
    grid = size // patch
    train_images = torch.stack([scenes.rgb(s) for s in train_ids])
    eval_images = torch.stack([scenes.rgb(s) for s in eval_ids])
    train_labels, eval_labels = patch_labels(scenes, train_ids, grid, patch), patch_labels(scenes, eval_ids, grid, patch)
    blobs = patch_blobs(grid, patch)

    def vit_tokens(checkpoint: str | None):
        """Final-layer patch tokens of the config's ViT, built and fed as AffordanceModule does."""
        torch.manual_seed(0)
        model = AffordanceModule(**{**config, "vit_checkpoint": checkpoint}, image_size=size).eval()
        vit = model.method.vit

        @torch.no_grad()
        def extract(x: torch.Tensor) -> torch.Tensor:
            chunks = [vit.forward_features((x[i:i + 100] - model.pixel_mean) / model.pixel_std)
                      for i in range(0, len(x), 100)]
            return torch.cat(chunks)[:, vit.num_prefix_tokens:]

        return extract

    def raw_pixels(x: torch.Tensor) -> torch.Tensor:
        return x.unfold(2, patch, patch).unfold(3, patch, patch).permute(0, 2, 3, 1, 4, 5).reshape(len(x), grid * grid, -1)

    features = {"raw patch pixels": raw_pixels, "ViT, random weights": vit_tokens(None)}
    if args.mae_checkpoint:
        features["ViT, MAE checkpoint"] = vit_tokens(args.mae_checkpoint)

    n_maps = len(eval_ids) * len(TASKS)
    print(f"{len(train_ids)} training scenes; {len(eval_ids)} held-out scenes ({n_maps} maps) at {size} px, "
          f"{grid}x{grid} patches of {patch} px")
    print("\n| patch tokens | probe AP | top patch holds a part | centre error of probe maps (px) |")
    print("|---|---:|---:|---:|")
    oracle = maps_centre_error(eval_labels, blobs, scenes, eval_ids)
    for name, extract in features.items():
        p = probe(extract(train_images), train_labels, extract(eval_images), args.steps, seed=0)
        y = eval_labels
        ap = np.mean([average_precision_score(y[:, :, t].ravel(), p[:, :, t].ravel()) for t in range(len(TASKS))])
        top = np.mean([y[np.arange(len(eval_ids)), p[:, :, t].argmax(1), t].mean() for t in range(len(TASKS))])
        print(f"| {name} | {ap:.3f} | {top:.3f} | {maps_centre_error(p, blobs, scenes, eval_ids):.2f} |", flush=True)
    print(f"| ground truth at patch level (patch labels) | 1 | 1 | {oracle:.2f} |")


if __name__ == "__main__":
    main()
