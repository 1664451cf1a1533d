"""Heatmap training losses.

- 'mse' (the paper's): the decoder's output is the heatmap; mean squared error against the
  label map. On maps that are mostly zero its gradient is dominated by the background, and
  under uncertainty its optimum is a blurred map.
- 'focal': CenterNet's penalty-reduced pixel-wise focal loss (Zhou et al. 2019, eq. 1).
  The decoder's output is a logit per pixel and the heatmap is its sigmoid. Peak pixels of
  the label map are positives; every other pixel is a negative whose penalty is reduced
  near a peak by (1 - target)^beta. Easy negatives (confident background) contribute
  almost nothing, so the gradient concentrates on the parts and on the confusable places.
  The sum is normalised by the number of peaks.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

HEATMAP_LOSSES = ("mse", "focal")
FOCAL_ALPHA = 2.0
FOCAL_BETA = 4.0
PEAK_THRESHOLD = 0.5  # a label pixel is a peak when it is its 3x3 maximum and above this
# sigmoid(-4.6) = 0.01: the logit head starts near the all-zero map (targets are sparse)
FOCAL_INITIAL_BIAS = -4.6


def peak_mask(target: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: the label pixels that are local 3x3 maxima above PEAK_THRESHOLD."""
    pooled = F.max_pool2d(target[:, None], 3, stride=1, padding=1)[:, 0]
    return (target == pooled) & (target >= PEAK_THRESHOLD)


def focal_heatmap_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Penalty-reduced focal loss of (B, H, W) logits against (B, H, W) label maps in [0, 1]."""
    if logits.shape != target.shape:
        raise ValueError(f"logits {tuple(logits.shape)} and target {tuple(target.shape)} shapes differ")
    logits, target = logits.float(), target.float()
    positive = peak_mask(target)
    probability = torch.sigmoid(logits)
    # log(p) and log(1 - p) from the logits: stable where p saturates
    log_p, log_not_p = F.logsigmoid(logits), F.logsigmoid(-logits)
    positive_term = (1 - probability) ** FOCAL_ALPHA * log_p
    negative_term = (1 - target) ** FOCAL_BETA * probability ** FOCAL_ALPHA * log_not_p
    total = torch.where(positive, positive_term, negative_term).sum()
    return -total / positive.sum().clamp_min(1)
