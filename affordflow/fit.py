"""Train anything in affordflow from YAML files.

    python -m affordflow.fit --config configs/adl_flow.yaml [--trainer.max_epochs=10] [--ckpt_path last.ckpt]
    python -m affordflow.fit --config configs/pusht/lowdim.yaml --config configs/pusht/ddpm.yaml

LightningCLI in subclass mode (the YAML names `model.class_path` and `data.class_path`)
with `run=False`: there is no `fit` subcommand to type. Several `--config` files compose
an experiment: a base, then small deltas; a later file overrides an earlier one, and the
run is named after the last (`configs/pusht/ddpm.yaml` -> `pusht_ddpm`).

The data is the one source of shapes and windows: a model class lists in `DATA_LINKS`
the constructor arguments it takes from the datamodule (a Policy takes `shapes`,
`action_dim`, `n_obs_steps`, `horizon`, `n_action_steps`; an AffordanceModule its
`image_size`), and LightningCLI's `link_arguments` fills them when the classes are
instantiated, so a config writes each of them once, under `data`.

Every run writes to `<trainer.default_root_dir>/<run name>/version_N/`: the resolved
`config.yaml`, `metrics.csv`, `checkpoints/last.ckpt` (saved every
`checkpoint.every_n_train_steps` optimizer steps and at the end, so a killed run resumes
from minutes ago with `--ckpt_path`), videos and plots; wandb logs to the same folder
(offline when no wandb account is configured; `wandb sync` uploads later). A
`--trainer.fast_dev_run` writes no checkpoint, and a run that fails before its first
training step leaves no version folder behind. Bad input is one line and exit code 2
(affordflow/errors.py).
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
from pathlib import Path

import yaml
from lightning.pytorch import LightningModule
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, RichProgressBar
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from affordflow.checkpoints import read_checkpoint
from affordflow.errors import UserError, run_cli
from affordflow.nn import conv_kernel

# optimizer steps between checkpoints (last.ckpt is overwritten each time, and written at the end)
CHECKPOINT_EVERY_N_TRAIN_STEPS = 500


def _config_files(args: list[str]) -> list[str]:
    files = []
    for i, arg in enumerate(args):
        if arg == "--config" and i + 1 < len(args):
            files.append(args[i + 1])
        elif arg.startswith("--config="):
            files.append(arg.split("=", 1)[1])
    return files


def run_name(config_path: str) -> str:
    """`configs/adl_flow.yaml` -> `adl_flow`, `configs/pusht/ddpm.yaml` -> `pusht_ddpm`, and
    a saved `outputs/NAME/version_N/config.yaml` -> `NAME` (a rerun joins its own runs)."""
    path = Path(config_path)
    if path.stem == "config" and path.parent.name.startswith("version_"):
        return path.parent.parent.name
    if path.parent.name and path.parent.name != "configs" and path.parent.parent.name == "configs":
        return f"{path.parent.name}_{path.stem}"
    return path.stem


def _config_name(args: list[str]) -> str:
    """Run name from the last --config file, so runs of different experiments do not mix."""
    files = _config_files(args)
    return run_name(files[-1]) if files else "run"


def _model_class(args: list[str]) -> type | None:
    """The model class the arguments select, or None when none is named: of the
    `model.class_path`s of the --config files and `--model` / `--model.class_path` options,
    the most general one that every other named class subclasses (a delta config may
    narrow the base's Policy to a subclass such as ReflowPolicy); else the last one named."""
    paths = []
    for i, arg in enumerate(args):
        value = None
        if arg in ("--config", "--model", "--model.class_path") and i + 1 < len(args):
            value = args[i + 1]
        elif arg.startswith(("--config=", "--model=", "--model.class_path=")):
            value = arg.split("=", 1)[1]
        if value is None:
            continue
        if arg.startswith("--config"):
            try:
                config = yaml.safe_load(Path(value).read_text()) or {}
            except (OSError, yaml.YAMLError):
                continue  # jsonargparse reports the unreadable file itself
            model = config.get("model") if isinstance(config, dict) else None
            if isinstance(model, dict) and model.get("class_path"):
                paths.append(model["class_path"])
            elif isinstance(model, str):
                paths.append(model)
        else:
            paths.append(value)
    classes = [cls for cls in map(_import_model_class, paths) if cls is not None]
    if not classes:
        return None
    for candidate in classes:
        if all(issubclass(cls, candidate) for cls in classes):
            return candidate
    return classes[-1]  # unrelated classes: jsonargparse reports the conflict


def _import_model_class(class_path: str) -> type | None:
    if not class_path or "." not in class_path:
        return None
    module, _, name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name, None)
    except ImportError:
        return None  # jsonargparse gives the error with the valid choices
    return cls if isinstance(cls, type) and issubclass(cls, LightningModule) else None


