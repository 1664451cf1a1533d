"""Bottleneck-adapter baseline (Houlsby-style): small residual MLPs between frozen layers.

After every frozen ViT block and every frozen text block sits an adapter
x + up(GELU(down(x))); `up` starts at zero so training starts from the frozen model.
The text tower's last-layer tokens (projected to the vision width) are prepended once,
before ViT layer 1, as in shallow prompting. Adapters, projection and decoder train.
"""

from __future__ import annotations

import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

from affordflow.peft.base import (
    AffordanceFeatures,
    AffordanceMethod,
    PromptProjection,
    set_trainable,
    text_prompt_tokens,
)
from affordflow.peft.text import CLIPTextLayers
from affordflow.registry import AFFORDANCE_METHODS


class BottleneckAdapter(nn.Module):
    def __init__(self, width: int, bottleneck: int):
        super().__init__()
        self.down = nn.Linear(width, bottleneck)
        self.activation = nn.GELU()
        self.up = nn.Linear(bottleneck, width)
        nn.init.zeros_(self.up.weight)
        nn.init.zeros_(self.up.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.up(self.activation(self.down(x)))


class BlockThenAdapter(nn.Module):
    """A frozen block followed by its adapter; keyword arguments (e.g. attn_mask) go to the block."""

    def __init__(self, block: nn.Module, adapter: BottleneckAdapter):
        super().__init__()
        self.block = block
        self.adapter = adapter

    def forward(self, x: torch.Tensor, **block_kwargs) -> torch.Tensor:
        return self.adapter(self.block(x, **block_kwargs))


@AFFORDANCE_METHODS.register("adapter")
class Adapters(AffordanceMethod):
    def __init__(self, vit: VisionTransformer, text: CLIPTextLayers, bottleneck: int = 64):
        super().__init__(vit, text)
        set_trainable(self.vit, False)
        set_trainable(self.text, False)
        self.vit.blocks = nn.Sequential(
            *(BlockThenAdapter(block, BottleneckAdapter(vit.embed_dim, bottleneck)) for block in vit.blocks)
        )
        self.text.blocks = nn.ModuleList(
            BlockThenAdapter(block, BottleneckAdapter(text.width, bottleneck)) for block in text.blocks
        )
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        prompts = self.text_projection(text_prompt_tokens(self.text.run_all(token_ids)))
        return self.run_vit_with_input_prompts(images, prompts)
