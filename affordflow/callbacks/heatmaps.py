"""Affordance media: predicted vs ground-truth heatmap overlays, and a t-SNE of embeddings.

At the end of a validation epoch (every `every_n_epochs`) the callback writes
`<log dir>/affordance_media/overlays_epoch{E}.png` (a few validation images, ground truth
and prediction side by side) and `tsne_epoch{E}.png` (t-SNE of the mean pre-decoder
image-patch token, one colour per task, as in the paper's t-SNE figure; prompt and text
tokens are left out, since they would separate the tasks whatever the ViT learned). With a WandbLogger attached
both go to wandb as images too. Works with `AffordanceModule.validation_step`, whose
output holds "prediction" (B, S, S) and "embedding" (B, D).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.loggers import WandbLogger


class AffordanceHeatmapCallback(L.Callback):
    def __init__(self, num_images: int = 4, every_n_epochs: int = 1, tsne_max_points: int = 500):
        super().__init__()
        if num_images < 1 or every_n_epochs < 1 or tsne_max_points < 1:
            raise ValueError("num_images, every_n_epochs and tsne_max_points must all be >= 1")
        self.num_images = num_images
        self.every_n_epochs = every_n_epochs
        self.tsne_max_points = tsne_max_points
        self._reset()
        self.saved_paths: list[Path] = []

    def _reset(self) -> None:
        self._examples: dict[str, list] = {"image": [], "target": [], "prediction": [], "text": []}
        self._embeddings: list[np.ndarray] = []
        self._task_ids: list[np.ndarray] = []
        self._texts_by_task: dict[int, str] = {}

    def _active(self, trainer: L.Trainer) -> bool:
        # media are written once, by global rank zero
        return (trainer.is_global_zero and not trainer.sanity_checking
                and (trainer.current_epoch + 1) % self.every_n_epochs == 0)

    def on_validation_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._reset()

    def on_validation_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: dict, batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if not self._active(trainer) or not isinstance(outputs, dict):
            return
        have = sum(len(x) for x in self._examples["image"])
        take = min(self.num_images - have, len(batch["text"]))
        if take > 0:
            self._examples["image"].append(batch["image"][:take].float().cpu().numpy())
            self._examples["target"].append(batch["heatmap"][:take].float().cpu().numpy())
            self._examples["prediction"].append(outputs["prediction"][:take].float().cpu().numpy())
            self._examples["text"].extend(batch["text"][:take])
        if sum(len(e) for e in self._embeddings) < self.tsne_max_points:
            self._embeddings.append(outputs["embedding"].float().cpu().numpy())
            task_ids = batch["task_id"].cpu().numpy()
            self._task_ids.append(task_ids)
            for task_id, text in zip(task_ids.tolist(), batch["text"]):
                self._texts_by_task.setdefault(int(task_id), text)

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not self._active(trainer) or not self._examples["image"]:
            return
        out_dir = Path(trainer.log_dir or trainer.default_root_dir) / "affordance_media"
        out_dir.mkdir(parents=True, exist_ok=True)
        epoch = trainer.current_epoch
        figures = {"affordance/overlays": self._draw_overlays(out_dir / f"overlays_epoch{epoch}.png")}
        embeddings = np.concatenate(self._embeddings)[: self.tsne_max_points]
        task_ids = np.concatenate(self._task_ids)[: self.tsne_max_points]
        if len(embeddings) >= 3:  # t-SNE needs a few points
            figures["affordance/tsne"] = self._draw_tsne(embeddings, task_ids, out_dir / f"tsne_epoch{epoch}.png")
        self.saved_paths.extend(figures.values())
        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                for key, path in figures.items():
                    logger.log_image(key=key, images=[str(path)], step=trainer.global_step)

    def _draw_overlays(self, path: Path) -> Path:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        images = np.concatenate(self._examples["image"]).transpose(0, 2, 3, 1).clip(0, 1)
        targets = np.concatenate(self._examples["target"])
        predictions = np.concatenate(self._examples["prediction"])
        rows = len(images)
        colormap = plt.get_cmap("jet")
        fig, axes = plt.subplots(rows, 2, figsize=(6, 3 * rows), squeeze=False)
        for row in range(rows):
            for col, (title, heatmap) in enumerate((("ground truth", targets[row]), ("prediction", predictions[row]))):
                ax = axes[row, col]
                ax.imshow(images[row])
                ax.imshow(self._heat_layer(heatmap, scale=float(targets[row].max()), colormap=colormap))
                ax.set_title(f"{title}: {self._examples['text'][row]}", fontsize=8)
                ax.axis("off")
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path

    @staticmethod
    def _heat_layer(heatmap: np.ndarray, scale: float, colormap) -> np.ndarray:
        """RGBA layer whose opacity follows the heat, so cold pixels leave the image visible.

        Both maps of a row share the ground truth's scale, so their colours compare."""
        level = np.clip(heatmap / max(scale, 1e-6), 0.0, 1.0)
        layer = colormap(level)
        layer[..., 3] = 0.8 * level
        return layer

    def _draw_tsne(self, embeddings: np.ndarray, task_ids: np.ndarray, path: Path) -> Path:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from sklearn.manifold import TSNE

        perplexity = float(min(30, len(embeddings) - 1))
        points = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=0).fit_transform(embeddings)
        fig, ax = plt.subplots(figsize=(8, 5))
        colours = plt.get_cmap("tab10")
        for index, task_id in enumerate(sorted(set(task_ids.tolist()))):
            chosen = task_ids == task_id
            ax.scatter(points[chosen, 0], points[chosen, 1], s=12, color=colours(index % 10),
                       label=self._texts_by_task.get(task_id, str(task_id)))
        ax.set_title("t-SNE of pre-decoder image-token embeddings")
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path
