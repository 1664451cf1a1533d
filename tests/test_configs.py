"""Every shipped experiment parses, instantiates and runs a fast_dev_run-sized fit on CPU.

The shipped experiments are the `python -m affordflow.fit --config ...` command lines in
the header comments of the files in configs/ (a base alone, or a base followed by its
deltas), so the commands a reader copies from a config are the ones tested. Every config
file must appear in at least one of them. Real-size configs are shrunk with tiny overrides
(network widths, batch size, number of episodes/scenes); everything else, callbacks
included, is used as is.
"""

import json
import os
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from affordflow.fit import main, run_name
from affordflow.registry import NETWORKS

REPO = Path(__file__).resolve().parents[1]
ADL_SIZE, ADL_SCENES = 64, 5
CONFIGS = sorted((REPO / "configs").rglob("*.yaml"))
POLICY_CLASSES = ("affordflow.policies.Policy", "affordflow.policies.reflow.ReflowPolicy")
TEACHER_CHAIN = ("configs/pusht/lowdim.yaml", "configs/pusht/lowdim_cpu.yaml")
COMMAND = re.compile(r"python -m affordflow\.fit((?: --config \S+\.yaml)+)")



def shipped_chains() -> list[tuple[str, ...]]:
    chains = []
    for path in CONFIGS:
        for line in path.read_text().splitlines():
            if not line.startswith("#"):
                break
            for match in COMMAND.finditer(line):
                chain = tuple(match.group(1).split()[1::2])
                if chain not in chains:
                    chains.append(chain)
    return chains


CHAINS = shipped_chains()


def merged(chain: tuple[str, ...]) -> dict:
    """The chain's YAML files merged the way the CLI merges them (later files win)."""

    def merge(a: dict, b: dict) -> dict:
        out = dict(a)
        for key, value in b.items():
            out[key] = merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
        return out

    config: dict = {}
    for name in chain:
        config = merge(config, yaml.safe_load((REPO / name).read_text()) or {})
    return config


def tiny_overrides(config: dict) -> list[str]:
    model, data = config.get("model", {}), config.get("data", {})
    model_args, data_args = model.get("init_args", {}), data.get("init_args", {})
    out = []
    if model.get("class_path") in POLICY_CLASSES:
        small = NETWORKS.get(model_args.get("network", "unet1d")).SMALL_OPTIONS
        out.append(f"--model.init_args.network_kwargs={json.dumps(small)}")
    if "batch_size" in data_args:
        out.append("--data.init_args.batch_size=2")
    if "num_workers" in data_args:
        out.append("--data.init_args.num_workers=0")
    if data.get("class_path") == "affordflow.datamodules.pusht.PushTDataModule":
        out.append("--data.init_args.max_episodes=3")
    if model.get("class_path") == "affordflow.peft.AffordanceModule":
        # tiny ViT/text/decoder widths, no weight download
        out += ["--model.init_args.model_size=tiny", "--model.init_args.pretrained=false"]
    if str(data.get("class_path", "")).startswith("affordflow.datamodules.adl."):
        # a few small scenes, generated once per session into the test cache
        out += [f"--data.init_args.image_size={ADL_SIZE}", f"--data.init_args.num_scenes={ADL_SCENES}",
                "--data.init_args.data_dir=null"]
    return out


SIM_DATAMODULES = ("affordflow.datamodules.robomimic.RobomimicDataModule",
                   "affordflow.datamodules.kitchen.KitchenDataModule")
# per-step observation sizes of the simulated benchmarks' demonstration files
SIM_OBS = {
    "object": 41, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2,
    "robot1_eef_pos": 3, "robot1_eef_quat": 4, "robot1_gripper_qpos": 2, "robot_qpos": 9, "object_qpos": 21,
}
SIM_ACTIONS = {"transport": 14, "lift": 7, "kitchen": 9}


def write_sim_data(config: dict, root: Path) -> None:
    """Small demonstrations at a Kitchen/Transport/Lift config's data path (relative to
    `root`), in its format, with its observation keys."""
    data_args = config["data"]["init_args"]
    env = config["trainer"]["callbacks"][0]["init_args"]["env"]
    obs_sizes = dict(SIM_OBS, object=10 if env == "lift" else 41)
    action_dim = SIM_ACTIONS[env]
    path = root / data_args["path"]
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    lengths = (40, 35, 50)
    if path.suffix == ".hdf5":  # robomimic layout
        with h5py.File(path, "w") as f:
            for i, n in enumerate(lengths):
                for key in data_args["obs_keys"]:
                    f.create_dataset(f"data/demo_{i}/obs/{key}", data=rng.normal(size=(n, obs_sizes[key])).astype(np.float32))
                f.create_dataset(f"data/demo_{i}/actions", data=rng.uniform(-1, 1, (n, action_dim)).astype(np.float32))
    else:  # Diffusion Policy kitchen arrays
        path.mkdir(parents=True, exist_ok=True)
        longest = max(lengths)
        np.save(path / "observations_seq.npy", rng.normal(size=(len(lengths), longest, 60)))
        np.save(path / "actions_seq.npy", rng.uniform(-1, 1, (len(lengths), longest, action_dim)))
        np.save(path / "existence_mask.npy", (np.arange(longest)[None] < np.array(lengths)[:, None]).astype(float))


