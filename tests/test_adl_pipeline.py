"""benchmarks/adl_pipeline.py end to end at toy size: every Table 3 row is trained and scored
on the affordance model's held-out scenes, the trained-on-predicted policy really trains on
the affordance model's maps, and one overlay per task is written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from affordflow.sim.adl.generate import generate_dataset
from affordflow.sim.adl.tasks import TASKS

REPO = Path(__file__).resolve().parents[1]


class FakeDataModule:
    """What the benchmark's bookkeeping reads of a validation set."""
    val_set, batch_size, image_size = range(100), 32, 96


def fake_training_and_scoring(monkeypatch, pipeline, train, errors, validation_data=None):
    """Fake the benchmark's training (`train` returns a stand-in for the checkpoint), its data
    and its scoring (`errors` gets that stand-in as the policy: Policy.load_from_checkpoint(
    ckpt).eval() returns ckpt)."""
    from affordflow.policies import Policy

    monkeypatch.setattr(pipeline, "train", train)
    monkeypatch.setattr(pipeline, "affordance_data", lambda ckpt: {})
    monkeypatch.setattr(pipeline, "validation_data", validation_data or (lambda ckpt, source: FakeDataModule()))
    monkeypatch.setattr(pipeline, "trajectory_errors", errors)
    monkeypatch.setattr(Policy, "load_from_checkpoint", lambda ckpt, map_location: type("P", (), {
        "eval": lambda self: ckpt})())


def test_a_finished_run_is_reused_until_its_config_text_changes(tmp_path, monkeypatch, load_benchmark):
    pipeline = load_benchmark("adl_pipeline")
    (tmp_path / "configs" / "adl").mkdir(parents=True)
    for config in (pipeline.BASE, *pipeline.DELTAS["ddpm"]):
        (tmp_path / config).write_text("model: {}\n")
    monkeypatch.setattr(pipeline, "ROOT", tmp_path)
    trained = []

    def fake_fit(command, cwd, **kwargs):  # what affordflow.fit leaves behind: a last.ckpt
        trained.append(cwd)
        (Path(cwd) / "outputs" / "run" / "version_0" / "checkpoints").mkdir(parents=True)
        (Path(cwd) / "outputs" / "run" / "version_0" / "checkpoints" / "last.ckpt").write_text("")
        return pipeline.subprocess.CompletedProcess(command, 0)

    monkeypatch.setattr(pipeline.subprocess, "run", fake_fit)
    first = pipeline.train("ddpm", "2d", tmp_path / "work", ["--trainer.max_steps=2"])
    assert pipeline.train("ddpm", "2d", tmp_path / "work", ["--trainer.max_steps=2"]) == first
    (tmp_path / pipeline.DELTAS["ddpm"][0]).write_text("model: {init_args: {sampler: ddim}}\n")
    second = pipeline.train("ddpm", "2d", tmp_path / "work", ["--trainer.max_steps=2"])
    assert second != first and len(trained) == 2  # the edited config trained anew


