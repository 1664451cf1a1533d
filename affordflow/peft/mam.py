"""MAM adapter baseline (He et al. 2022, "Towards a Unified View of PETL"): prefix tuning
in attention + a scaled parallel adapter beside the MLP, in every frozen ViT block.

Prefix tuning: each layer has learned key/value vectors (`prefix_length` of them) that
the attention of every token can read in addition to the sequence's own keys/values.
Parallel adapter: h = LN2(x); x <- x + MLP(h) + scale * up(ReLU(down(h))), `up` starting
at zero. The instruction arrives through the same trainable text path as PT-deep (the
text layers train); the last text layer's tokens are prepended before ViT layer 1.
Prefixes, adapters, text layers, projection and decoder train.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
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


class MAMBlock(nn.Module):
    """A frozen timm ViT block with attention prefixes and a scaled parallel FFN adapter."""

    def __init__(self, block: Block, prefix_length: int, bottleneck: int, scale: float):
        super().__init__()
        if not isinstance(block, Block) or block.attn.gate is not None:
            raise TypeError(f"MAM needs plain timm ViT blocks; got {type(block).__name__}")
        self.block = block
        width = block.attn.qkv.in_features
        self.prefix_keys = nn.Parameter(torch.randn(prefix_length, block.attn.attn_dim) * 0.02)
        self.prefix_values = nn.Parameter(torch.randn(prefix_length, block.attn.attn_dim) * 0.02)
        self.adapter_down = nn.Linear(width, bottleneck)
        self.adapter_up = nn.Linear(bottleneck, width)
        nn.init.zeros_(self.adapter_up.weight)
        nn.init.zeros_(self.adapter_up.bias)
        self.scale = scale

    def _attention_with_prefix(self, x: torch.Tensor) -> torch.Tensor:
        attn = self.block.attn
        batch, length, _ = x.shape
        heads, head_dim = attn.num_heads, attn.head_dim
        q, k, v = attn.qkv(x).reshape(batch, length, 3, heads, head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        q, k = attn.q_norm(q), attn.k_norm(k)

        def per_head(prefix: torch.Tensor) -> torch.Tensor:  # (P, H*d) -> (B, H, P, d)
            return prefix.reshape(1, -1, heads, head_dim).transpose(1, 2).expand(batch, -1, -1, -1).to(q.dtype)

        k = torch.cat([per_head(self.prefix_keys), k], dim=2)
        v = torch.cat([per_head(self.prefix_values), v], dim=2)
        out = F.scaled_dot_product_attention(q, k, v)
        out = attn.norm(out.transpose(1, 2).reshape(batch, length, attn.attn_dim))
        return attn.proj_drop(attn.proj(out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        block = self.block
        x = x + block.drop_path1(block.ls1(self._attention_with_prefix(block.norm1(x))))
        h = block.norm2(x)
        adapter = self.adapter_up(F.relu(self.adapter_down(h)))
        return x + block.drop_path2(block.ls2(block.mlp(h))) + self.scale * adapter


@AFFORDANCE_METHODS.register("mam")
class MAM(AffordanceMethod):
    def __init__(
        self,
        vit: VisionTransformer,
        text: CLIPTextLayers,
        prefix_length: int = 30,
        bottleneck: int = 512,
        scale: float = 4.0,
    ):
        super().__init__(vit, text)
        set_trainable(self.vit, False)
        self.train_text_layers()  # the text path PT-deep trains
        self.vit.blocks = nn.Sequential(
            *(MAMBlock(block, prefix_length, bottleneck, scale) for block in vit.blocks)
        )
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        prompts = self.text_projection(text_prompt_tokens(self.text.run_all(token_ids)))
        return self.run_vit_with_input_prompts(images, prompts)
