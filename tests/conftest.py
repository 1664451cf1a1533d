import importlib.util
import os
import sys
from pathlib import Path

import pytest
import torch
# torchvision pulls in torch._dynamo -> triton, whose LLVM-carrying extension segfaults on
# load once a Mesa EGL context (MuJoCo rendering) exists in the process; load it first.
# Training code imports it before any env is built, so only test order can trip this.
import torchvision  # noqa: F401

# tests never need the network or a wandb account
os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("MUJOCO_GL", "egl")
# tiny models on a busy 2-core machine run far faster single-threaded
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
# the first 8 of the 206 real Push-T demonstrations (763 KB, made by tests/data/make_pusht_slice.py)
PUSHT_SLICE = REPO / "tests" / "data" / "pusht_slice.zarr"
PUSHT_ZARR_FULL = Path(
    os.environ.get("AFFORDFLOW_PUSHT_ZARR", REPO.parent / "shared" / "data" / "pusht" / "pusht_cchi_v7_replay.zarr")
)


@pytest.fixture(scope="session")
def pusht_zarr() -> Path:
    """The committed slice of the real Push-T demonstrations: every test that does not need all 206."""
    return PUSHT_SLICE


@pytest.fixture(scope="session")
def pusht_zarr_full() -> Path:
    """The whole real dataset; tests that need it skip on a machine without it."""
    if not PUSHT_ZARR_FULL.exists():
        pytest.skip(f"the full Push-T dataset is not at {PUSHT_ZARR_FULL} (set AFFORDFLOW_PUSHT_ZARR)")
    return PUSHT_ZARR_FULL


@pytest.fixture(scope="session")
def load_benchmark():
    """load_benchmark("adl_pipeline") -> the module benchmarks/adl_pipeline.py (the scripts are
    not a package; some import their siblings, hence benchmarks/ on sys.path)."""
    folder = str(REPO / "benchmarks")
    if folder not in sys.path:
        sys.path.insert(0, folder)

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="session")
def tiny_affordance_checkpoint():
    """tiny_affordance_checkpoint(data_dir) -> last.ckpt of the tiny PT-deep trained 2 steps at
    48 px on a generated 6-scene ADL dataset (under outputs/ of the current directory): an
    affordance model whose maps the 96-px policies must resize."""
    from affordflow.fit import main as fit

    def train(data_dir: Path) -> Path:
        module = fit(["--config", str(REPO / "configs" / "adl_affordance_pt_deep_tiny.yaml"), "--trainer.max_steps=2",
                      "--trainer.callbacks=[]", "--progress_bar.refresh_rate=0", "--trainer.max_epochs=-1",
                      "--trainer.limit_val_batches=1", "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
                      "--trainer.logger.save_dir=outputs", f"--data.init_args.data_dir={data_dir}",
                      "--data.init_args.num_scenes=6", "--data.init_args.image_size=48",
                      "--data.init_args.batch_size=4", "--data.init_args.num_workers=0"])
        return Path(module.trainer.log_dir) / "checkpoints" / "last.ckpt"

    return train


@pytest.fixture(scope="session")
def adl_cache(tmp_path_factory) -> Path:
    """One cache folder for the embedded ADL datasets of this test session."""
    path = tmp_path_factory.mktemp("affordflow_cache")
    os.environ["AFFORDFLOW_CACHE"] = str(path)
    return path


# simulator envs are expensive to build: one per test module, closed afterwards
@pytest.fixture(scope="module")
def lift():
    from affordflow.envs.robosuite_envs import LiftEnv

    env = LiftEnv(render_size=64)
    yield env
    env.close()


@pytest.fixture(scope="module")
def transport():
    from affordflow.envs.robosuite_envs import TransportEnv

    env = TransportEnv(render_size=64)
    yield env
    env.close()


@pytest.fixture(scope="module")
def kitchen():
    from affordflow.envs.kitchen import KitchenEnv

    env = KitchenEnv(render_size=64)
    yield env
    env.close()
