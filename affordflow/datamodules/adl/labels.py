"""Affordance labels: 2D Gaussian blobs centred on the projected task parts."""

from __future__ import annotations

import numpy as np

# blob standard deviation as a fraction of the image size (6.7 px at 224)
SIGMA_FRACTION = 0.03


def gaussian_blob(center_uv: np.ndarray, size: int, sigma: float) -> np.ndarray:
    """(size, size) map with peak 1 at the continuous pixel coordinate `center_uv`.

    Pixel (i, j) is evaluated at its centre (j + 0.5, i + 0.5), the convention of render.py.
    """
    coords = np.arange(size) + 0.5
    along_u = np.exp(-((coords - center_uv[0]) ** 2) / (2 * sigma**2))
    along_v = np.exp(-((coords - center_uv[1]) ** 2) / (2 * sigma**2))
    return np.outer(along_v, along_u).astype(np.float32)  # separable: rows are v, columns u


def part_heatmaps(
    parts_uv: np.ndarray, n_parts: int, size: int, sigma: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-part maps (P, size, size) (zeros past n_parts) and their sum clipped to [0, 1].

    sigma: blob standard deviation in pixels, default SIGMA_FRACTION x size.
    """
    sigma = SIGMA_FRACTION * size if sigma is None else sigma
    per_part = np.zeros((len(parts_uv), size, size), dtype=np.float32)
    for k in range(n_parts):
        per_part[k] = gaussian_blob(parts_uv[k], size, sigma)
    # clipped so overlapping blobs still give a target in [0, 1] for the MSE loss
    return per_part, np.clip(per_part.sum(0), 0.0, 1.0)