def test_adl_pipeline_trains_evaluates_and_reports_every_row(tmp_path, monkeypatch, load_benchmark,
                                                           tiny_affordance_checkpoint):
    data = generate_dataset(tmp_path / "adl", num_scenes=6, image_size=96, progress=False)
    monkeypatch.chdir(tmp_path)
    # the affordance model at half the policies' image size: its maps are resized for them
    ckpt = tiny_affordance_checkpoint(data)

    pipeline = load_benchmark("adl_pipeline")
    work, figures = tmp_path / "work", tmp_path / "figures"
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(ckpt), "--work_dir", str(work),
                                      "--spaces", "2d", "--max_steps", "2", "--train_fraction", "1.0",
                                      "--eval_batches", "1", "--figures", str(figures), "--demonstrations", "3"])
    pipeline.main()

    result = json.loads((work / "adl_pipeline.json").read_text())
    rows = {row["method"]: row for row in result["rows"]}
    # the default rows: the paper's table (the samplers on BC's network are opt-in)
    assert list(rows) == [label for label, *_, key in pipeline.ROWS if key in pipeline.DEFAULT_ROWS]
    assert all(row["error_2d_px"] > 0 for row in rows.values())
    # the nearest of 3 demonstrations (the stored one among them) is never farther than the stored one
    assert all(0 <= row["nearest_2d_px"] <= row["error_2d_px"] for row in rows.values())
    assert any(row["nearest_2d_px"] < row["error_2d_px"] for row in rows.values())
    # validated on the same policy's ground-truth and predicted maps: only the heatmap differs
    assert rows["flow, predicted heatmaps"]["error_2d_px"] != rows["flow, ground-truth heatmaps"]["error_2d_px"]
    # flow, flow on predicted maps, end to end, DDPM, BC: one run each (2D only here: the 3D
    # column is the same code with configs/adl/flow_rgbd_3d.yaml, trained in test_adl_table)
    assert len(list(work.glob("*_2d_*/done"))) == 5
    # the two flow runs: one on the labels, one on the affordance model's maps
    sources = [yaml.safe_load(path.read_text())["data"]["init_args"]["heatmap_source"]
               for path in work.glob("flow_2d_*/outputs/*/version_0/config.yaml")]
    assert sorted(sources) == sorted(["gt", str(ckpt.resolve())])
    assert list(result["checks"]) == list(result["ratios"]) == ["error_2d_px", "nearest_2d_px"]
    assert set(result["checks"]["error_2d_px"]) == {"predicted <= 1.5 x ground truth", "predicted < end to end",
                                                    "trained on predicted <= 1.5 x ground truth", "flow < DDPM < BC"}
    ratios = result["ratios"]["error_2d_px"]
    assert ratios["predicted / ground truth"] == pytest.approx(
        rows["flow, predicted heatmaps"]["error_2d_px"] / rows["flow, ground-truth heatmaps"]["error_2d_px"])
    assert set(ratios) == {"predicted / ground truth", "trained on predicted / ground truth"}
    assert len(result["figures"]) == len(TASKS) and all(Path(path).is_file() for path in result["figures"])
    markdown = (work / "adl_pipeline.md").read_text()
    assert "| flow, trained on predicted heatmaps |" in markdown and "trained on predicted / ground truth" in markdown
    assert "2D, nearest of 3 demonstrations (px)" in markdown and "nearest_2d_px: " in markdown


def test_sample_prediction_overrides_keep_each_configs_other_sampler_options(load_benchmark):
    pipeline = load_benchmark("adl_pipeline")
    assert pipeline.prediction_overrides("bc", "sample") == pipeline.prediction_overrides("flow", "shipped") == []
    expected = {"flow": ("prediction", {"num_inference_steps": 16, "solver": "euler"}),
                "ddpm": ("prediction_type", {"num_train_timesteps": 100, "num_inference_steps": 100})}
    for model, (key, kept) in expected.items():
        configs = [arg for config in [pipeline.BASE, *pipeline.DELTAS[model]] for arg in ("--config", str(REPO / config))]
        printed = subprocess.run([sys.executable, "-m", "affordflow.fit", *configs,
                                  *pipeline.prediction_overrides(model, "sample"), "--print_config"],
                                 capture_output=True, text=True, check=True).stdout
        assert yaml.safe_load(printed)["model"]["init_args"]["sampler_kwargs"] == {**kept, key: "sample"}


def test_heatmap_shift_trains_only_the_ground_truth_flow_policy_on_moved_blobs(load_benchmark):
    pipeline = load_benchmark("adl_pipeline")
    shifted = {key: pipeline.shift_overrides(model, heatmaps, 2.5) for _, model, heatmaps, _, key in pipeline.ROWS}
    assert shifted == {"gt": ["--data.init_args.heatmap_shift_px=2.5"], "predicted": ["--data.init_args.heatmap_shift_px=2.5"],
                       "trained_on_predicted": [], "e2e": [], "ddpm": [], "bc": [], "flow_transformer": [],
                       "ddpm_transformer": [],
                       # the "gt" row's policy sampled with one step: the same (shifted) run
                       "flow_1": ["--data.init_args.heatmap_shift_px=2.5"]}
    assert pipeline.shift_overrides("flow", pipeline.GT, 0.0) == []  # off: the default table's runs
    # the option is one fit understands
    configs = ["--config", str(REPO / pipeline.BASE)]
    printed = subprocess.run([sys.executable, "-m", "affordflow.fit", *configs, *shifted["gt"], "--print_config"],
                             capture_output=True, text=True, check=True).stdout
    assert yaml.safe_load(printed)["data"]["init_args"]["heatmap_shift_px"] == 2.5


