"""A single transformer decoder layer that turns ViT output tokens into a heatmap.

Queries are the image-patch tokens (so every query has a place in the image); they
self-attend and cross-attend to a memory sequence: the whole output sequence (prompt /
text tokens + class + image tokens, memory='all') or only the image tokens
(memory='image', the ablation). Each query is then mapped to its patch's pixels, giving
a (B, S, S) heatmap at the input resolution (224x224 for ViT-B/16). upsample='image_guided'
adds upsample.py's image-guided map to that patch map (the decoder then needs the image);
'mask_embedding' adds mask_embedding.py's map (a U-Net's per-pixel features read out by one
text-conditioned vector per row).
"""

from __future__ import annotations

import torch
from torch import nn

from affordflow.peft.base import AffordanceFeatures
from affordflow.peft.mask_embedding import MaskEmbeddingHead
from affordflow.peft.upsample import ImageGuidedUpsampler

MEMORY_CHOICES = ("all", "image")
UPSAMPLE_CHOICES = ("patch", "image_guided", "mask_embedding")


class HeatmapDecoder(nn.Module):
    def __init__(
        self,
        vision_width: int,
        grid_size: int,
        patch_size: int,
        width: int = 512,
        heads: int = 8,
        ffn_width: int = 2048,
        memory: str = "all",
        upsample: str = "patch",
    ):
        super().__init__()
        if memory not in MEMORY_CHOICES:
            raise ValueError(f"decoder memory must be one of {MEMORY_CHOICES}; got {memory!r}")
        if upsample not in UPSAMPLE_CHOICES:
            raise ValueError(f"decoder upsample must be one of {UPSAMPLE_CHOICES}; got {upsample!r}")
        self.memory = memory
        self.grid_size = grid_size
        self.patch_size = patch_size
        self.input_projection = nn.Linear(vision_width, width)
        self.layer = nn.TransformerDecoderLayer(
            d_model=width,
            nhead=heads,
            dim_feedforward=ffn_width,
            dropout=0.0,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.output_norm = nn.LayerNorm(width)
        self.to_pixels = nn.Linear(width, patch_size * patch_size)
        # start from the all-zero map: targets are sparse blobs, so zero is already close in
        # MSE, while a random head's noise would first have to be unlearned (much slower)
        nn.init.zeros_(self.to_pixels.weight)
        nn.init.zeros_(self.to_pixels.bias)
        self.image_guided = ImageGuidedUpsampler(width) if upsample == "image_guided" else None
        self.mask_embedding = MaskEmbeddingHead(width) if upsample == "mask_embedding" else None

    def memory_tokens(self, features: AffordanceFeatures) -> torch.Tensor:
        return features.tokens if self.memory == "all" else features.image_tokens

    def forward(self, features: AffordanceFeatures) -> torch.Tensor:
        queries = self.input_projection(features.image_tokens)
        memory = self.input_projection(self.memory_tokens(features))
        states = self.output_norm(self.layer(queries, memory))
        decoded = self.to_pixels(states)  # (B, N, p*p)
        batch, g, p = decoded.shape[0], self.grid_size, self.patch_size
        if decoded.shape[1] != g * g:
            raise ValueError(f"expected {g * g} image tokens for a {g}x{g} patch grid, got {decoded.shape[1]}")
        # (B, gy, gx, py, px) -> (B, gy, py, gx, px) -> (B, S, S)
        heatmap = decoded.reshape(batch, g, g, p, p).permute(0, 1, 3, 2, 4).reshape(batch, g * p, g * p)
        if self.image_guided is not None or self.mask_embedding is not None:
            if features.pixels is None:
                raise ValueError("an image-reading decoder upsample needs the image: AffordanceFeatures.pixels is unset")
        if self.image_guided is not None:
            heatmap = heatmap + self.image_guided(states, features.pixels, g)
        if self.mask_embedding is not None:
            heatmap = heatmap + self.mask_embedding(states, features.pixels)
        return heatmap
