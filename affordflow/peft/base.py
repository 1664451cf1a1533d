"""What every affordance method shares: the feature interface and small helpers.

A method gets the frozen-by-default backbones (a timm ViT and the CLIP text layers),
decides what trains, and maps (images, token ids) to `AffordanceFeatures`; the decoder in
`decoder.py` turns those into a heatmap. Vision layers are counted from 1 in configs
("layer 1" is the first ViT block) and from 0 in code.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

from affordflow.peft.text import CLIPTextLayers


@dataclass
class AffordanceFeatures:
    tokens: torch.Tensor  # (B, M, D) the whole output sequence (prompts/text + class + image tokens)
    image_tokens: torch.Tensor  # (B, N, D) the tokens of the image patches only, in raster order
    pixels: torch.Tensor | None = None  # (B, 3, S, S) the normalised input image (the image-guided decoder reads it)


class AffordanceMethod(nn.Module):
    """Base class: holds the backbones; subclasses set requires_grad and implement forward."""

    def __init__(self, vit: VisionTransformer, text: CLIPTextLayers):
        super().__init__()
        self.vit = vit
        self.text = text

    @property
    def num_vision_layers(self) -> int:
        return len(self.vit.blocks)

    def embed_image(self, images: torch.Tensor) -> torch.Tensor:
        """Patch embedding + class token + positional embedding, as timm does before block 1."""
        x = self.vit.patch_embed(images)
        x = self.vit._pos_embed(x)
        x = self.vit.patch_drop(x)
        return self.vit.norm_pre(x)

    def image_part(self, x: torch.Tensor, num_prompts: int) -> torch.Tensor:
        """Patch tokens of a sequence laid out as [prompts, class token, patches]."""
        return x[:, num_prompts + self.vit.num_prefix_tokens :]

    def run_vit_with_input_prompts(self, images: torch.Tensor, prompts: torch.Tensor) -> AffordanceFeatures:
        """Prepend `prompts` (B, P, D) before the first ViT layer and run all layers."""
        x = torch.cat([prompts, self.embed_image(images)], dim=1)
        x = self.vit.norm(self.vit.blocks(x))
        return AffordanceFeatures(tokens=x, image_tokens=self.image_part(x, prompts.shape[1]))

    def train_text_layers(self) -> None:
        """The trainable text path every text-conditioned method shares with PT-deep: the
        text layers train, the token embeddings stay frozen (ViT: the caller's choice)."""
        set_trainable(self.text, False)
        set_trainable(self.text.blocks, True)

    def forward(self, images: torch.Tensor, token_ids: torch.Tensor) -> AffordanceFeatures:
        raise NotImplementedError


class PromptProjection(nn.Module):
    """Text tokens (width 512) -> vision-width prompt tokens, with a learned position per token.

    The LayerNorm evens out the scale of the residual stream, which grows with text depth.
    """

    def __init__(self, text_width: int, vision_width: int, num_tokens: int):
        super().__init__()
        self.norm = nn.LayerNorm(text_width)
        self.linear = nn.Linear(text_width, vision_width)
        self.position = nn.Parameter(torch.zeros(num_tokens, vision_width))
        nn.init.trunc_normal_(self.position, std=0.02)

    def forward(self, text_tokens: torch.Tensor) -> torch.Tensor:
        return self.linear(self.norm(text_tokens)) + self.position


def text_prompt_tokens(text_states: torch.Tensor) -> torch.Tensor:
    """Drop the start-of-text position (see text.py): (B, 77, W) -> (B, 76, W)."""
    return text_states[:, 1:]


def set_trainable(module: nn.Module, trainable: bool) -> None:
    for parameter in module.parameters():
        parameter.requires_grad_(trainable)


def select_layers(num_layers: int, depth: int | None, location: str | list[int]) -> list[int]:
    """0-based indices of the layers that receive prompts.

    location 'bottom' = the first `depth` layers, 'top' = the last `depth`, or an explicit
    list of 1-based layer numbers (then depth must be None or equal its length).
    depth None means all layers (or the explicit list).
    """
    if isinstance(location, str):
        if location not in ("bottom", "top"):
            raise ValueError(f"prompt location must be 'bottom', 'top' or a list of layer numbers; got {location!r}")
        depth = num_layers if depth is None else depth
        if not 1 <= depth <= num_layers:
            raise ValueError(f"prompt depth must be between 1 and the {num_layers} vision layers; got {depth}")
        return list(range(depth)) if location == "bottom" else list(range(num_layers - depth, num_layers))
    numbers = sorted(set(int(n) for n in location))
    if not numbers or numbers[0] < 1 or numbers[-1] > num_layers:
        raise ValueError(f"prompt layer numbers must be within 1..{num_layers}; got {list(location)}")
    if depth is not None and depth != len(numbers):
        raise ValueError(f"prompt depth {depth} disagrees with the {len(numbers)} layers listed in location {list(location)}")
    return [n - 1 for n in numbers]