def test_seeds_average_each_row_and_rows_limit_the_checks(tmp_path, monkeypatch, load_benchmark):
    """--seeds N trains each row N times (seed 0 without an option, so the default table's runs
    are reused) and reports the mean and spread; --rows runs only those rows and checks only
    the claims whose rows are there. Training and scoring are faked: this is the bookkeeping."""
    pipeline = load_benchmark("adl_pipeline")
    trained = []
    errors = {("ddpm", 0): 6.0, ("ddpm", 1): 8.0, ("ddpm", 2): 7.0, ("flow", 0): 5.0, ("flow", 1): 6.0,
              ("flow", 2): 7.0, ("bc", 0): 9.0, ("bc", 1): 9.0, ("bc", 2): 9.0}

    def fake_train(model, space, work_dir, overrides, deltas=None):
        seeds = [int(arg.split("=")[1]) for arg in overrides if arg.startswith("--seed_everything=")]
        trained.append((model, space, tuple(seeds)))
        return (model, seeds[0] if seeds else 0)

    validation_sets = []
    fake_training_and_scoring(monkeypatch, pipeline, fake_train,
                              lambda policy, datamodule, steps, batches, demonstrations: {"error": errors[policy]},
                              validation_data=lambda ckpt, source: validation_sets.append(ckpt) or FakeDataModule())
    # the overlays come from the seed-0 flow policy of the table
    monkeypatch.setattr(pipeline, "overlays", lambda affordance, policy, datamodule, out, steps: [f"overlay of {policy}"])
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--work_dir",
                                      str(tmp_path / "work"), "--spaces", "2d", "--seeds", "3",
                                      "--rows", "gt", "ddpm", "bc", "--figures", str(tmp_path / "figures")])
    pipeline.main()

    # (the overlays ask for the seed-0 flow run again: train() reuses a finished run)
    assert set(trained) == {(model, "2d", (seed,) if seed else ()) for model in ("flow", "ddpm", "bc")
                            for seed in range(3)}
    # one validation set per row and space (the seeds share its data), one more for the overlays
    assert validation_sets == [("flow", 0), ("ddpm", 0), ("bc", 0), ("flow", 0)]
    result = json.loads((tmp_path / "work" / "adl_pipeline.json").read_text())
    rows = {row["method"]: row for row in result["rows"]}
    assert list(rows) == ["flow, ground-truth heatmaps", "DDPM-16, ground-truth heatmaps",
                          "transformer BC, ground-truth heatmaps"]
    flow = rows["flow, ground-truth heatmaps"]
    assert flow["error_2d_px"] == pytest.approx(6.0) and flow["error_2d_px_seeds"] == [5.0, 6.0, 7.0]
    assert flow["error_2d_px_std"] == pytest.approx(1.0) and flow["error_2d_px_224"] == pytest.approx(14.0)
    assert result["checks"] == {"error_2d_px": {"flow < DDPM < BC": True}}  # 6 < 7 < 9 on the means
    assert result["ratios"] == {"error_2d_px": {}} and result["seeds"] == 3
    assert result["figures"] == ["overlay of ('flow', 0)"]
    markdown = (tmp_path / "work" / "adl_pipeline.md").read_text()
    assert "| method | 2D error (px at 96) | 2D error (scaled to 224 px) |\n" in markdown  # 2D columns only
    assert "| flow, ground-truth heatmaps | 6.00 ± 1.00 | 14.00 ± 2.33 |\n" in markdown
    assert "error_2d_px: flow < DDPM < BC: yes" in markdown and "over seeds 0-2" in markdown


