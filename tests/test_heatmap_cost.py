"""benchmarks/heatmap_cost.py: re-rendering finds a label map's own parts, and its ground-truth
and predicted columns are adl_pipeline's rows for the same policy, items and noise."""

from __future__ import annotations

import json
import sys

import pytest
import torch

from affordflow.datamodules.adl.datamodules import ADLScenes
from affordflow.sim.adl.generate import generate_dataset
from affordflow.sim.adl.tasks import TASKS


def test_rerendering_a_label_map_finds_its_own_parts(tmp_path, load_benchmark):
    cost = load_benchmark("heatmap_cost")
    root = generate_dataset(tmp_path / "adl", num_scenes=2, image_size=96, progress=False)
    scenes = ADLScenes(root, 96, [0, 1])
    items = [(scene, task) for scene in (0, 1) for task in range(len(TASKS))]
    labels = torch.stack([scenes.heatmaps(scene, task)[0] for scene, task in items])
    maps, distances = cost.rerendered(labels, items, scenes)
    assert len(distances) == sum(scenes.n_parts(scene, task) for scene, task in items)
    assert max(distances) < 1.0  # px at 96: the fitted centres are the labelled parts
    assert (maps - labels).abs().max() < 0.2


def test_ground_truth_and_predicted_columns_are_the_pipeline_rows(tmp_path, monkeypatch, load_benchmark, capsys,
                                                                  tiny_affordance_checkpoint):
    data = generate_dataset(tmp_path / "adl", num_scenes=6, image_size=96, progress=False)
    monkeypatch.chdir(tmp_path)
    affordance_ckpt = tiny_affordance_checkpoint(data)
    pipeline, cost = load_benchmark("adl_pipeline"), load_benchmark("heatmap_cost")
    overrides = [*pipeline.data_overrides(pipeline.affordance_data(affordance_ckpt), 1.0), "--trainer.max_steps=2",
                 "--trainer.max_epochs=-1", "--trainer.limit_val_batches=0", "--trainer.callbacks=[]"]
    policy_ckpt = pipeline.train("flow", "2d", tmp_path / "work", overrides)

    monkeypatch.setattr(sys, "argv", ["heatmap_cost.py", "--policy", str(policy_ckpt), "--affordance",
                                      str(affordance_ckpt), "--steps", "1", "--eval_batches", "1",
                                      "--json", str(tmp_path / "costs.json")])
    cost.main()
    table = capsys.readouterr().out
    costs = json.loads((tmp_path / "costs.json").read_text())
    everything = {kind: [e for task in costs["per_task"].values() for e in task[kind]]
                  for kind in ("gt", "predicted", "rerendered")}
    from affordflow.policies import Policy

    policy = Policy.load_from_checkpoint(policy_ckpt, map_location="cpu").eval()
    for kind, source in (("gt", None), ("predicted", str(affordance_ckpt.resolve()))):
        row = pipeline.trajectory_errors(policy, pipeline.validation_data(policy_ckpt, source), 1, 1)
        assert sum(everything[kind]) / len(everything[kind]) == pytest.approx(row["error"], rel=1e-5)
    assert len(costs["centre_distances"]) >= len(everything["gt"])  # one per part, at least one part per item
    assert "| **all** |" in table and "more than 10 px off" in table

    # a policy trained on predicted maps is refused: the diagnostic compares against its labels
    monkeypatch.setattr(cost, "validation_data", lambda ckpt, source: type("D", (), {
        "heatmaps": "sum", "heatmap_source": str(affordance_ckpt)})())
    with pytest.raises(SystemExit, match="needs a policy trained on summed ground-truth heatmaps"):
        cost.main()
