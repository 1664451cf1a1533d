"""Masked-autoencoder (MAE) pretraining of a timm ViT, so an affordance backbone can be
pretrained offline on generated ADL renders (He et al., 2022, at CPU scale).

The encoder is built by the same `create_vit` call as `AffordanceModule` builds its
backbone, so its weights load there by `vit_checkpoint=<this run's .ckpt>` when the two
configs give the same ViT (name, image/patch size, width, depth, heads). Per image a
random `mask_ratio` of the patches is dropped; the encoder sees the rest (plus the class
token); a small transformer decoder gets the encoded tokens and a shared mask token at
every dropped position and predicts their pixels. The loss is the MSE on the dropped
patches only, of per-patch normalised pixels (`norm_pix_loss`, MAE's default).

Pixel inputs are normalised with the ViT's own mean/std, as AffordanceModule does.
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
from timm.models.vision_transformer import Block
from torch import nn

from affordflow.peft.backbones import create_vit


def patchify(images: torch.Tensor, patch: int) -> torch.Tensor:
    """(B, C, S, S) -> (B, N, patch*patch*C), patches in raster order, pixels (py, px, c)."""
    b, c, h, w = images.shape
    gh, gw = h // patch, w // patch
    x = images.reshape(b, c, gh, patch, gw, patch).permute(0, 2, 4, 3, 5, 1)
    return x.reshape(b, gh * gw, patch * patch * c)


def unpatchify(patches: torch.Tensor, patch: int, channels: int = 3) -> torch.Tensor:
    b, n, _ = patches.shape
    g = int(math.isqrt(n))
    x = patches.reshape(b, g, g, patch, patch, channels).permute(0, 5, 1, 3, 2, 4)
    return x.reshape(b, channels, g * patch, g * patch)


class MAEPretrainModule(L.LightningModule):
    #: constructor arguments taken from the datamodule (fit.py links them)
    DATA_LINKS = ("image_size",)

    def __init__(
        self,
        vit_name: str = "vit_base_patch16_224.mae",
        image_size: int = 128,
        patch_size: int = 8,
        vit_width: int = 192,
        vit_depth: int = 12,
        vit_heads: int = 3,
        decoder_width: int = 128,
        decoder_depth: int = 2,
        decoder_heads: int = 4,
        mask_ratio: float = 0.75,
        norm_pix_loss: bool = True,
        lr: float = 1.5e-3,
        weight_decay: float = 0.05,
        warmup_steps: int = 200,
        max_lr_steps: int = 10000,
    ):
        """
        Args:
            vit_name, image_size, patch_size, vit_width/depth/heads: the encoder, as in
                AffordanceModule (random init; give the affordance config the same values).
            decoder_*: the pixel decoder (discarded after pretraining).
            mask_ratio: fraction of patches hidden from the encoder (MAE: 0.75).
            norm_pix_loss: targets are each patch's pixels normalised by its own mean/std.
            lr, weight_decay, warmup_steps, max_lr_steps: AdamW, linear warmup then cosine
                decay to 0 at max_lr_steps optimizer steps.
        """
        super().__init__()
        if not 0.0 < mask_ratio < 1.0:
            raise ValueError(f"mask_ratio must be in (0, 1), got {mask_ratio}")
        self.save_hyperparameters()
        self.encoder = create_vit(vit_name, pretrained=False, image_size=image_size, width=vit_width,
                                  depth=vit_depth, heads=vit_heads, patch_size=patch_size)
        if self.encoder.num_prefix_tokens != 1 or not self.encoder.has_class_token:
            raise ValueError(f"{vit_name!r}: MAE pretraining expects a ViT with one class token and no register tokens")
        pixel_cfg = getattr(self.encoder, "pretrained_cfg", None) or {}
        mean, std = pixel_cfg.get("mean", (0.485, 0.456, 0.406)), pixel_cfg.get("std", (0.229, 0.224, 0.225))
        self.register_buffer("pixel_mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        self.patch = patch_size
        num_patches = self.encoder.patch_embed.num_patches
        self.decoder_embed = nn.Linear(self.encoder.embed_dim, decoder_width)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, decoder_width))
        self.decoder_pos_embed = nn.Parameter(torch.zeros(1, 1 + num_patches, decoder_width))
        self.decoder_blocks = nn.ModuleList(
            Block(decoder_width, decoder_heads, mlp_ratio=4.0, qkv_bias=True) for _ in range(decoder_depth)
        )
        self.decoder_norm = nn.LayerNorm(decoder_width)
        self.decoder_pred = nn.Linear(decoder_width, patch_size * patch_size * 3)
        nn.init.normal_(self.mask_token, std=0.02)
        nn.init.trunc_normal_(self.decoder_pos_embed, std=0.02)

    # ---- model ---------------------------------------------------------------------------
    def random_keep(self, batch: int, num_patches: int) -> torch.Tensor:
        """(B, K) indices of the patches each image keeps, K = round((1 - mask_ratio) N)."""
        keep = max(1, round(num_patches * (1.0 - self.hparams.mask_ratio)))
        noise = torch.rand(batch, num_patches, device=self.device)
        return noise.argsort(dim=1)[:, :keep]

    def encode(self, images: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        """(B, 1 + K, D): class token + the kept patches, through every encoder block."""
        vit = self.encoder
        x = vit.patch_embed((images - self.pixel_mean) / self.pixel_std)  # (B, N, D)
        pos = vit.pos_embed
        if vit.no_embed_class:
            patch_pos, cls = pos, vit.cls_token
        else:
            patch_pos, cls = pos[:, 1:], vit.cls_token + pos[:, :1]
        x = x + patch_pos
        x = torch.gather(x, 1, keep[..., None].expand(-1, -1, x.shape[-1]))
        x = torch.cat([cls.expand(x.shape[0], -1, -1), x], dim=1)
        x = vit.norm_pre(x)
        return vit.norm(vit.blocks(x))

    def decode(self, encoded: torch.Tensor, keep: torch.Tensor, num_patches: int) -> torch.Tensor:
        """(B, N, p*p*3) predicted pixels of every patch."""
        x = self.decoder_embed(encoded)
        b, width = x.shape[0], x.shape[-1]
        full = self.mask_token.expand(b, num_patches, width).clone()
        full.scatter_(1, keep[..., None].expand(-1, -1, width), x[:, 1:])
        x = torch.cat([x[:, :1], full], dim=1) + self.decoder_pos_embed
        for block in self.decoder_blocks:
            x = block(x)
        return self.decoder_pred(self.decoder_norm(x))[:, 1:]

    def targets(self, images: torch.Tensor) -> torch.Tensor:
        target = patchify(images, self.patch)
        if self.hparams.norm_pix_loss:
            mean, var = target.mean(dim=-1, keepdim=True), target.var(dim=-1, keepdim=True)
            target = (target - mean) / (var + 1e-6).sqrt()
        return target

    def forward(self, images: torch.Tensor, keep: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """{"loss", "prediction" (B, N, p*p*3), "mask" (B, N) 1 = hidden} for (B, 3, S, S) images in [0, 1]."""
        num_patches = self.encoder.patch_embed.num_patches
        if keep is None:
            keep = self.random_keep(images.shape[0], num_patches)
        prediction = self.decode(self.encode(images, keep), keep, num_patches)
        mask = torch.ones(images.shape[0], num_patches, device=images.device)
        mask.scatter_(1, keep, 0.0)
        per_patch = (prediction.float() - self.targets(images).float()).pow(2).mean(dim=-1)
        loss = (per_patch * mask).sum() / mask.sum()
        return {"loss": loss, "prediction": prediction, "mask": mask}

    # ---- training --------------------------------------------------------------------------
    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        loss = self(batch["image"])["loss"]
        self.log("train/loss", loss, prog_bar=True, batch_size=len(batch["image"]))
        return loss

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        # a fixed mask per batch index, so validation losses of different epochs compare
        generator = torch.Generator().manual_seed(batch_idx)
        num_patches = self.encoder.patch_embed.num_patches
        keep_count = max(1, round(num_patches * (1.0 - self.hparams.mask_ratio)))
        noise = torch.rand(len(batch["image"]), num_patches, generator=generator).to(self.device)
        keep = noise.argsort(dim=1)[:, :keep_count]
        self.log("val/loss", self(batch["image"], keep)["loss"], prog_bar=True, batch_size=len(batch["image"]))

    def configure_optimizers(self):
        decay, no_decay = [], []
        for name, parameter in self.named_parameters():
            if not parameter.requires_grad:
                continue
            # MAE: no weight decay on biases, norms, embeddings and tokens
            (no_decay if parameter.ndim < 2 or "pos_embed" in name or "token" in name else decay).append(parameter)
        optimizer = torch.optim.AdamW(
            [{"params": decay, "weight_decay": self.hparams.weight_decay}, {"params": no_decay, "weight_decay": 0.0}],
            lr=self.hparams.lr, betas=(0.9, 0.95),
        )
        warmup, total = self.hparams.warmup_steps, self.hparams.max_lr_steps

        def lr_factor(step: int) -> float:
            if warmup > 0 and step < warmup:
                return (step + 1) / warmup
            progress = min(1.0, (step - warmup) / max(1, total - warmup))
            return 0.5 * (1.0 + math.cos(math.pi * progress))

        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def encoder_state_dict(self) -> dict[str, torch.Tensor]:
        """The ViT's weights, keyed as `create_vit`'s model (what `vit_checkpoint` loads)."""
        return {k: v.detach().clone() for k, v in self.encoder.state_dict().items()}
