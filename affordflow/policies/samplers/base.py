"""What every sampler provides.

A sampler owns both halves of a generative method: the training loss and the sampling
loop. The network never knows which sampler drives it; it is always called as
`network(sample (B, T, D), timestep (B,) in [0, 1], global_cond (B, C))`.
"""

from __future__ import annotations

import torch
from torch import nn


class Sampler(nn.Module):
    #: default number of network evaluations (or solver steps) per sample
    num_inference_steps: int = 1

    def loss(self, network: nn.Module, target: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Training loss for a batch of normalized action chunks `target` (B, T, D)."""
        raise NotImplementedError

    def sample(
        self,
        network: nn.Module,
        shape: tuple[int, ...],
        cond: torch.Tensor,
        num_steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Draw normalized action chunks of `shape` (B, T, D) given `cond` (B, C)."""
        raise NotImplementedError


def check_steps(num_steps: int, name: str) -> int:
    if not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"{name}: the number of inference steps must be a positive integer, got {num_steps!r}")
    return num_steps


def randn(shape: tuple[int, ...], like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(shape, device=like.device, dtype=like.dtype, generator=generator)