def test_same_network_rows_run_flow_and_ddpm_on_bcs_transformer(tmp_path, monkeypatch, load_benchmark):
    """--rows flow_transformer ddpm_transformer bc: the three samplers on one network, and the
    ordering checked among them. The configs are fit's own; training and scoring are faked."""
    pipeline = load_benchmark("adl_pipeline")
    networks = {}
    for model in ("bc", "flow_transformer", "ddpm_transformer"):
        configs = [arg for config in [pipeline.BASE, *pipeline.DELTAS[model]] for arg in ("--config", str(REPO / config))]
        printed = subprocess.run([sys.executable, "-m", "affordflow.fit", *configs, "--print_config"],
                                 capture_output=True, text=True, check=True).stdout
        init = yaml.safe_load(printed)["model"]["init_args"]
        networks[model] = (init["network"], init["network_kwargs"], init["sampler"])
    assert {model: sampler for model, (*_, sampler) in networks.items()} == {
        "bc": "regression", "flow_transformer": "flow", "ddpm_transformer": "ddpm"}
    assert len({(network, json.dumps(kwargs, sort_keys=True)) for network, kwargs, _ in networks.values()}) == 1
    assert networks["bc"][0] == "transformer"

    errors = {"bc": 6.0, "flow_transformer": 5.0, "ddpm_transformer": 5.5}
    steps_seen = {}

    def fake_errors(policy, datamodule, steps, batches, demonstrations):
        steps_seen[policy] = steps
        return {"error": errors[policy]}

    fake_training_and_scoring(monkeypatch, pipeline, lambda model, space, work_dir, overrides, deltas=None: model,
                              fake_errors)
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--work_dir",
                                      str(tmp_path / "work"), "--spaces", "2d", "--rows", "bc", "flow_transformer",
                                      "ddpm_transformer", "--figures", str(tmp_path / "figures")])
    pipeline.main()
    result = json.loads((tmp_path / "work" / "adl_pipeline.json").read_text())
    assert [row["method"] for row in result["rows"]] == [
        "transformer BC, ground-truth heatmaps", "flow (transformer), ground-truth heatmaps",
        "DDPM-16 (transformer), ground-truth heatmaps"]
    assert steps_seen == {"bc": None, "flow_transformer": None, "ddpm_transformer": 16}  # DDPM sampled with 16
    assert result["checks"] == {"error_2d_px": {"on BC's network: flow < DDPM < BC": True}}  # 5 < 5.5 < 6
    markdown = (tmp_path / "work" / "adl_pipeline.md").read_text()
    assert "error_2d_px: on BC's network: flow < DDPM < BC: yes" in markdown

    # one row alone: no claim applies, and no empty "error_2d_px: " line is written
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--work_dir",
                                      str(tmp_path / "work"), "--spaces", "2d", "--rows", "bc",
                                      "--figures", str(tmp_path / "figures")])
    pipeline.main()
    markdown = (tmp_path / "work" / "adl_pipeline.md").read_text()
    assert "| transformer BC, ground-truth heatmaps | 6.00 | 14.00 |" in markdown and "error_2d_px" not in markdown


def test_seeds_and_demonstrations_must_be_valid_counts(tmp_path, monkeypatch, load_benchmark):
    pipeline = load_benchmark("adl_pipeline")
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--seeds", "0"])
    with pytest.raises(SystemExit) as exit_info:
        pipeline.main()
    assert exit_info.value.code == 2
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"),
                                      "--demonstrations", "1"])  # the stored one alone is the plain error
    with pytest.raises(SystemExit) as exit_info:
        pipeline.main()
    assert exit_info.value.code == 2


def test_flow_1_row_samples_the_ground_truth_flow_policy_with_one_step(tmp_path, monkeypatch, load_benchmark):
    """--rows gt flow_1 ddpm bc: the flow-1 row is the "gt" row's own run (trained once), sampled
    with one Euler step, and the ordering is checked for it too. Training and scoring are faked."""
    pipeline = load_benchmark("adl_pipeline")
    assert "flow_1" not in pipeline.DEFAULT_ROWS  # opt-in: the default table stays the paper's
    trained, steps_seen = [], []

    def fake_train(model, space, work_dir, overrides, deltas=None):
        trained.append((model, tuple(overrides)))
        return model

    def fake_errors(policy, datamodule, steps, batches, demonstrations):
        steps_seen.append((policy, steps))
        return {"error": {("flow", None): 7.0, ("flow", 1): 5.0, ("ddpm", 16): 6.0, ("bc", None): 6.5}[policy, steps]}

    fake_training_and_scoring(monkeypatch, pipeline, fake_train, fake_errors)
    monkeypatch.setattr(pipeline, "overlays", lambda affordance, policy, datamodule, out, steps: [])
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--work_dir",
                                      str(tmp_path / "work"), "--spaces", "2d", "--rows", "gt", "flow_1", "ddpm", "bc",
                                      "--prediction", "sample", "--figures", str(tmp_path / "figures")])
    pipeline.main()
    assert steps_seen == [("flow", None), ("flow", 1), ("ddpm", 16), ("bc", None)]
    flow_runs = {overrides for model, overrides in trained if model == "flow"}
    assert len(flow_runs) == 1  # gt, flow_1 and the overlays: one flow policy
    result = json.loads((tmp_path / "work" / "adl_pipeline.json").read_text())
    assert result["rows"][1]["method"] == "flow-1, ground-truth heatmaps"
    assert result["checks"] == {"error_2d_px": {"flow < DDPM < BC": False, "flow-1 < DDPM < BC": True}}


