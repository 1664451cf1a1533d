"""ObservationUseMonitor logs the observation encoder's feature spread during training and
warns once when it collapses (the DDPM 3D failure of docs/pipeline.md)."""

from __future__ import annotations

import csv
import subprocess
import sys
import warnings
from pathlib import Path

import lightning.pytorch as pl
import pytest
import yaml

from affordflow.callbacks.observation_use import ObservationUseMonitor
from affordflow.fit import build_cli

REPO = Path(__file__).resolve().parents[1]
HEAD = "image_encoders.image.head"


def tiny_adl_cli(out: Path, steps: int, *extra: str):
    return build_cli(["--config", str(REPO / "configs" / "adl_flow.yaml"),
                      "--model.init_args.network_kwargs={down_dims: [16, 32], n_groups: 4, time_embed_dim: 16}",
                      "--model.init_args.obs_encoder_kwargs={crop_shape: null, feature_dim: 8, num_keypoints: 4}",
                      "--data.init_args.image_size=64", "--data.init_args.num_scenes=5",
                      "--data.init_args.batch_size=4", "--progress_bar.refresh_rate=0",
                      "--trainer.logger=lightning.pytorch.loggers.CSVLogger", f"--trainer.logger.save_dir={out}",
                      f"--trainer.max_steps={steps}", "--trainer.max_epochs=-1", "--trainer.limit_val_batches=0",
                      "--trainer.log_every_n_steps=1", "--trainer.callbacks=[]", *extra])


class ZeroFeatureHead(pl.Callback):
    """From the second step on, every item gets the same features (the head's bias)."""

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        if batch_idx == 1:
            for model in (pl_module.model, pl_module.ema.averaged):
                head = model["obs_encoder"].get_submodule(HEAD)
                head.weight.data.zero_()


def logged(cli, key: str) -> dict[int, float]:
    with open(Path(cli.trainer.log_dir) / "metrics.csv") as f:
        return {int(row["step"]): float(row[key]) for row in csv.DictReader(f) if row.get(key)}


def test_the_spread_is_logged_and_the_first_steps_warn_of_nothing(tmp_path, adl_cache):
    cli = tiny_adl_cli(tmp_path, steps=3)
    monitor = ObservationUseMonitor(every_n_steps=1, warn_after_steps=4)
    cli.trainer.callbacks.append(monitor)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    # this tiny encoder's spread dips fast at lr 3e-4 (to ~8% by step 3): before step 4 no warning
    assert not [w for w in caught if "collapsed" in str(w.message)] and not monitor.warned
    spreads, ratios = logged(cli, "diagnostics/obs_feature_spread"), logged(cli, "diagnostics/obs_feature_spread_ratio")
    assert len(spreads) == len(ratios) == 3 and all(spread > 0 for spread in spreads.values())
    assert monitor.initial > 0
    assert all(ratio == pytest.approx(spreads[step] / monitor.initial) for step, ratio in ratios.items())


@pytest.mark.parametrize("sampler", ["flow", "ddpm"])
def test_a_collapsed_encoder_is_warned_about_once(tmp_path, adl_cache, sampler):
    extra = [f"--model.init_args.sampler={sampler}", "--model.init_args.sampler_kwargs=null"]
    cli = tiny_adl_cli(tmp_path, 4, *extra)
    monitor = ObservationUseMonitor(every_n_steps=1, warn_after_steps=0)
    cli.trainer.callbacks[:0] = [ZeroFeatureHead()]  # before the monitor: it sees the zeroed head
    cli.trainer.callbacks.append(monitor)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    collapsed = [str(w.message) for w in caught if "collapsed" in str(w.message)]
    assert len(collapsed) == 1 and "at step 2" in collapsed[0] and "0.0%" in collapsed[0]
    # noise prediction gets the measured fix; other samplers no guess
    assert ("prediction_type=sample" in collapsed[0]) == (sampler == "ddpm")
    ratios = logged(cli, "diagnostics/obs_feature_spread_ratio")
    # steps 1-4 are logged as 0-3; after the zeroing only the optimizer's next steps move the head
    assert ratios[0] > 0.5 and ratios[1] == 0 and max(ratios[2], ratios[3]) < 1e-3
    assert monitor.state_dict() == {"initial": monitor.initial, "warned": True}


def test_an_interval_lightning_would_not_log_is_refused_before_training(tmp_path, adl_cache):
    cli = tiny_adl_cli(tmp_path, steps=3)
    cli.trainer.log_every_n_steps = 2
    cli.trainer.callbacks.append(ObservationUseMonitor(every_n_steps=3))
    with pytest.raises(ValueError, match="every_n_steps=3 is not a multiple of the trainer's log_every_n_steps=2"):
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    assert cli.trainer.global_step == 0


def test_a_module_without_an_observation_encoder_is_refused():
    class NotAPolicy(pl.LightningModule):
        pass

    with pytest.raises(ValueError, match="watches a policy's observation encoder.*NotAPolicy has none"):
        ObservationUseMonitor().on_fit_start(type("T", (), {"log_every_n_steps": 1})(), NotAPolicy())


def test_the_state_survives_a_resume_and_bad_options_are_refused():
    monitor = ObservationUseMonitor()
    monitor.load_state_dict({"initial": 0.25, "warned": True})
    assert (monitor.initial, monitor.warned) == (0.25, True)
    for kwargs, message in (({"every_n_steps": 0}, "every_n_steps must be an integer >= 1"),
                            ({"min_ratio": 1.5}, "min_ratio must lie in (0, 1)"),
                            ({"warn_after_steps": -1}, "warn_after_steps must be an integer >= 0"),
                            ({"max_items": 1}, "max_items must be an integer >= 2")):
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
            ObservationUseMonitor(**kwargs)


def test_the_adl_configs_watch_the_encoder():
    printed = subprocess.run([sys.executable, "-m", "affordflow.fit", "--config", str(REPO / "configs" / "adl_flow.yaml"),
                              "--config", str(REPO / "configs" / "adl" / "ddpm.yaml"), "--print_config"],
                             capture_output=True, text=True, check=True).stdout
    callbacks = [c["class_path"] for c in yaml.safe_load(printed)["trainer"]["callbacks"]]
    assert "affordflow.callbacks.observation_use.ObservationUseMonitor" in callbacks
