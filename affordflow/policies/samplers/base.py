"""What every sampler provides, and the one time convention the network sees.

A sampler owns both halves of a generative method: the training loss and the sampling
loop. The network never knows which sampler drives it; it is always called as
`network(sample (B, T, D), tau (B,), global_cond (B, C))`.

Time convention: `tau` in [0, 1] runs on the flow-matching clock for every sampler,
tau = 0 is pure noise and tau = 1 is clean data:
    flow        tau = t, the interpolation time of x_t = t x1 + (1 - t) x0
    ddpm, ddim  tau = 1 - k / N for the integer diffusion timestep k of N (k = 0 is data)
    score       tau = 1 - s for the VP-SDE diffusion time s (s = 0 is data)
    regression  no noise and no time: always tau = 0
So a network (and its time embedding) means the same thing by "tau" whichever sampler
trains it.
"""

from __future__ import annotations

import torch
from torch import nn


class Sampler(nn.Module):
    """Base class of the samplers in the SAMPLERS registry.

    Class attributes a sampler sets:
        num_inference_steps: default network evaluations (or solver steps) per sample.
        adaptive: True when the number of network evaluations is chosen by an adaptive
            solver, so a step count cannot be imposed (`sample(num_steps=...)` is an error).
        generative: False for a deterministic predictor (regression), which reproduces the
            conditional mean of the demonstrations but not their spread or modes.
    """

    num_inference_steps: int = 1
    adaptive: bool = False
    generative: bool = True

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
        """Draw normalized action chunks of `shape` (B, T, D) given `cond` (B, C).

        `num_steps` overrides `num_inference_steps` for this call (None keeps it);
        `generator` seeds the noise and may live on another device than `cond`; a list of
        generators gives one per row of the batch (see `randn`).
        """
        raise NotImplementedError

    def steps(self, num_steps: int | None, name: str) -> int:
        """The step count of one sample() call: `num_steps`, else the default; checked."""
        if num_steps is not None and self.adaptive:
            raise ValueError(
                f"{name}: the adaptive {getattr(self, 'solver', '')} solver chooses its own steps, so "
                f"num_steps={num_steps} cannot be imposed; use a fixed-step solver (sampler_kwargs.solver) for a step count"
            )
        return check_steps(self.num_inference_steps if num_steps is None else num_steps, name)


def check_steps(num_steps: int, name: str) -> int:
    if isinstance(num_steps, bool) or not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"{name}: the number of inference steps must be a positive integer, got {num_steps!r}")
    return num_steps


def randn(shape: tuple[int, ...], like: torch.Tensor, generator) -> torch.Tensor:
    """Standard normal noise on `like`'s device and dtype. The draw is made on the
    generator's own device, so a CPU generator seeds a CUDA policy the same way.

    `generator` may also be a list of generators, one per row of the batch (as diffusers'
    `randn_tensor` takes them): row i is then drawn from generator i alone, so a row's
    noise does not depend on the other rows (the closed-loop engine's per-episode noise)."""
    if generator is None:
        return torch.randn(shape, device=like.device, dtype=like.dtype)
    if isinstance(generator, (list, tuple)):
        if len(generator) != shape[0]:
            raise ValueError(f"got {len(generator)} generators for a batch of {shape[0]}; pass one per row")
        rows = [torch.randn((1, *shape[1:]), device=g.device, dtype=torch.float32, generator=g) for g in generator]
        return torch.cat([row.to(like.device) for row in rows]).to(like.dtype)
    noise = torch.randn(shape, device=generator.device, dtype=torch.float32, generator=generator)
    return noise.to(device=like.device, dtype=like.dtype)


def time_column(tau: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """(B,) -> (B, 1, 1, ...) so that it broadcasts over a (B, T, D) sample."""
    return tau.view(-1, *([1] * (like.dim() - 1)))