def test_flow_steps_samples_every_flow_row_and_the_overlays_with_that_many_steps(tmp_path, monkeypatch,
                                                                                  load_benchmark):
    """--flow_steps 1: every flow row (ground truth, predicted, trained on predicted, end to end)
    is sampled with one Euler step and labelled so; DDPM keeps its 16, BC its one prediction;
    the ordering and the ratios are then those of the one-step flow policy. Faked as above."""
    pipeline = load_benchmark("adl_pipeline")
    steps_seen, overlay_steps = {}, []

    def fake_errors(policy, datamodule, steps, batches, demonstrations):
        steps_seen[policy] = steps
        return {"error": {"flow": 5.0, "flow_e2e": 9.0, "ddpm": 6.0, "bc": 6.5}[policy]}

    fake_training_and_scoring(monkeypatch, pipeline, lambda model, space, work_dir, overrides, deltas=None: model,
                              fake_errors)
    monkeypatch.setattr(pipeline, "overlays", lambda affordance, policy, datamodule, out, steps:
                        overlay_steps.append(steps) or [])
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--work_dir",
                                      str(tmp_path / "work"), "--spaces", "2d", "--rows", "gt", "predicted", "e2e",
                                      "ddpm", "bc", "--flow_steps", "1", "--figures", str(tmp_path / "figures")])
    pipeline.main()
    assert steps_seen == {"flow": 1, "flow_e2e": 1, "ddpm": 16, "bc": None}
    assert overlay_steps == [1]
    result = json.loads((tmp_path / "work" / "adl_pipeline.json").read_text())
    assert [row["method"] for row in result["rows"]] == [
        "flow-1, ground-truth heatmaps", "flow-1, predicted heatmaps", "flow-1, end to end (RGB + task)",
        "DDPM-16, ground-truth heatmaps", "transformer BC, ground-truth heatmaps"]
    assert result["flow_steps"] == 1
    assert result["checks"]["error_2d_px"]["flow < DDPM < BC"] is True
    assert "every flow row sampled with 1 Euler step" in (tmp_path / "work" / "adl_pipeline.md").read_text()
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--flow_steps", "0"])
    with pytest.raises(SystemExit) as exit_info:
        pipeline.main()
    assert exit_info.value.code == 2


def test_task_input_adds_the_task_to_every_heatmap_policy_but_not_end_to_end(tmp_path, monkeypatch, load_benchmark):
    """--task_input: the flow (ground truth, predicted, trained on predicted), DDPM and BC policies
    are trained with the task id in their observation and labelled "+ task"; the end-to-end row
    reads the task already and keeps its run. Training and scoring are faked."""
    pipeline = load_benchmark("adl_pipeline")
    assert pipeline.task_overrides("flow", False) == pipeline.task_overrides("flow_e2e", True) == []
    assert pipeline.task_overrides("bc", True) == ["--data.init_args.include_task_id=true",
                                                   f"--model.init_args.obs_encoder_kwargs.num_tasks={len(TASKS)}"]
    trained = []

    def fake_train(model, space, work_dir, overrides, deltas=None):
        trained.append((model, "--data.init_args.include_task_id=true" in overrides))
        return model

    fake_training_and_scoring(monkeypatch, pipeline, fake_train, lambda policy, datamodule, steps, batches,
                              demonstrations: {"error": 5.0})
    monkeypatch.setattr(pipeline, "overlays", lambda affordance, policy, datamodule, out, steps: [])
    monkeypatch.setattr(sys, "argv", ["adl_pipeline.py", "--affordance", str(tmp_path / "a.ckpt"), "--work_dir",
                                      str(tmp_path / "work"), "--spaces", "2d", "--task_input",
                                      "--figures", str(tmp_path / "figures")])
    pipeline.main()
    assert {model: with_task for model, with_task in trained} == {"flow": True, "flow_e2e": False, "ddpm": True,
                                                                  "bc": True}
    result = json.loads((tmp_path / "work" / "adl_pipeline.json").read_text())
    assert [row["method"] for row in result["rows"]] == [
        label + ("" if key == "e2e" else " + task") for label, *_, key in pipeline.ROWS if key in pipeline.DEFAULT_ROWS]
    assert result["task_input"] is True
