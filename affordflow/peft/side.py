"""Side-network baseline: a trainable language network beside the frozen ViT.

The frozen ViT encodes the image alone; the CLIP text layers (trainable, the side
network) encode the instruction; their last-layer tokens, projected to the vision width,
are appended to the frozen vision features and the decoder reads both.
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


@AFFORDANCE_METHODS.register("side")
class SideNetwork(AffordanceMethod):
    def __init__(self, vit: VisionTransformer, text: CLIPTextLayers):
        super().__init__(vit, text)
        set_trainable(self.vit, False)
        self.train_text_layers()
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        vision = self.vit.norm(self.vit.blocks(self.embed_image(images)))
        language = self.text_projection(text_prompt_tokens(self.text.run_all(token_ids)))
        return AffordanceFeatures(
            tokens=torch.cat([vision, language], dim=1),
            image_tokens=self.image_part(vision, 0),
        )
