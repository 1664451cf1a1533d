"""LoRA baseline through the `peft` package: low-rank updates of the frozen ViT's attention.

LoRA is injected into the ViT only (`peft.inject_adapter_in_model` on the timm model, so
the ViT stays a plain timm module and nothing outside it is touched by peft's freezing).
The instruction arrives through the same trainable text path as PT-deep: the text layers
train, and the last layer's tokens are projected and prepended before ViT layer 1.
LoRA weights, text layers, projection and decoder train.
"""

from __future__ import annotations

import torch
from peft import LoraConfig, inject_adapter_in_model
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


@AFFORDANCE_METHODS.register("lora")
class LoRA(AffordanceMethod):
    def __init__(
        self,
        vit: VisionTransformer,
        text: CLIPTextLayers,
        rank: int = 16,
        alpha: float = 16.0,
        dropout: float = 0.0,
        target_modules: list[str] | None = None,
    ):
        super().__init__(vit, text)
        set_trainable(self.vit, False)
        self.train_text_layers()  # the text path PT-deep trains
        config = LoraConfig(
            r=rank,
            lora_alpha=alpha,
            lora_dropout=dropout,
            target_modules=list(target_modules or ["qkv"]),
        )
        inject_adapter_in_model(config, self.vit)
        for name, parameter in self.vit.named_parameters():
            parameter.requires_grad_("lora_" in name)
        self.text_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        prompts = self.text_projection(text_prompt_tokens(self.text.run_all(token_ids)))
        return self.run_vit_with_input_prompts(images, prompts)
