"""Train anything in affordflow from one YAML file.

    python -m affordflow.fit --config configs/pusht_flow_lowdim.yaml [--trainer.max_epochs=10] [--ckpt_path last.ckpt]

LightningCLI in subclass mode (the YAML names `model.class_path` and `data.class_path`)
with `run=False`: there is no `fit` subcommand to type. Every run writes to
`<trainer.default_root_dir>/<config name>/version_N/`: the resolved `config.yaml`,
`metrics.csv`, `checkpoints/` (with `last.ckpt`), videos and plots; wandb logs to the
same folder (offline when no wandb account is configured; `wandb sync` uploads later).
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, RichProgressBar
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI


def _config_name(args: list[str]) -> str:
    """Run name from the (last) --config file, so runs of different configs do not mix."""
    name = "run"
    for i, arg in enumerate(args):
        if arg == "--config" and i + 1 < len(args):
            name = Path(args[i + 1]).stem
        elif arg.startswith("--config="):
            name = Path(arg.split("=", 1)[1]).stem
    return name


def _wandb_mode_default() -> None:
    """Offline wandb when the user has no account configured, instead of a login prompt."""
    if os.environ.get("WANDB_MODE") or os.environ.get("WANDB_API_KEY"):
        return
    netrc = Path.home() / ".netrc"
    if not (netrc.exists() and "api.wandb.ai" in netrc.read_text(errors="ignore")):
        os.environ["WANDB_MODE"] = "offline"


class AffordflowCLI(LightningCLI):
    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_argument("--ckpt_path", type=str | None, default=None,
                            help="checkpoint to resume from (e.g. .../checkpoints/last.ckpt)")
        # always-on callbacks, configurable under their own keys
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults({"checkpoint.save_last": True, "checkpoint.save_top_k": 0,
                             "checkpoint.every_n_epochs": 1})
        parser.add_lightning_class_args(RichProgressBar, "progress_bar")
        parser.add_lightning_class_args(LearningRateMonitor, "lr_monitor")
        parser.set_defaults({"lr_monitor.logging_interval": "step"})


    def before_instantiate_classes(self) -> None:
        # plug-in names and options are checked here, so a typo gives the registry's
        # message instead of jsonargparse's nested union error
        model = self.config.get("model")
        class_path = model.get("class_path") if model is not None else None
        if class_path:
            module, _, name = class_path.rpartition(".")
            model_class = getattr(importlib.import_module(module), name, None)
            check = getattr(model_class, "check_config", None)
            if check is not None:
                check(dict(model.get("init_args") or {}))


def build_cli(args: list[str] | None = None) -> AffordflowCLI:
    """Parse `args` (default: sys.argv) and instantiate model, data and trainer."""
    _wandb_mode_default()
    name = _config_name(list(sys.argv[1:] if args is None else args))
    trainer_defaults = {
        "default_root_dir": "outputs",
        "logger": [
            # first logger decides the run folder: outputs/<name>/version_N
            {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": "outputs", "name": name}},
            {"class_path": "lightning.pytorch.loggers.WandbLogger",
             "init_args": {"save_dir": "outputs", "project": "affordflow", "name": name}},
        ],
    }
    return AffordflowCLI(
        subclass_mode_model=True,
        subclass_mode_data=True,
        run=False,
        args=args,
        trainer_defaults=trainer_defaults,
        parser_kwargs={"allow_abbrev": False, "description": __doc__.split("\n\n")[0]},
        save_config_kwargs={"overwrite": False},
    )


def main(args: list[str] | None = None) -> AffordflowCLI:
    cli = build_cli(args)
    cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=cli.config.get("ckpt_path"))
    return cli


if __name__ == "__main__":
    main()
