"""How benchmarks/adl_pipeline.py (and benchmarks/heatmap_cost.py) score a policy on the
held-out ADL scenes: the run's own validation split, trajectory errors to the stored and to
the nearest of K demonstrations, and a table row's error columns."""

from __future__ import annotations

import statistics
from itertools import islice
from pathlib import Path

import numpy as np
import torch
import yaml

PAPER_IMAGE_SIZE = 224


def validation_data(ckpt: Path, heatmap_source: str | None):
    """The run's own validation split, with `heatmap_source` for it when given."""
    import importlib

    config = ckpt.parent.parent / "config.yaml"  # version_N/config.yaml beside version_N/checkpoints/
    data = yaml.safe_load(config.read_text())["data"]
    init = dict(data["init_args"])
    if heatmap_source is not None:
        init["val_heatmap_source"] = heatmap_source
    module, _, name = data["class_path"].rpartition(".")
    datamodule = getattr(importlib.import_module(module), name)(**init)
    datamodule.prepare_data()
    datamodule.setup("validate")
    return datamodule


def trajectory_errors(policy, datamodule, steps: int | None, max_batches: int | None = None,
                      demonstrations: torch.Tensor | None = None) -> dict[str, float]:
    """{"error": mean per-waypoint error to the stored demonstration} over the held-out
    scenes (the first `max_batches` batches of them when given: the loader is not shuffled,
    so every row sees the same items); with `demonstrations` (N, K, W, D) of those items
    (demonstration_targets), also {"nearest": the mean error to the closest of the K}."""
    from affordflow.metrics.trajectory import TrajectoryError, nearest_demonstration_errors

    space = datamodule.trajectory_space
    metric, nearest, seen = TrajectoryError(space), [], 0
    generator = torch.Generator().manual_seed(0)
    for batch in islice(datamodule.val_dataloader(), max_batches):
        prediction = policy.predict_chunk(batch["obs"], num_steps=steps, generator=generator).cpu()
        metric.update(prediction, batch["action"])
        if demonstrations is not None:
            own = demonstrations[seen : seen + len(prediction)]
            if own.shape[0] != len(prediction) or not torch.allclose(own[:, 0], batch["action"], atol=1e-3):
                raise SystemExit(f"the demonstrations of held-out items {seen}-{seen + len(prediction) - 1} do not "
                                 "start with the stored ones: the items or their order differ from the loader's")
            nearest.append(nearest_demonstration_errors(prediction, own, space))
        seen += len(prediction)
    errors = {"error": float(metric.compute())}
    if demonstrations is not None:
        errors["nearest"] = float(torch.cat(nearest).mean())
    return errors


def demonstration_targets(datamodule, n_items: int, count: int) -> torch.Tensor:
    """(n_items, count, W, D) demonstrations of the first `n_items` held-out items as the
    policy's targets: the stored one first, then count - 1 more of the same scene and task
    (affordflow.sim.adl.alternatives), resampled and projected like the stored one."""
    from affordflow.sim.adl.alternatives import scene_demonstrations
    from affordflow.sim.adl.generate import GENERATOR_VERSION

    dataset = datamodule.val_set
    scenes, items = dataset.scenes, dataset.items[:n_items]
    meta = scenes.meta
    if meta.get("generator_version") != GENERATOR_VERSION or "seed" not in meta:
        raise SystemExit(f"--demonstrations regenerates scenes from their seed: {scenes.root} was written by generator "
                         f"version {meta.get('generator_version')}, this one is {GENERATOR_VERSION}; regenerate the "
                         "dataset or leave --demonstrations out")
    paths = {scene: scene_demonstrations(meta["seed"], scene, count) for scene in sorted({s for s, _ in items})}
    w, space = datamodule.n_waypoints, datamodule.trajectory_space
    targets = np.array([[scenes.waypoints(scene, path, w, space) for path in paths[scene][task]]
                        for scene, task in items], dtype=np.float32)
    return torch.from_numpy(targets).reshape(len(items), count, w, datamodule.action_dim)


def eval_items(datamodule, eval_batches: int | None) -> int:
    """How many held-out items the first `eval_batches` batches hold (all when None)."""
    n_eval = len(datamodule.val_set)
    return n_eval if eval_batches is None else min(n_eval, eval_batches * datamodule.batch_size)


def error_columns(errors: list[float], space: str, datamodule, eval_batches: int | None, kind: str = "error") -> dict:
    """A row's columns for one trajectory space from its per-seed errors of one kind ("error"
    to the stored demonstration, "nearest" demonstration): the mean over seeds (2D: pixels,
    also scaled to 224 px; 3D: cm), and with several seeds each seed's error and their
    standard deviation."""
    key = f"{kind}_3d_cm" if space == "3d" else f"{kind}_2d_px"
    columns = {key: statistics.fmean(errors)}
    if len(errors) > 1:
        columns.update({f"{key}_seeds": errors, f"{key}_std": statistics.stdev(errors)})
    if space == "3d":
        return columns
    return {**columns, f"{key}_224": columns[key] * PAPER_IMAGE_SIZE / datamodule.image_size,
            "image_size": datamodule.image_size, "n_eval": eval_items(datamodule, eval_batches)}
