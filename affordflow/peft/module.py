"""The affordance LightningModule: (image, instruction) -> heatmap, trained with MSE.

Backbones (timm ViT + CLIP text layers) are built here from plain config values; the
method (registry `AFFORDANCE_METHODS`, e.g. "pt_deep") decides what is frozen and how text
enters the ViT; one decoder layer makes the heatmap. `model_size: tiny` shrinks every
width/depth at once (for tests and CPU smoke runs); any explicit width still wins.
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from lightning.pytorch.utilities import rank_zero_info

from affordflow.peft.backbones import create_vit
from affordflow.peft.base import AffordanceFeatures
from affordflow.peft.decoder import HeatmapDecoder
from affordflow.peft.losses import FOCAL_INITIAL_BIAS, HEATMAP_LOSSES, focal_heatmap_loss
from affordflow.peft.text import create_text_tower, tag_uses_quick_gelu
from affordflow.metrics.heatmap import CentreError, HeatmapMSE
from affordflow.registry import AFFORDANCE_METHODS

# None = keep the named models' own sizes (ViT-B/16 768x12, CLIP text 512x12)
MODEL_SIZES: dict[str, dict[str, int | None]] = {
    "base": dict(vit_width=None, vit_depth=None, vit_heads=None, text_width=None, text_layers=None,
                 text_heads=None, decoder_width=512, decoder_heads=8, decoder_ffn=2048),
    "tiny": dict(vit_width=64, vit_depth=2, vit_heads=2, text_width=64, text_layers=2,
                 text_heads=2, decoder_width=64, decoder_heads=2, decoder_ffn=128),
}


def count_parameters(module: torch.nn.Module) -> tuple[int, int]:
    """(trainable, total) parameter counts."""
    total = sum(p.numel() for p in module.parameters())
    trainable = sum(p.numel() for p in module.parameters() if p.requires_grad)
    return trainable, total


class AffordanceModule(L.LightningModule):
    #: constructor arguments taken from the datamodule (fit.py links them)
    DATA_LINKS = ("image_size",)

    def __init__(
        self,
        method: str = "pt_deep",
        method_kwargs: dict | None = None,
        model_size: str = "base",
        pretrained: bool = True,
        vit_pretrained: bool | None = None,
        vit_name: str = "vit_base_patch16_224.mae",
        vit_checkpoint: str | None = None,
        text_name: str = "ViT-B-16",
        text_pretrained_tag: str | None = "openai",
        text_checkpoint: str | None = None,
        text_quick_gelu: bool | None = None,
        image_size: int = 224,
        patch_size: int | None = None,
        vit_width: int | None = None,
        vit_depth: int | None = None,
        vit_heads: int | None = None,
        text_width: int | None = None,
        text_layers: int | None = None,
        text_heads: int | None = None,
        decoder_width: int | None = None,
        decoder_heads: int | None = None,
        decoder_ffn: int | None = None,
        decoder_memory: str = "all",
        decoder_upsample: str = "patch",
        lr: float = 1.5e-4,
        method_lr_scale: float = 1.0,
        weight_decay: float = 0.05,
        warmup_steps: int = 500,
        lr_decay_steps: int = 10000,
        lr_decay_gamma: float = 0.1,
        centre_error_per_batch: int = 32,
        loss: str = "mse",
    ):
        """
        Args:
            method: registry name (pt_deep, pt_shallow, full, decoder_only, adapter, lora, side, xattn, mam).
            method_kwargs: the method's own options, e.g. {depth: 6, location: top} for pt_deep.
            model_size: 'base' (ViT-B/16 + CLIP ViT-B-16 text) or 'tiny' (test widths).
            pretrained: download weights by name (vit_name, text_pretrained_tag) unless a local
                checkpoint file is given; false = random init (tests).
            vit_pretrained: the ViT's own switch (None = `pretrained`); false with pretrained
                text keeps a random ViT (the random-backbone ablation, no download).
            vit_checkpoint / text_checkpoint: local .pth/.safetensors files (always loaded when set).
            text_quick_gelu: the CLIP text layers' activation: true = QuickGELU (what OpenAI's
                CLIP weights were trained with), false = GELU, None = what `text_pretrained_tag`
                implies when pretrained weights are used (GELU for random weights). Checkpoints
                store the resolved value, so a reload builds the same architecture offline.
            image_size: square input size; filled from the datamodule by `python -m affordflow.fit`.
            decoder_memory: 'all' (prompt/text + image tokens) or 'image' (image tokens only).
            decoder_upsample: 'patch' (each query maps to its patch's pixels) or 'image_guided'
                (plus a per-pixel map from a shallow conv net on the image, weighted by the
                decoder per patch; affordflow/peft/upsample.py) or 'mask_embedding' (plus a
                U-Net's per-pixel features read out by one text-conditioned vector per row,
                1.56M parameters; affordflow/peft/mask_embedding.py).
            method_lr_scale: the method's trainable parameters (prompts, text layers, adapters,
                the ViT under full fine-tuning: everything but the decoder) train at
                lr * method_lr_scale, the decoder at lr.
            warmup_steps, lr_decay_steps, lr_decay_gamma: linear warmup, then the lr is
                multiplied by gamma every lr_decay_steps optimizer steps.
            centre_error_per_batch: the GMM centre error (a mixture fit per map) is computed on
                the first this-many maps of each validation batch; 0 turns it off.
            loss: 'mse' (the paper's: the decoder outputs the heatmap) or 'focal' (CenterNet's
                focal loss: the decoder outputs logits, the heatmap is their sigmoid);
                affordflow/peft/losses.py.
        """
        super().__init__()
        if loss not in HEATMAP_LOSSES:
            raise ValueError(f"loss must be one of {HEATMAP_LOSSES}; got {loss!r}")
        if not (isinstance(method_lr_scale, (int, float)) and method_lr_scale > 0):
            raise ValueError(f"method_lr_scale must be a positive number; got {method_lr_scale!r}")
        if model_size not in MODEL_SIZES:
            raise ValueError(f"model_size must be one of {sorted(MODEL_SIZES)}; got {model_size!r}")
        self.save_hyperparameters()
        explicit = dict(vit_width=vit_width, vit_depth=vit_depth, vit_heads=vit_heads, text_width=text_width,
                        text_layers=text_layers, text_heads=text_heads, decoder_width=decoder_width,
                        decoder_heads=decoder_heads, decoder_ffn=decoder_ffn)
        sizes = {k: (v if v is not None else MODEL_SIZES[model_size][k]) for k, v in explicit.items()}

        vit = create_vit(vit_name, pretrained=pretrained if vit_pretrained is None else vit_pretrained, checkpoint=vit_checkpoint, image_size=image_size,
                         width=sizes["vit_width"], depth=sizes["vit_depth"], heads=sizes["vit_heads"],
                         patch_size=patch_size)
        if text_quick_gelu is None:
            text_quick_gelu = tag_uses_quick_gelu(text_name, text_pretrained_tag) if pretrained else False
        # the resolved activation is part of the architecture: on_save_checkpoint stores it
        self.text_quick_gelu = bool(text_quick_gelu)
        text = create_text_tower(text_name, pretrained_tag=text_pretrained_tag if pretrained else None,
                                 checkpoint=text_checkpoint, width=sizes["text_width"],
                                 layers=sizes["text_layers"], heads=sizes["text_heads"],
                                 quick_gelu=self.text_quick_gelu)
        self.method = AFFORDANCE_METHODS.build(method, method_kwargs, vit=vit, text=text)
        grid = vit.patch_embed.grid_size
        if grid[0] != grid[1]:
            raise ValueError(f"square images are expected; the ViT patch grid is {grid}")
        self.image_size = image_size
        # the ViT's weights expect its own input normalisation (ImageNet mean/std for MAE, 0.5 for augreg)
        pixel_cfg = getattr(vit, "pretrained_cfg", None) or {}
        mean, std = pixel_cfg.get("mean", (0.485, 0.456, 0.406)), pixel_cfg.get("std", (0.229, 0.224, 0.225))
        self.register_buffer("pixel_mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        self.decoder = HeatmapDecoder(
            vision_width=vit.embed_dim, grid_size=grid[0], patch_size=vit.patch_embed.patch_size[0],
            width=sizes["decoder_width"], heads=sizes["decoder_heads"], ffn_width=sizes["decoder_ffn"],
            memory=decoder_memory, upsample=decoder_upsample,
        )
        self.loss_name = loss
        if loss == "focal":
            torch.nn.init.constant_(self.decoder.to_pixels.bias, FOCAL_INITIAL_BIAS)
        # epoch metrics, exact over batches and ranks (test_* are filled by trainer.test)
        per_batch = centre_error_per_batch if centre_error_per_batch > 0 else None
        self.val_heatmap_mse, self.test_heatmap_mse = HeatmapMSE(), HeatmapMSE()
        self.val_centre_error = CentreError(max_per_batch=per_batch) if per_batch else None
        self.test_centre_error = CentreError()

    # ---- model ---------------------------------------------------------------------------
    def features(self, images: torch.Tensor, texts: list[str]) -> AffordanceFeatures:
        if images.shape[-1] != self.image_size or images.shape[-2] != self.image_size:
            raise ValueError(
                f"the model was built for {self.image_size}x{self.image_size} images, got "
                f"{tuple(images.shape[-2:])}; set model image_size and data image_size to the same value"
            )
        images = (images - self.pixel_mean) / self.pixel_std
        features = self.method(images, self.method.text.tokenize(texts))
        features.pixels = images
        return features

    def forward(self, images: torch.Tensor, texts: list[str]) -> torch.Tensor:
        """(B, 3, S, S) images in [0, 1] + B instructions -> (B, S, S) heatmaps."""
        return self.heatmap_from_decoder(self.decoder(self.features(images, texts)))

    def heatmap_from_decoder(self, output: torch.Tensor) -> torch.Tensor:
        """The decoder's output is the heatmap under the MSE loss and its logits under focal."""
        return torch.sigmoid(output) if self.loss_name == "focal" else output

    @torch.no_grad()
    def predict_heatmap(self, images: torch.Tensor, texts: list[str]) -> torch.Tensor:
        """Eval-mode prediction without gradients (used for heatmap observation channels)."""
        was_training = self.training
        self.eval()
        try:
            return self(images.to(self.device, torch.float32), list(texts))
        finally:
            self.train(was_training)

    @staticmethod
    def pooled_embedding(features: AffordanceFeatures) -> torch.Tensor:
        """Mean of the pre-decoder image-patch tokens: what the t-SNE callback plots. Prompt and
        text tokens are left out: they differ by task whatever the ViT learned, so including
        them would make the plot cluster by task by construction."""
        return features.image_tokens.float().mean(dim=1)

    # ---- training --------------------------------------------------------------------------
    def on_fit_start(self) -> None:
        trainable, total = count_parameters(self)
        rank_zero_info(f"affordance model {self.hparams.method}: {trainable:,} trainable of {total:,} parameters")
        for logger in self.loggers:
            logger.log_metrics({"model/trainable_params": trainable, "model/total_params": total}, step=0)

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        output = self.decoder(self.features(batch["image"], batch["text"]))
        if self.loss_name == "focal":
            loss = focal_heatmap_loss(output, batch["heatmap"])
        else:
            loss = F.mse_loss(output.float(), batch["heatmap"].float())
        self.log("train/loss", loss, prog_bar=True, batch_size=len(batch["text"]))
        return loss

    def _evaluate(self, batch: dict[str, Any], stage: str) -> dict[str, torch.Tensor]:
        features = self.features(batch["image"], batch["text"])
        prediction = self.heatmap_from_decoder(self.decoder(features)).float()
        target = batch["heatmap"].float()
        batch_size = len(batch["text"])
        mse, centre = getattr(self, f"{stage}_heatmap_mse"), getattr(self, f"{stage}_centre_error")
        mse.update(prediction, target)
        self.log(f"{stage}/heatmap_mse", mse, prog_bar=True, batch_size=batch_size)
        if centre is not None:
            parts = {k: batch[k] for k in ("parts_uv", "n_parts") if k in batch}
            centre.update(prediction, target, **parts)
            self.log(f"{stage}/centre_error_px", centre, batch_size=batch_size)
        return {"prediction": prediction, "embedding": self.pooled_embedding(features)}

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, torch.Tensor]:
        """Heatmap MSE of every map and the centre error of the first centre_error_per_batch."""
        return self._evaluate(batch, "val")

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, torch.Tensor]:
        """Heatmap MSE and centre error of every map (`trainer.test`)."""
        return self._evaluate(batch, "test")

    def configure_optimizers(self):
        lr = self.hparams.lr
        method_parameters = [p for p in self.method.parameters() if p.requires_grad]
        method_ids = {id(p) for p in method_parameters}
        other_parameters = [p for p in self.parameters() if p.requires_grad and id(p) not in method_ids]
        groups = [{"params": other_parameters, "lr": lr}]
        if method_parameters:  # a method may train nothing but the decoder
            groups.append({"params": method_parameters, "lr": lr * self.hparams.method_lr_scale})
        optimizer = torch.optim.AdamW(groups, lr=lr, weight_decay=self.hparams.weight_decay)
        warmup, decay_steps, gamma = self.hparams.warmup_steps, self.hparams.lr_decay_steps, self.hparams.lr_decay_gamma

        def lr_factor(step: int) -> float:
            warm = min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0
            return warm * gamma ** math.floor(step / decay_steps)

        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # the state dict holds every weight: reloading must not download or need the original
        # files, but must build the same architecture (the text activation followed the tag)
        hparams = checkpoint.get("hyper_parameters")
        if hparams is not None:
            hparams.update(pretrained=False, vit_pretrained=False, vit_checkpoint=None, text_checkpoint=None,
                           text_quick_gelu=self.text_quick_gelu)
