"""Every YAML in configs/ parses, instantiates and runs a fast_dev_run-sized fit on CPU.

Real-size configs are shrunk with tiny overrides (network widths, batch size, number of
episodes/scenes); everything else about the config, callbacks included, is used as is.
"""

from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from affordflow.fit import main

ADL_SIZE, ADL_SCENES = 64, 5
CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))

TINY_NETWORKS = {
    "unet1d": "{down_dims: [16, 32], time_embed_dim: 16}",
    "transformer": "{n_layer: 1, n_head: 2, n_emb: 16}",
}


def tiny_overrides(config: dict) -> list[str]:
    model, data = config.get("model", {}), config.get("data", {})
    model_args, data_args = model.get("init_args", {}), data.get("init_args", {})
    out = []
    if model.get("class_path") == "affordflow.policies.Policy":
        out.append(f"--model.init_args.network_kwargs={TINY_NETWORKS[model_args.get('network', 'unet1d')]}")
    if "batch_size" in data_args:
        out.append("--data.init_args.batch_size=2")
    if "num_workers" in data_args:
        out.append("--data.init_args.num_workers=0")
    if data.get("class_path") == "affordflow.datamodules.pusht.PushTDataModule":
        out.append("--data.init_args.max_episodes=3")
    if model.get("class_path") == "affordflow.peft.AffordanceModule":
        # tiny ViT/text/decoder widths, no weight download
        out += ["--model.init_args.model_size=tiny", "--model.init_args.pretrained=false",
                f"--model.init_args.image_size={ADL_SIZE}", f"--data.init_args.image_size={ADL_SIZE}",
                f"--data.init_args.num_scenes={ADL_SCENES}"]
    if data.get("class_path") == "affordflow.datamodules.adl.ADLPolicyDataModule":
        # a few small scenes, generated once per session into the test cache
        shapes = dict(model_args["shapes"])
        shapes["image"] = [shapes["image"][0], ADL_SIZE, ADL_SIZE]
        out += [f"--data.init_args.image_size={ADL_SIZE}", f"--data.init_args.num_scenes={ADL_SCENES}",
                f"--model.init_args.shapes={shapes}"]
    return out


SIM_DATAMODULES = ("affordflow.datamodules.robomimic.RobomimicDataModule",
                   "affordflow.datamodules.kitchen.KitchenDataModule")


def write_sim_data(config: dict, root: Path) -> None:
    """Small demonstrations at a Kitchen/Transport/Lift config's data path (relative to
    `root`), in its format, with the observation keys and sizes of model.init_args.shapes."""
    shapes = config["model"]["init_args"]["shapes"]
    action_dim = config["model"]["init_args"]["action_dim"]
    path = root / config["data"]["init_args"]["path"]
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    lengths = (40, 35, 50)
    if path.suffix == ".hdf5":  # robomimic layout
        with h5py.File(path, "w") as f:
            for i, n in enumerate(lengths):
                for key, shape in shapes.items():
                    f.create_dataset(f"data/demo_{i}/obs/{key}", data=rng.normal(size=(n, *shape)).astype(np.float32))
                f.create_dataset(f"data/demo_{i}/actions", data=rng.uniform(-1, 1, (n, action_dim)).astype(np.float32))
    else:  # Diffusion Policy kitchen arrays
        path.mkdir(parents=True, exist_ok=True)
        longest = max(lengths)
        np.save(path / "observations_seq.npy", rng.normal(size=(len(lengths), longest, 60)))
        np.save(path / "actions_seq.npy", rng.uniform(-1, 1, (len(lengths), longest, action_dim)))
        np.save(path / "existence_mask.npy", (np.arange(longest)[None] < np.array(lengths)[:, None]).astype(float))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_config_runs(path, tmp_path, monkeypatch, pusht_zarr, adl_cache):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("AFFORDFLOW_PUSHT_ZARR", str(pusht_zarr))
    config = yaml.safe_load(path.read_text())
    if config.get("data", {}).get("class_path") in SIM_DATAMODULES:
        write_sim_data(config, tmp_path)
    cli = main([
        "--config", str(path), "--trainer.fast_dev_run=1", "--progress_bar.refresh_rate=0",
        "--trainer.logger=lightning.pytorch.loggers.CSVLogger", "--trainer.logger.save_dir=outputs",
        *tiny_overrides(config),
    ])
    assert cli.trainer.global_step == 1
    if hasattr(cli.datamodule, "shapes") and "shapes" in config["model"]["init_args"]:
        expected = {k: tuple(v) for k, v in cli.model.hparams.shapes.items()}
        assert {k: tuple(v) for k, v in cli.datamodule.shapes.items()} == expected
    assert cli.model.hparams, "the model must save its hyperparameters so a checkpoint alone rebuilds it"


def test_every_config_is_documented():
    for path in CONFIGS:
        first = path.read_text().lstrip().splitlines()[0]
        assert first.startswith("#"), f"{path.name} should open with a comment saying what it trains"
