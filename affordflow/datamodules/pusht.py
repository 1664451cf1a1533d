"""Push-T demonstrations in Diffusion Policy's zarr format.

    data/action     (N, 2)          target agent position, pixels of the 512x512 world
    data/state      (N, 5)          agent x, y, block x, y, block angle
    data/keypoint   (N, 9, 2)       block keypoints
    data/img        (N, 96, 96, 3)  rendered frames, 0-255
    meta/episode_ends (E,)          exclusive end index of each episode

Observation variants:
    keypoint: {"keypoint": (18,), "agent_pos": (2,)}   (low-dim, as DP's lowdim policy)
    image:    {"image": (3, 96, 96) in [0, 1], "agent_pos": (2,)}
"""

from __future__ import annotations

import os
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from affordflow.registry import DATAMODULES

from .sequence import WindowedDataset, split_episodes

DOWNLOAD_URL = "https://diffusion-policy.cs.columbia.edu/data/training/pusht.zip"
ZARR_NAME = "pusht_cchi_v7_replay.zarr"
OBS_TYPES = ("keypoint", "image")


def default_zarr_path() -> Path:
    """$AFFORDFLOW_PUSHT_ZARR, else the shared data folder next to the project root."""
    if os.environ.get("AFFORDFLOW_PUSHT_ZARR"):
        return Path(os.environ["AFFORDFLOW_PUSHT_ZARR"])
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pusht" / ZARR_NAME


def load_pusht_zarr(path: str | Path, obs_type: str, max_episodes: int | None = None) -> tuple[dict, np.ndarray]:
    """Arrays by key (images as uint8 HWC) and episode_ends, for the first `max_episodes`."""
    import zarr

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"Push-T dataset not found at {path}. Download {DOWNLOAD_URL}, unzip it, and pass "
            f"data.init_args.zarr_path=<dir>/pusht/{ZARR_NAME} (or set AFFORDFLOW_PUSHT_ZARR)"
        )
    try:
        root = zarr.open(str(path), mode="r")
        episode_ends = np.asarray(root["meta/episode_ends"][:], dtype=np.int64)
        if max_episodes is not None:
            episode_ends = episode_ends[:max_episodes]
        n = int(episode_ends[-1])
        state = np.asarray(root["data/state"][:n], dtype=np.float32)
        arrays = {"agent_pos": state[:, :2], "action": np.asarray(root["data/action"][:n], dtype=np.float32)}
        if obs_type == "keypoint":
            arrays["keypoint"] = np.asarray(root["data/keypoint"][:n], dtype=np.float32).reshape(n, -1)
        else:
            images = root["data/img"]
            # stored as float 0-255; keep uint8 in memory (4x smaller), read chunk by chunk
            arrays["image"] = np.concatenate(
                [np.asarray(images[i : min(i + 2048, n)]).clip(0, 255).astype(np.uint8) for i in range(0, n, 2048)]
            )
    except (KeyError, ValueError, OSError) as error:
        raise ValueError(
            f"{path} is not a readable Push-T zarr (expected data/{{state,action,keypoint,img}} and "
            f"meta/episode_ends): {error}"
        ) from error
    for key, values in arrays.items():
        if len(values) != n:
            raise ValueError(f"{path}: data/{key} has {len(values)} rows but episode_ends says {n}")
        if values.dtype != np.uint8 and not np.isfinite(values).all():
            raise ValueError(f"{path}: data for {key!r} contains NaN or inf")
    return arrays, episode_ends


@DATAMODULES.register("pusht")
class PushTDataModule(L.LightningDataModule):
    def __init__(
        self,
        zarr_path: str | None = None,
        obs_type: str = "keypoint",
        n_obs_steps: int = 2,
        horizon: int = 16,
        n_action_steps: int = 8,
        batch_size: int = 256,
        val_ratio: float = 0.02,
        max_train_episodes: int | None = None,
        max_episodes: int | None = None,
        seed: int = 42,
        num_workers: int = 0,
    ):
        super().__init__()
        if obs_type not in OBS_TYPES:
            raise ValueError(f"pusht: unknown obs_type {obs_type!r}; choose one of {OBS_TYPES}")
        self.zarr_path = Path(zarr_path) if zarr_path else default_zarr_path()
        self.obs_type = obs_type
        self.n_obs_steps, self.horizon, self.n_action_steps = n_obs_steps, horizon, n_action_steps
        self.batch_size, self.num_workers = batch_size, num_workers
        self.val_ratio, self.max_train_episodes, self.max_episodes = val_ratio, max_train_episodes, max_episodes
        self.seed = seed
        self.obs_keys = ["keypoint", "agent_pos"] if obs_type == "keypoint" else ["image", "agent_pos"]
        self.shapes = {"keypoint": (18,), "agent_pos": (2,)} if obs_type == "keypoint" else {
            "image": (3, 96, 96), "agent_pos": (2,)}
        self.action_dim = 2
        self._loaded = False

    def setup(self, stage: str | None = None) -> None:
        if self._loaded:
            return
        self.arrays, self.episode_ends = load_pusht_zarr(self.zarr_path, self.obs_type, self.max_episodes)
        self.train_mask, self.val_mask = split_episodes(
            len(self.episode_ends), self.val_ratio, self.seed, self.max_train_episodes
        )
        windows = dict(
            arrays=self.arrays, episode_ends=self.episode_ends, obs_keys=self.obs_keys, action_key="action",
            n_obs_steps=self.n_obs_steps, horizon=self.horizon, n_action_steps=self.n_action_steps,
        )
        self.train_set = WindowedDataset(episode_mask=self.train_mask, **windows)
        self.val_set = WindowedDataset(episode_mask=self.val_mask, **windows)
        self._loaded = True

    def episode_slices(self, mask: np.ndarray) -> list[slice]:
        starts = np.concatenate([[0], self.episode_ends[:-1]])
        return [slice(int(s), int(e)) for s, e, keep in zip(starts, self.episode_ends, mask) if keep]

    def get_normalizer_data(self) -> dict[str, torch.Tensor]:
        self.setup()
        rows = np.concatenate([np.arange(s.start, s.stop) for s in self.episode_slices(self.train_mask)])
        keys = [k for k in self.obs_keys if len(self.shapes[k]) == 1] + ["action"]
        return {key: torch.from_numpy(self.arrays[key][rows]) for key in keys}

    def _loader(self, dataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            dataset, batch_size=self.batch_size, shuffle=shuffle, num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0, drop_last=False,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)
