"""Where the predicted-heatmap cost comes from: one policy, three kinds of heatmap, per task.

    python benchmarks/heatmap_cost.py --policy P.ckpt --affordance A.ckpt [--steps 1] [--eval_batches 20]

A policy trained on ground-truth heatmaps (a run of benchmarks/adl_pipeline.py, or any ADL
policy with `heatmaps: sum`) is scored on the first `--eval_batches` held-out batches of its
own validation split (the same items and noise as adl_pipeline's rows) with
    ground truth   the generator's labels
    predicted      the affordance model's maps (what adl_pipeline's "predicted" row feeds it)
    re-rendered    label-style blobs (the dataset's sigma) at the part centres a Gaussian
                   mixture fits to the predicted map, one per part of the task: the
                   affordance model's answer for *where* the parts are, in the labels' form
and, for the predicted maps, the error of those fitted part centres against the labelled
ones (matched one to one; pixels at the policy's image size). Per task and over all items:
the gap between "predicted" and "re-rendered" is what the form of the maps costs (spurious
mass, blurred or weak blobs), the gap between "re-rendered" and "ground truth" what the
misplaced centres cost. A diagnostic: the re-rendered maps are not a heatmap source.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from itertools import islice
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from adl_scoring import validation_data  # noqa: E402  (adl_pipeline's own split and loader)

GROSS_MISS_PX = 10.0  # a fitted centre this far from its matched labelled part: the wrong place
KINDS = ("gt", "predicted", "rerendered")  # the three kinds of map, in the table's order


def rerendered(maps: torch.Tensor, items: list[tuple[int, int]], scenes) -> tuple[torch.Tensor, list[float]]:
    """(B, S, S) label-style maps at each predicted map's fitted part centres, and the
    distance of every fitted centre to its matched labelled part."""
    from affordflow.datamodules.adl.labels import part_heatmaps
    from affordflow.metrics.heatmap import gmm_centres, matched_distances

    size, out, distances = maps.shape[-1], [], []
    for heatmap, (scene, task) in zip(maps.numpy(), items):
        n = scenes.n_parts(scene, task)
        fitted = gmm_centres(heatmap, n)
        distances.extend(matched_distances(fitted, scenes.parts_uv(scene, task)[:n]).tolist())
        out.append(torch.from_numpy(part_heatmaps(fitted, n, size, scenes.sigma)[1]))
    return torch.stack(out), distances


def heatmap_costs(policy, gt_data, predicted_data, steps: int | None, batches: int | None) -> dict:
    """Per-item errors (px or cm) of `policy` with the three kinds of map, per task, and the
    fitted centres' distances. Both datamodules are the policy's validation split (labels and
    predicted maps); one noise generator per kind, seeded as adl_pipeline's rows are."""
    from affordflow.metrics.trajectory import waypoint_errors

    space = gt_data.trajectory_space
    items = predicted_data.val_set.items
    generators = {kind: torch.Generator().manual_seed(0) for kind in KINDS}
    per_task: dict[str, dict[str, list[float]]] = {}
    distances, seen = [], 0
    for gt_batch, predicted_batch in zip(islice(gt_data.val_dataloader(), batches),
                                         islice(predicted_data.val_dataloader(), batches)):
        if not torch.equal(gt_batch["action"], predicted_batch["action"]):
            raise SystemExit("the ground-truth and predicted validation sets list different items")
        n = len(gt_batch["action"])
        image = predicted_batch["obs"]["image"]  # (B, To=1, C, S, S); the heatmap is the last channel
        blobs, batch_distances = rerendered(image[:, 0, -1], items[seen:seen + n], predicted_data.val_set.scenes)
        distances += batch_distances
        with_blobs = image.clone()
        with_blobs[:, 0, -1] = blobs
        observations = {"gt": gt_batch["obs"], "predicted": predicted_batch["obs"],
                        "rerendered": {**predicted_batch["obs"], "image": with_blobs}}
        for kind, obs in observations.items():
            with torch.no_grad():
                chunk = policy.predict_chunk(obs, num_steps=steps, generator=generators[kind]).cpu()
            errors = waypoint_errors(chunk, gt_batch["action"], space).mean(1)
            for text, error in zip(gt_batch["text"], errors.tolist()):
                per_task.setdefault(text, {}).setdefault(kind, []).append(error)
        seen += n
    return {"space": space, "per_task": per_task, "centre_distances": distances}


def table(costs: dict) -> str:
    unit = "cm" if costs["space"] == "3d" else "px"
    lines = [f"| task | items | ground truth ({unit}) | predicted | re-rendered at fitted centres |",
             "|---|---:|---:|---:|---:|"]
    everything = {kind: [] for kind in KINDS}
    for task, errors in costs["per_task"].items():
        lines.append(f"| {task} | {len(errors['gt'])} | "
                     + " | ".join(f"{statistics.fmean(errors[kind]):.2f}" for kind in KINDS) + " |")
        for kind in KINDS:
            everything[kind] += errors[kind]
    lines.append(f"| **all** | {len(everything['gt'])} | "
                 + " | ".join(f"**{statistics.fmean(everything[kind]):.2f}**" for kind in KINDS) + " |")
    d = np.array(costs["centre_distances"])
    lines += ["", f"fitted part centres of the predicted maps against the labelled parts ({len(d)} parts, px at the "
              f"policy's image size): mean {d.mean():.2f}, median {np.median(d):.2f}, within 3 px {np.mean(d < 3):.0%}, "
              f"more than {GROSS_MISS_PX:.0f} px off {np.mean(d > GROSS_MISS_PX):.0%}"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--policy", type=Path, required=True, help="an ADL policy trained on ground-truth heatmaps")
    parser.add_argument("--affordance", type=Path, required=True, help="a trained affordance checkpoint")
    parser.add_argument("--steps", type=int, default=None, help="sampler steps (default: the policy's own)")
    parser.add_argument("--eval_batches", type=int, default=None,
                        help="the first N held-out batches only (default: all held-out scenes)")
    parser.add_argument("--json", type=Path, default=None, help="also write the per-item errors here")
    args = parser.parse_args()
    from affordflow.policies import Policy

    gt_data = validation_data(args.policy, "gt")
    if gt_data.heatmaps != "sum" or gt_data.heatmap_source != "gt":
        raise SystemExit(f"{args.policy} was trained with heatmaps={gt_data.heatmaps!r}, heatmap_source="
                         f"{gt_data.heatmap_source!r}; this diagnostic needs a policy trained on summed ground-truth "
                         "heatmaps (heatmaps: sum, heatmap_source: gt), e.g. adl_pipeline's flow_2d run")
    policy = Policy.load_from_checkpoint(args.policy, map_location="cpu").eval()
    costs = heatmap_costs(policy, gt_data, validation_data(args.policy, str(args.affordance.resolve())),
                          args.steps, args.eval_batches)
    if args.json is not None:
        args.json.write_text(json.dumps(costs))
    print(table(costs))


if __name__ == "__main__":
    main()
