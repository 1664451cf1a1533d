"""Bottleneck-adapter baseline, Houlsby-style (Houlsby et al. 2019): two small residual
MLPs in every frozen ViT block.

In each block the attention output and the MLP output each pass through their own adapter
h + up(GELU(down(h))) before being added to the residual stream:
    x <- x + A_attn(Attn(LN1(x)));  x <- x + A_mlp(MLP(LN2(x)))
`up` starts at zero, so training starts from the frozen ViT. The instruction arrives
through the same trainable text path as PT-deep (the text layers train): the last text
layer's tokens, projected to the vision width, are prepended once before ViT layer 1.
Adapters, text layers, projection and decoder train. (Houlsby et al. also train the layer
norms; here they stay frozen, like the rest of the ViT.)
"""

from __future__ import annotations

import torch
from timm.models.vision_transformer import Block, VisionTransformer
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


class HoulsbyBlock(nn.Module):
    """A frozen timm ViT block with an adapter after its attention and one after its MLP."""

    def __init__(self, block: Block, bottleneck: int):
        super().__init__()
        if not isinstance(block, Block):
            raise TypeError(f"Houlsby adapters need plain timm ViT blocks; got {type(block).__name__}")
        self.block = block
        width = block.norm1.normalized_shape[0]
        self.attention_adapter = BottleneckAdapter(width, bottleneck)
        self.mlp_adapter = BottleneckAdapter(width, bottleneck)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        block = self.block
        x = x + block.drop_path1(block.ls1(self.attention_adapter(block.attn(block.norm1(x)))))
        return x + block.drop_path2(block.ls2(self.mlp_adapter(block.mlp(block.norm2(x)))))


@AFFORDANCE_METHODS.register("adapter")
class Adapters(AffordanceMethod):
    def __init__(self, vit: VisionTransformer, text: CLIPTextLayers, bottleneck: int = 64):
        super().__init__(vit, text)
        set_trainable(self.vit, False)
        self.train_text_layers()
        self.vit.blocks = nn.Sequential(*(HoulsbyBlock(block, bottleneck) for block in vit.blocks))
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        prompts = self.text_projection(text_prompt_tokens(self.text.run_all(token_ids)))
        return self.run_vit_with_input_prompts(images, prompts)
