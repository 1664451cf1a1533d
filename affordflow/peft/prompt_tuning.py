"""Text-conditioned prompt tuning of a frozen ViT (the paper's method).

Text and vision run side by side, layer by layer: the output of text layer i (76 tokens,
projected 512 -> 768) is the prompt for vision layer i. The sequence entering a vision
layer is [prompts, class token, image patches].

- deep: at every selected layer the prompts are replaced by fresh ones from the text
  layer of the same index (whatever prompt outputs came out of the previous layer are
  discarded). Between and after selected layers the prompt outputs travel on.
- shallow: prompts are prepended once, at the first selected layer (layer 1 by default),
  and travel through all later layers. So the selected layers must run to the last layer.

Depth (how many layers) and location ('bottom', 'top', or explicit 1-based layer numbers)
choose the layers. Only the text layers up to the last selected one are kept. The text
layers that make prompts (those of the prompted layers), the projection and the decoder
train; kept text layers below them only compute their input and stay frozen
(`train_unprompted_text_layers=True` trains them too), so every location of a given depth
trains the same number of parameters. The ViT and the text embeddings are frozen.
"""

from __future__ import annotations

import torch
from timm.models.vision_transformer import VisionTransformer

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


class PromptTuning(AffordanceMethod):
    mode = "deep"

    def __init__(
        self,
        vit: VisionTransformer,
        text: CLIPTextLayers,
        depth: int | None = None,
        location: str | list[int] = "bottom",
        train_unprompted_text_layers: bool = False,
    ):
        super().__init__(vit, text)
        self.train_unprompted_text_layers = train_unprompted_text_layers
        selected = select_layers(self.num_vision_layers, depth, location)
        if self.mode == "shallow":
            expected = list(range(selected[0], self.num_vision_layers))
            if selected != expected:
                raise ValueError(
                    "shallow prompts are prepended once and travel to the last layer, so the prompted "
                    f"layers must be a run ending at layer {self.num_vision_layers}; got layers "
                    f"{[i + 1 for i in selected]} (use location 'top' to choose the depth, or pt_deep)"
                )
            self.insert_layers = [selected[0]]
        else:
            self.insert_layers = selected
        # layers that see prompt tokens in their input (for readers and the wiring test)
        self.prompted_layers = list(range(self.insert_layers[0], self.num_vision_layers))
        text.keep_first_layers(self.insert_layers[-1] + 1)  # text layer i feeds vision layer i
        self.prompt_projection = PromptProjection(text.width, vit.embed_dim, text.num_prompt_tokens)
        self._set_trainable()

    def _set_trainable(self) -> None:
        set_trainable(self.vit, False)
        self.train_text_layers()
        if not self.train_unprompted_text_layers:  # equal budgets across locations
            for index, block in enumerate(self.text.blocks):
                if index not in self.insert_layers:
                    set_trainable(block, False)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        unique_ids, inverse = distinct_rows(token_ids)  # each instruction through the text layers once
        text_states = self.text.embed(unique_ids)
        x = self.embed_image(images)
        num_prompts = 0
        for index, block in enumerate(self.vit.blocks):
            if index < len(self.text.blocks):
                text_states = self.text.layer(index, text_states)
            if index in self.insert_layers:
                prompts = self.prompt_projection(text_prompt_tokens(text_states))[inverse]
                x = torch.cat([prompts, x[:, num_prompts:]], dim=1)
                num_prompts = prompts.shape[1]
            x = block(x)
        x = self.vit.norm(x)
        return AffordanceFeatures(tokens=x, image_tokens=self.image_part(x, num_prompts))


@AFFORDANCE_METHODS.register("pt_deep")
class DeepPromptTuning(PromptTuning):
    """Fresh text prompts at every selected vision layer."""

    mode = "deep"


@AFFORDANCE_METHODS.register("pt_shallow")
class ShallowPromptTuning(PromptTuning):
    """Text prompts prepended once; one text layer computes them (layer 1 by default)."""

    mode = "shallow"
