"""Decoder-only baseline: frozen ViT and frozen CLIP text features; only the decoder learns.

The frozen text tower's last-layer tokens (76, start-of-text dropped) are projected to the
vision width and placed next to the frozen vision tokens; the decoder (with memory='all')
reads both. The projection and the decoder are the only trainable parts.
"""

from __future__ import annotations

import torch
from timm.models.vision_transformer import VisionTransformer

from affordflow.peft.base import (
    AffordanceFeatures,
    AffordanceMethod,
    PromptProjection,
    set_trainable,
    text_prompt_tokens,
)
from affordflow.peft.text import CLIPTextLayers
from affordflow.registry import AFFORDANCE_METHODS


@AFFORDANCE_METHODS.register("decoder_only")
class DecoderOnly(AffordanceMethod):
    def __init__(self, vit: VisionTransformer, text: CLIPTextLayers):
        super().__init__(vit, text)
        set_trainable(self.vit, False)
        set_trainable(self.text, False)
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        vision = self.vit.norm(self.vit.blocks(self.embed_image(images)))
        text_tokens = self.text_projection(text_prompt_tokens(self.text.run_all(token_ids)))
        return AffordanceFeatures(
            tokens=torch.cat([text_tokens, vision], dim=1),
            image_tokens=self.image_part(vision, 0),
        )
