"""Mask-embedding head: a per-pixel feature map of the image, read out by one text-conditioned
vector per (image, instruction).

    heatmap_b(x) = < f(x), q_b >

f(x): C text-blind features per pixel from a convolutional U-Net on the image at full
resolution (nn/unet2d.py; its receptive field spans the image, so a pixel's features can say
which object it belongs to); q_b: C numbers from the decoder's states for row b, mean-pooled
over the patches (text-conditioned: the decoder's memory holds the prompt / text tokens). This
is the mask head of MaskFormer and SAM (a query embedding dotted with upscaled per-pixel
embeddings); the U-Net is the network of the convolutional bound in
benchmarks/affordance_cnn_bound.py, which learns its features from the labels. The decoder adds
the map to its patch head's; the query projection starts at zero, so a new model starts as the
patch head.

f depends on the image alone, so it is computed once per distinct image of a batch: batches
of whole scenes (ADLAffordanceDataModule(group_tasks_by_scene=True)) run the U-Net once per
scene, and every task of the scene supervises it.
"""

from __future__ import annotations

import torch
from torch import nn

from affordflow.nn.unet2d import UNet2d


class MaskEmbeddingHead(nn.Module):
    def __init__(self, decoder_width: int, channels: int = 32):
        super().__init__()
        self.pixel_net = UNet2d(3, channels)
        self.to_query = nn.Linear(decoder_width, channels)
        nn.init.zeros_(self.to_query.weight)
        nn.init.zeros_(self.to_query.bias)

    def forward(self, decoded: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
        """(B, N, W) decoder states of the N patches + (B, 3, S, S) normalised images -> (B, S, S)."""
        query = self.to_query(decoded.mean(dim=1))  # (B, C)
        distinct, row_to_image = torch.unique(pixels.flatten(1), dim=0, return_inverse=True)
        features = self.pixel_net(distinct.view(-1, *pixels.shape[1:]))  # (U, C, S, S)
        # every row against every distinct image (U is small), then each row's own image: no
        # (B, C, S, S) copy of the features is made
        every_pair = torch.einsum("bc,uchw->buhw", query, features)
        return every_pair[torch.arange(len(pixels), device=pixels.device), row_to_image]
