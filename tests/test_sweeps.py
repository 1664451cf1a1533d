"""Every sweep file's runs, built exactly as `wandb agent` builds them, parse and train.

`wandb agent` needs a server, so the grid is expanded and each run's command line is made
with wandb's own functions, as the agent does (`affordflow.sweep_commands`). Each command
then runs in-process with `--trainer.fast_dev_run=1` plus the config smoke test's small
options (tiny widths, a few 64-px scenes); the ViT keeps its number of layers, so every grid
point's prompt layers are the real ones. One command also runs as the real subprocess,
`/usr/bin/env python -m affordflow.fit ...`.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest
import yaml

from affordflow.fit import main
from affordflow.pretrain import MAEPretrainModule
from affordflow.sweep_commands import agent_command, grid

sys.path.insert(0, str(Path(__file__).parent))
from test_configs import ADL_SIZE, merged, tiny_overrides  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SWEEPS = sorted((REPO / "sweeps").glob("*.yaml"))
ENTRY = ["/usr/bin/env", "python", "-m", "affordflow.fit"]


@pytest.fixture(scope="module")
def mae_ckpt(tmp_path_factory) -> Path:
    """A (random) MAE checkpoint with the CPU configs' ViT at the smoke test's image size."""
    model = MAEPretrainModule(image_size=ADL_SIZE, patch_size=16, vit_width=192, vit_depth=6, vit_heads=3,
                              decoder_width=32, decoder_depth=1, decoder_heads=2)
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu")
    trainer.strategy.connect(model)
    path = tmp_path_factory.mktemp("mae") / "mae.ckpt"
    trainer.save_checkpoint(path)
    return path


def small_options(args: list[str]) -> list[str]:
    chain = tuple(args[i + 1] for i, a in enumerate(args) if a == "--config")
    config = merged(chain)
    options = tiny_overrides(config)
    init = config["model"]["init_args"]
    if init.get("model_size") == "base" and init.get("vit_depth") is None:  # ViT-B: tiny widths, its 12 layers
        options += ["--model.init_args.vit_depth=12", "--model.init_args.text_layers=12"]
    return options


CASES = [(path, run) for path in SWEEPS for run in grid(yaml.safe_load(path.read_text()))]


@pytest.mark.parametrize("path,run", CASES, ids=[f"{p.stem}-{i}" for i, (p, _) in enumerate(CASES)])
def test_sweep_run_parses_and_trains(path, run, tmp_path, monkeypatch, adl_cache, mae_ckpt):
    monkeypatch.setenv("AFFORDFLOW_MAE_CKPT", str(mae_ckpt))
    sweep = yaml.safe_load(path.read_text())
    command = agent_command(sweep, run)
    assert command[: len(ENTRY)] == ENTRY, command
    for key, value in run.items():
        assert f"--{key}={value}" in command
    args = [str(REPO / a) if a.endswith(".yaml") and (REPO / a).is_file() else a for a in command[len(ENTRY):]]
    monkeypatch.chdir(tmp_path)
    cli = main([*args, "--trainer.fast_dev_run=1", "--progress_bar.refresh_rate=0",
                "--trainer.logger=lightning.pytorch.loggers.CSVLogger", "--trainer.logger.save_dir=outputs",
                *small_options(args)])
    assert cli.trainer.global_step == 1
    # the value reached the model, and the sweep's metric is one the run logs
    for key, value in run.items():
        if key == "model.init_args.method_kwargs":
            assert dict(cli.model.hparams.method_kwargs) == json.loads(value)
    assert sweep["metric"]["name"] in cli.trainer.callback_metrics, sorted(cli.trainer.callback_metrics)


def test_one_agent_command_runs_as_a_subprocess(tmp_path, adl_cache, mae_ckpt, monkeypatch):
    path = REPO / "sweeps" / "prompt_depth_cpu.yaml"
    sweep = yaml.safe_load(path.read_text())
    monkeypatch.setenv("AFFORDFLOW_MAE_CKPT", str(mae_ckpt))
    command = agent_command(sweep, grid(sweep)[0])
    args = command[len(ENTRY):]
    extra = ["--trainer.fast_dev_run=1", "--progress_bar.refresh_rate=0",
             "--trainer.logger=lightning.pytorch.loggers.CSVLogger", f"--trainer.logger.save_dir={tmp_path}",
             *small_options([str(REPO / a) if a.endswith(".yaml") else a for a in args])]
    result = subprocess.run([*command, *extra], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
