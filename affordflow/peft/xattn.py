"""Cross-attention fusion baseline: vision tokens attend to text instead of text being prepended.

Text layer i's tokens are projected to the vision width; before each selected frozen ViT
layer i a trainable cross-attention block lets the vision tokens (queries) read them:
x <- x + Attn(LN(x), text_i). Its output projection starts at zero, so training starts
from the frozen ViT. The text layers up to the last selected one, the fusion blocks, the
projection and the decoder train. The decoder memory gets the last fused text tokens too.
"""

from __future__ import annotations

import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

from affordflow.peft.base import (
    AffordanceFeatures,
    AffordanceMethod,
    PromptProjection,
    select_layers,
    set_trainable,
    text_prompt_tokens,
)
from affordflow.peft.text import CLIPTextLayers, distinct_rows
from affordflow.registry import AFFORDANCE_METHODS


class CrossAttentionFusion(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.attention = nn.MultiheadAttention(width, heads, batch_first=True)
        nn.init.zeros_(self.attention.out_proj.weight)
        nn.init.zeros_(self.attention.out_proj.bias)

    def forward(self, vision: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        attended, _ = self.attention(self.norm(vision), text, text, need_weights=False)
        return vision + attended


@AFFORDANCE_METHODS.register("xattn")
class CrossAttention(AffordanceMethod):
    def __init__(
        self,
        vit: VisionTransformer,
        text: CLIPTextLayers,
        depth: int | None = None,
        location: str | list[int] = "bottom",
        heads: int | None = None,
    ):
        super().__init__(vit, text)
        self.fusion_layers = select_layers(self.num_vision_layers, depth, location)
        text.keep_first_layers(self.fusion_layers[-1] + 1)  # text layer i feeds vision layer i
        set_trainable(self.vit, False)
        self.train_text_layers()
        heads = heads or vit.blocks[0].attn.num_heads
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)
        # keys are layer numbers as strings (ModuleDict needs str keys)
        self.fusion = nn.ModuleDict({str(i): CrossAttentionFusion(vit.embed_dim, heads) for i in self.fusion_layers})

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        unique_ids, inverse = distinct_rows(token_ids)  # each instruction through the text layers once
        text_states = self.text.embed(unique_ids)
        x = self.embed_image(images)
        text_tokens = None
        for index, block in enumerate(self.vit.blocks):
            if index < len(self.text.blocks):
                text_states = self.text.layer(index, text_states)
            if str(index) in self.fusion:
                text_tokens = self.text_projection(text_prompt_tokens(text_states))[inverse]
                x = self.fusion[str(index)](x, text_tokens)
            x = block(x)
        x = self.vit.norm(x)
        return AffordanceFeatures(tokens=torch.cat([text_tokens, x], dim=1), image_tokens=self.image_part(x, 0))
