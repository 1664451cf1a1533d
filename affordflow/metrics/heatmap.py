"""Affordance heatmap metrics: MSE and the GMM centre error in pixels.

Centre error (as in the paper): treat the predicted heatmap as a density over pixels, fit
a Gaussian mixture with as many components as the task has labelled parts, match the
component means to the ground-truth part centres with the Hungarian algorithm and
average the matched distances. Pixel coordinates are continuous (u = column, v = row),
pixel (i, j) centred at (j + 0.5, i + 0.5), the convention of the ADL data.

`HeatmapMSE` and `CentreError` are the same measures as torchmetrics Metrics (exact over
batches and DDP ranks); AffordanceModule's validation and test use them.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits
from torchmetrics import Metric

GMM_SAMPLES = 2000  # pixels drawn from the heatmap density for one fit
BACKGROUND_FLOOR = 0.1  # values below this fraction of the map's maximum count as background


def heatmap_mse(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error over every pixel of every map."""
    if prediction.shape != target.shape:
        raise ValueError(f"prediction {tuple(prediction.shape)} and target {tuple(target.shape)} shapes differ")
    return F.mse_loss(prediction.float(), target.float())


def gmm_centres(heatmap: np.ndarray, n_components: int, seed: int = 0) -> np.ndarray:
    """(n_components, 2) (u, v) means of a Gaussian mixture fitted to a (H, W) heatmap.

    The map (clipped at 0, background below BACKGROUND_FLOOR x max removed) is sampled as
    a density; each draw is placed uniformly inside its pixel. A map with no mass gives
    every centre at the image centre.
    """
    heatmap = np.asarray(heatmap, dtype=np.float64)
    h, w = heatmap.shape
    density = np.clip(heatmap, 0.0, None)
    peak = density.max()
    if not np.isfinite(peak) or peak <= 0:
        return np.tile([w / 2, h / 2], (n_components, 1))
    density = np.where(density >= BACKGROUND_FLOOR * peak, density, 0.0).ravel()
    rng = np.random.default_rng(seed)
    flat = rng.choice(density.size, size=GMM_SAMPLES, p=density / density.sum())
    points = np.stack([flat % w, flat // w], axis=1) + rng.random((GMM_SAMPLES, 2))
    gmm = GaussianMixture(n_components=n_components, covariance_type="full", init_params="k-means++", random_state=seed)
    # one thread: these fits are tiny, and BLAS/OpenMP thread start-up made them 20x slower
    with threadpool_limits(limits=1):
        return gmm.fit(points).means_


def matched_distances(fitted: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(n,) pixel distances between fitted centres and `centres` (n, 2), matched one-to-one by
    the Hungarian algorithm."""
    cost = np.linalg.norm(fitted[:, None, :] - centres[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols]


def centre_error(heatmap: np.ndarray, centres: np.ndarray) -> float:
    """Mean pixel distance between the GMM centres of `heatmap` and `centres` (n, 2),
    matched one-to-one by the Hungarian algorithm."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    if len(centres) == 0:
        raise ValueError("centre_error needs at least one ground-truth centre")
    return float(matched_distances(gmm_centres(heatmap, len(centres)), centres).mean())


def heatmap_peaks(target: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """(n, 2) (u, v) centres of the local maxima above `threshold` x max of a label map:
    the part centres of a sum of separated Gaussian blobs. A flat top (blobs clipped at 1
    where they overlap) counts as one peak, at its centroid."""
    t = torch.as_tensor(np.asarray(target, dtype=np.float32))[None, None]
    is_max = (t == F.max_pool2d(t, 5, stride=1, padding=2)) & (t >= threshold * t.max()) & (t > 0)
    labels, n = ndimage.label(is_max[0, 0].numpy(), structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros((0, 2))
    rows_cols = np.array(ndimage.center_of_mass(np.ones_like(labels), labels, range(1, n + 1)))
    return rows_cols[:, ::-1] + 0.5


def batch_centre_error(prediction: torch.Tensor, parts_uv: torch.Tensor, n_parts: torch.Tensor) -> torch.Tensor:
    """(B,) centre errors of (B, H, W) predictions against (B, P, 2) padded part centres."""
    maps = prediction.detach().float().cpu().numpy()
    uv = parts_uv.detach().cpu().numpy()
    counts = n_parts.detach().cpu().numpy()
    return torch.tensor([centre_error(m, c[:n]) for m, c, n in zip(maps, uv, counts)], dtype=torch.float32)


def heatmap_metrics(
    prediction: torch.Tensor,
    target: torch.Tensor,
    parts_uv: torch.Tensor | None = None,
    n_parts: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """{"heatmap_mse", "centre_error_px"} of a batch of (B, H, W) maps.

    Ground-truth centres are `parts_uv`/`n_parts` when given (the ADL batch has them),
    else the peaks of each target map.
    """
    metrics = {"heatmap_mse": heatmap_mse(prediction, target)}
    if parts_uv is not None and n_parts is not None:
        errors = batch_centre_error(prediction, parts_uv, n_parts)
    else:
        maps, targets = prediction.detach().float().cpu().numpy(), target.detach().float().cpu().numpy()
        per_map = [(m, heatmap_peaks(t)) for m, t in zip(maps, targets)]
        errors = torch.tensor([centre_error(m, c) for m, c in per_map if len(c)], dtype=torch.float32)
    if len(errors):
        metrics["centre_error_px"] = errors.mean()
    return metrics


class HeatmapMSE(Metric):
    """Mean squared error over every pixel of every map seen, as a torchmetrics Metric: the
    sums are states reduced by addition, so the value equals `heatmap_mse` of the whole set
    across batches and DDP ranks."""

    higher_is_better = False
    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, prediction: torch.Tensor, target: torch.Tensor) -> None:
        if prediction.shape != target.shape:
            raise ValueError(f"prediction {tuple(prediction.shape)} and target {tuple(target.shape)} shapes differ")
        self.total += (prediction.detach().double() - target.detach().double()).pow(2).sum().to(self.total)
        self.count += target.numel()

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp_min(1)).float()


class CentreError(Metric):
    """Mean GMM centre error (pixels) over every map seen, as a torchmetrics Metric.

    Ground-truth centres are `parts_uv`/`n_parts` when given (the ADL batch has them), else
    the peaks of each target map (maps without a peak are skipped). `max_per_batch` (None =
    all) fits only the first that-many maps of each update, because every map costs a
    mixture fit on the CPU."""

    higher_is_better = False
    full_state_update = False

    def __init__(self, max_per_batch: int | None = None, **kwargs):
        super().__init__(**kwargs)
        if max_per_batch is not None and max_per_batch < 1:
            raise ValueError(f"max_per_batch must be >= 1 or None (all maps), got {max_per_batch}")
        self.max_per_batch = max_per_batch
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, prediction: torch.Tensor, target: torch.Tensor | None = None,
               parts_uv: torch.Tensor | None = None, n_parts: torch.Tensor | None = None) -> None:
        n = len(prediction) if self.max_per_batch is None else min(self.max_per_batch, len(prediction))
        if parts_uv is not None and n_parts is not None:
            errors = batch_centre_error(prediction[:n], parts_uv[:n], n_parts[:n])
        elif target is not None:
            maps, targets = prediction[:n].detach().float().cpu().numpy(), target[:n].detach().float().cpu().numpy()
            per_map = [(m, heatmap_peaks(t)) for m, t in zip(maps, targets)]
            errors = torch.tensor([centre_error(m, c) for m, c in per_map if len(c)], dtype=torch.float64)
        else:
            raise ValueError("CentreError.update needs the part centres (parts_uv, n_parts) or the target maps")
        self.total += errors.double().sum().to(self.total)
        self.count += len(errors)

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp_min(1)).float()