@pytest.fixture(scope="session")
def tiny_affordance_ckpt(tmp_path_factory, adl_cache) -> Path:
    """A tiny trained affordance checkpoint, for configs that read predicted heatmaps."""
    out = tmp_path_factory.mktemp("affordance")
    cli = main(["--config", str(REPO / "configs" / "adl_affordance_pt_deep_tiny.yaml"), "--trainer.max_steps=1",
                "--trainer.limit_val_batches=0", "--trainer.callbacks=[]", "--progress_bar.refresh_rate=0",
                "--trainer.logger=lightning.pytorch.loggers.CSVLogger", f"--trainer.logger.save_dir={out}",
                f"--data.init_args.num_scenes={ADL_SCENES}", "--data.init_args.image_size=32",
                "--data.init_args.batch_size=2"])
    return Path(cli.trainer.log_dir) / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="session")
def tiny_pusht_flow_ckpt(tmp_path_factory, pusht_zarr) -> Path:
    """A tiny trained Push-T flow policy, the teacher of the reflow config."""
    out = tmp_path_factory.mktemp("teacher")
    before = os.environ.get("AFFORDFLOW_PUSHT_ZARR")
    os.environ["AFFORDFLOW_PUSHT_ZARR"] = str(pusht_zarr)
    try:
        cli = main([*(arg for name in TEACHER_CHAIN for arg in ("--config", str(REPO / name))),
                    "--trainer.max_steps=1", "--trainer.limit_val_batches=0", "--trainer.callbacks=[]",
                    "--progress_bar.refresh_rate=0", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
                    f"--trainer.logger.save_dir={out}", *tiny_overrides(merged(TEACHER_CHAIN))])
    finally:
        if before is None:
            os.environ.pop("AFFORDFLOW_PUSHT_ZARR")
        else:
            os.environ["AFFORDFLOW_PUSHT_ZARR"] = before
    return Path(cli.trainer.log_dir) / "checkpoints" / "last.ckpt"


@pytest.mark.parametrize("chain", CHAINS, ids=["+".join(run_name(c) for c in chain) for chain in CHAINS])
def test_shipped_experiment_runs(chain, tmp_path, monkeypatch, pusht_zarr, adl_cache, request):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("AFFORDFLOW_PUSHT_ZARR", str(pusht_zarr))
    config = merged(chain)
    if config.get("data", {}).get("class_path") in SIM_DATAMODULES:
        write_sim_data(config, tmp_path)
    args = [arg for name in chain for arg in ("--config", str(REPO / name))]
    for key in ("heatmap_source", "val_heatmap_source"):  # a checkpoint a real run would have trained first
        if str(config.get("data", {}).get("init_args", {}).get(key, "")).endswith(".ckpt"):
            args.append(f"--data.init_args.{key}={request.getfixturevalue('tiny_affordance_ckpt')}")
    if config.get("model", {}).get("class_path") == "affordflow.policies.reflow.ReflowPolicy":
        args.append(f"--model.init_args.teacher_checkpoint={request.getfixturevalue('tiny_pusht_flow_ckpt')}")
    cli = main([
        *args, "--trainer.fast_dev_run=1", "--progress_bar.refresh_rate=0",
        "--trainer.logger=lightning.pytorch.loggers.CSVLogger", "--trainer.logger.save_dir=outputs",
        *tiny_overrides(config),
    ])
    assert cli.trainer.global_step == 1
    for name in getattr(cli.model, "DATA_LINKS", ()):  # the data is the one source of these
        value = getattr(cli.datamodule, name)
        assert cli.model.hparams[name] == value, f"model {name} {cli.model.hparams[name]} != data {value}"
    assert cli.model.hparams, "the model must save its hyperparameters so a checkpoint alone rebuilds it"


def test_every_config_is_documented_and_shipped():
    used = {name for chain in CHAINS for name in chain}
    for path in CONFIGS:
        first = path.read_text().lstrip().splitlines()[0]
        assert first.startswith("#"), f"{path.name} should open with a comment saying what it trains"
        name = str(path.relative_to(REPO))
        assert name in used, f"{name} is in no `python -m affordflow.fit --config ...` line of a config header"


def test_no_config_restates_what_the_data_provides():
    for path in CONFIGS:
        model_args = (yaml.safe_load(path.read_text()).get("model") or {}).get("init_args") or {}
        restated = sorted(set(model_args) & {"shapes", "action_dim", "n_obs_steps", "horizon", "n_action_steps",
                                             "image_size"})
        assert not restated, f"{path.name} sets model {restated}, which come from the data"
