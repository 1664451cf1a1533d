"""Exponential moving average of model weights with Diffusion Policy's power schedule.

decay(step) = 1 - (1 + step / inv_gamma) ** -power, clamped to [min_decay, max_decay]:
early in training the average follows the model closely, later it averages over many
steps. The averaged copy is a submodule, so it is saved in and restored from checkpoints.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA(nn.Module):
    def __init__(self, model: nn.Module, power: float = 0.75, inv_gamma: float = 1.0,
                 min_decay: float = 0.0, max_decay: float = 0.9999):
        super().__init__()
        self.averaged = copy.deepcopy(model)
        self.averaged.requires_grad_(False)
        self.averaged.eval()
        self.power, self.inv_gamma = power, inv_gamma
        self.min_decay, self.max_decay = min_decay, max_decay

    def decay(self, step: int) -> float:
        value = 1.0 - (1.0 + step / self.inv_gamma) ** -self.power
        return max(self.min_decay, min(value, self.max_decay))

    @torch.no_grad()
    def update(self, model: nn.Module, step: int) -> None:
        decay = self.decay(step)
        for averaged, current in zip(self.averaged.parameters(), model.parameters()):
            averaged.lerp_(current.detach(), 1.0 - decay)
        # buffers (e.g. normalization statistics) are copied, not averaged
        for averaged, current in zip(self.averaged.buffers(), model.buffers()):
            averaged.copy_(current)

    def train(self, mode: bool = True):
        # the averaged copy always runs in eval mode (no dropout, centre crop)
        super().train(mode)
        self.averaged.eval()
        return self
