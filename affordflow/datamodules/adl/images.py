"""Images only, one per scene: the data for self-supervised backbone pretraining (MAE).

The split is the affordance datamodule's (same `data_dir`, `num_scenes`, `seed`,
`val_fraction`), so a backbone pretrained here never sees the scenes that the
affordance models are evaluated on. Batch: {"image": (B, 3, S, S) in [0, 1]}; training
images are flipped left-right with probability `flip_probability`.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from affordflow.datamodules.adl.datamodules import ADLScenes, _ADLDataModule


class ADLImagesDataset(Dataset):
    def __init__(self, scenes: ADLScenes, scene_ids: list[int], flip_probability: float):
        self.scenes, self.scene_ids, self.flip_probability = scenes, scene_ids, flip_probability

    def __len__(self) -> int:
        return len(self.scene_ids)

    def __getitem__(self, index: int) -> dict:
        image = self.scenes.rgb(self.scene_ids[index])
        if self.flip_probability > 0 and torch.rand(()) < self.flip_probability:
            image = image.flip(-1)
        return {"image": image}


class ADLImagesDataModule(_ADLDataModule):
    """RGB renders of ADL scenes without labels (for `affordflow.pretrain.MAEPretrainModule`)."""

    def __init__(
        self,
        data_dir: str | None = None,
        num_scenes: int | None = None,
        seed: int = 0,
        image_size: int = 128,
        batch_size: int = 64,
        num_workers: int = 0,
        val_fraction: float = 0.2,
        train_fraction: float = 1.0,
        flip_probability: float = 0.5,
    ):
        super().__init__(data_dir, num_scenes, seed, image_size, batch_size, num_workers, val_fraction, train_fraction)
        if not 0.0 <= flip_probability <= 1.0:
            raise ValueError(f"flip_probability must be in [0, 1], got {flip_probability}")
        self.flip_probability = flip_probability

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is not None:
            return
        super().setup(stage)
        # the validation images are not flipped, so validation losses compare across epochs
        self.val_set.flip_probability = 0.0

    def make_dataset(self, scenes: ADLScenes, items: list[tuple[int, int]]) -> Dataset:
        scene_ids = sorted({scene for scene, _ in items})
        return ADLImagesDataset(scenes, scene_ids, self.flip_probability)