def _wandb_mode_default() -> None:
    """Offline wandb when the user has no account configured, instead of a login prompt."""
    if os.environ.get("WANDB_MODE") or os.environ.get("WANDB_API_KEY"):
        return
    netrc = Path.home() / ".netrc"
    if not (netrc.exists() and "api.wandb.ai" in netrc.read_text(errors="ignore")):
        os.environ["WANDB_MODE"] = "offline"


def _data_attribute(name: str):
    def read(datamodule):
        if not hasattr(datamodule, name):
            raise TypeError(
                f"{type(datamodule).__name__} does not provide `{name}`, which the model takes from its data; "
                "pick a datamodule made for this model"
            )
        return getattr(datamodule, name)

    return read


class AffordflowCLI(LightningCLI):
    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_argument("--ckpt_path", type=str | None, default=None,
                            help="checkpoint to resume from (e.g. .../checkpoints/last.ckpt)")
        # always-on callbacks, configurable under their own keys
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults({"checkpoint.save_last": True, "checkpoint.save_top_k": 0,
                             "checkpoint.every_n_train_steps": CHECKPOINT_EVERY_N_TRAIN_STEPS})
        parser.add_lightning_class_args(RichProgressBar, "progress_bar")
        parser.add_lightning_class_args(LearningRateMonitor, "lr_monitor")
        parser.set_defaults({"lr_monitor.logging_interval": "step"})
        # the datamodule is the one source of what the model takes from its data
        for name in getattr(self.model_class, "DATA_LINKS", ()):
            parser.link_arguments("data", f"model.init_args.{name}", compute_fn=_data_attribute(name),
                                  apply_on="instantiate")

    def before_instantiate_classes(self) -> None:
        # plug-in names and options are checked here, so a typo gives the registry's
        # message instead of jsonargparse's nested union error
        model = self.config.get("model")
        check = getattr(self.model_class, "check_config", None)
        if check is not None and model is not None:
            check(dict(model.get("init_args") or {}))


def build_cli(args: list[str] | None = None) -> AffordflowCLI:
    """Parse `args` (default: sys.argv) and instantiate model, data and trainer."""
    conv_kernel.setting()  # a bad AFFORDFLOW_CONV1D fails here, before anything is written
    _wandb_mode_default()
    argv = list(sys.argv[1:] if args is None else args)
    name = _config_name(argv)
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
        model_class=_model_class(argv),
        subclass_mode_model=True,
        subclass_mode_data=True,
        run=False,
        args=args,
        trainer_defaults=trainer_defaults,
        # exit_on_error=False: a parse error is raised, and run_cli prints it as one line
        parser_kwargs={"allow_abbrev": False, "exit_on_error": False, "description": __doc__.split("\n\n")[0]},
        save_config_kwargs={"overwrite": False},
    )


def check_resume(ckpt_path: str, model: LightningModule) -> None:
    """A checkpoint to resume from must be of this model's kind and fit its data."""
    checkpoint = read_checkpoint(ckpt_path, expect=type(model))
    saved = checkpoint["hyper_parameters"]
    differ = [f"{name}: checkpoint {saved.get(name)!r} vs data {model.hparams[name]!r}"
              for name in getattr(model, "DATA_LINKS", ())
              if name in saved and _plain(saved[name]) != _plain(model.hparams[name])]
    if differ:
        raise UserError(f"cannot resume from {ckpt_path}: it was trained on other data ({'; '.join(differ)})")


def _plain(value):
    """Shapes as nested lists, so (18,) from a datamodule equals [18] from a checkpoint."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def main(args: list[str] | None = None) -> AffordflowCLI:
    cli = build_cli(args)
    trainer = cli.trainer
    if trainer.fast_dev_run:  # a smoke run: nothing to keep, so nothing is written
        trainer.callbacks = [c for c in trainer.callbacks if not isinstance(c, ModelCheckpoint)]
    ckpt_path = cli.config.get("ckpt_path")
    if ckpt_path:
        check_resume(ckpt_path, cli.model)
    run_dir = Path(trainer.log_dir) if trainer.log_dir else None
    existed = run_dir is not None and run_dir.exists()
    try:
        trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=ckpt_path)
    except BaseException:
        # a run that failed before its first step leaves no empty version folder behind;
        # anything older or holding a checkpoint is never touched
        if run_dir is not None and not existed and trainer.global_step == 0 and run_dir.is_dir() \
                and not any(run_dir.rglob("*.ckpt")):
            shutil.rmtree(run_dir, ignore_errors=True)
        raise
    return cli


def entry(argv: list[str] | None = None) -> int:
    """`python -m affordflow.fit` / `affordflow-fit`: user errors as one line, exit code 2."""
    return run_cli(main, argv, prog="affordflow.fit")


if __name__ == "__main__":
    sys.exit(entry())
