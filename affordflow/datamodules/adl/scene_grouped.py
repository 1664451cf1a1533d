"""A training order that keeps each scene's tasks together in a batch.

An affordance model's image-only computation (the image-guided head's pixel net,
peft/upsample.py) runs once per distinct image of a batch. With a plain shuffle a batch of 32
(scene, task) items holds ~32 different scenes; with this order it holds batch_size / n_tasks
whole scenes, so the pixel net runs on that many images and each of them is supervised by
every task (as the convolutional bound of benchmarks/affordance_cnn_bound.py is).
"""

from __future__ import annotations

from collections import defaultdict

import torch

from affordflow.datamodules.sequence import ResumableRandomSampler


class SceneGroupedSampler(ResumableRandomSampler):
    """Every epoch: the scenes in a shuffled order, each scene's items next to each other in a
    shuffled order of their own; seeded by (seed, epoch) like ResumableRandomSampler."""

    def __init__(self, items: list[tuple[int, int]], seed: int = 0):
        super().__init__(items, seed)
        groups: dict[int, list[int]] = defaultdict(list)
        for index, (scene, _task) in enumerate(items):
            groups[scene].append(index)
        self.groups = [torch.tensor(g) for g in groups.values()]

    def __iter__(self):
        generator = torch.Generator()
        generator.manual_seed((self.seed * 1_000_003 + self.epoch) % 2**63)
        order = [g[torch.randperm(len(g), generator=generator)] for g in self.groups]
        order = torch.cat([order[i] for i in torch.randperm(len(order), generator=generator).tolist()])
        skip, self._skip = self._skip, 0
        yield from order[skip:].tolist()
