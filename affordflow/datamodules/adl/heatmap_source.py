"""Where the policy's affordance channels come from: ground truth or a predictor.

`heatmap_source` in ADLPolicyDataModule is "gt" (the generator's labels, used for
training) or a spec resolved here to a predictor `fn(images (B, 3, S, S) in [0, 1],
texts list[str]) -> (B, S, S)` heatmaps:

    "path/to/affordance.ckpt"   an affordflow.peft AffordanceModule checkpoint
    "NAME" or "NAME:ARG"        a loader registered with register_heatmap_source(NAME)

A predicted map is one summed heatmap per (image, task), so it supports heatmaps="sum".
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch

HeatmapPredictor = Callable[[torch.Tensor, list[str]], torch.Tensor]
_LOADERS: dict[str, Callable[[str], HeatmapPredictor]] = {}


def register_heatmap_source(name: str) -> Callable:
    """Decorator: `@register_heatmap_source("mine")` on `loader(arg: str) -> predictor`."""

    def decorator(loader: Callable[[str], HeatmapPredictor]) -> Callable[[str], HeatmapPredictor]:
        if name in _LOADERS and _LOADERS[name] is not loader:
            raise ValueError(f"heatmap source {name!r} is already registered")
        _LOADERS[name] = loader
        return loader

    return decorator


def load_affordance_checkpoint(path: str) -> HeatmapPredictor:
    """The `predict_heatmap` of an AffordanceModule checkpoint (on GPU when available)."""
    from affordflow.peft.module import AffordanceModule

    device = "cuda" if torch.cuda.is_available() else "cpu"
    model = AffordanceModule.load_from_checkpoint(path, map_location=device)
    model.eval()
    return model.predict_heatmap


def resolve_heatmap_source(spec: str) -> HeatmapPredictor | None:
    """None for "gt", else the predictor the spec names (one clear error otherwise)."""
    if spec == "gt":
        return None
    name, _, arg = spec.partition(":")
    if name in _LOADERS:
        return _LOADERS[name](arg)
    if spec.endswith(".ckpt"):
        if not Path(spec).is_file():
            raise FileNotFoundError(f"heatmap_source checkpoint {spec} does not exist")
        return load_affordance_checkpoint(spec)
    raise ValueError(
        f"unknown heatmap_source {spec!r}; use 'gt', a path to an affordance checkpoint (*.ckpt), "
        f"or a registered source: {sorted(_LOADERS) or 'none registered'} "
        "(affordflow.datamodules.adl.register_heatmap_source)"
    )
