"""Min-max normalization to [-1, 1], per key and per dimension.

Statistics are buffers, so they are saved in (and restored from) the policy checkpoint:
a checkpoint alone is enough to run the policy.
"""

from __future__ import annotations

import torch
from torch import nn


class Normalizer(nn.Module):
    def __init__(self, shapes: dict[str, tuple[int, ...]], eps: float = 1e-4):
        super().__init__()
        self.keys = sorted(shapes)
        self.eps = eps
        for key, shape in shapes.items():
            self.register_buffer(f"{key}_min", torch.full(tuple(shape), -1.0))
            self.register_buffer(f"{key}_max", torch.full(tuple(shape), 1.0))
        self.register_buffer("fitted", torch.tensor(False))

    def fit(self, data: dict[str, torch.Tensor]) -> None:
        """`data[key]` holds every training value of that key, shape (..., *shape)."""
        missing = [k for k in self.keys if k not in data]
        if missing:
            raise KeyError(f"normalizer data lacks key(s) {missing}; got {sorted(data)}")
        for key in self.keys:
            low = getattr(self, f"{key}_min")
            values = torch.as_tensor(data[key], dtype=torch.float32).reshape(-1, *low.shape)
            if not torch.isfinite(values).all():
                raise ValueError(f"normalizer data for {key!r} contains NaN or inf")
            low.copy_(values.amin(0))
            getattr(self, f"{key}_max").copy_(values.amax(0))
        self.fitted.fill_(True)

    def _scale_offset(self, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        low, high = getattr(self, f"{key}_min"), getattr(self, f"{key}_max")
        span = high - low
        constant = span < self.eps
        # x_norm = x * scale + offset maps [low, high] to [-1, 1]; a constant dimension
        # maps to 0 instead of dividing by (almost) zero
        scale = torch.where(constant, torch.ones_like(span), 2.0 / span.clamp_min(self.eps))
        offset = torch.where(constant, -low, -1.0 - scale * low)
        return scale, offset

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._scale_offset(key)
        return x * scale + offset

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._scale_offset(key)
        return (x - offset) / scale
