import os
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
PUSHT_ZARR = Path(
    os.environ.get("AFFORDFLOW_PUSHT_ZARR", REPO.parent / "shared" / "data" / "pusht" / "pusht_cchi_v7_replay.zarr")
)


@pytest.fixture(scope="session")
def pusht_zarr() -> Path:
    if not PUSHT_ZARR.exists():
        pytest.fail(f"the real Push-T dataset is missing at {PUSHT_ZARR}; set AFFORDFLOW_PUSHT_ZARR")
    return PUSHT_ZARR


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
