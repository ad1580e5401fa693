"""Illumination correction: a smooth background (vignetting, a tilted light sheet) fitted to the
background pixels and removed, and the pixel noise level of the corrected image."""

from __future__ import annotations

import math

import numpy as np

from lcewarp.tracking.errors import TrackingInputError, require


def _polynomial_terms(x: np.ndarray, y: np.ndarray, degree: int) -> list[np.ndarray]:
    """Monomials x^i y^j with i + j <= degree (broadcast over x and y)."""
    return [x**i * y**j for total in range(degree + 1) for j in range(total + 1) for i in [total - j]]


def robust_noise_sigma(image: np.ndarray) -> float:
    """Standard deviation of pixel noise, from the median absolute difference of neighbours.

    Differences of neighbouring pixels cancel the smooth image content, and the median
    ignores the few large differences at post edges. Same units as ``image``.
    """
    diffs = np.abs(np.diff(image, axis=1)).ravel()
    if diffs.size == 0:
        return 0.0
    # For Gaussian noise, median |a - b| = 0.6745 * sqrt(2) * sigma.
    return float(np.median(diffs) / (0.6745 * math.sqrt(2.0)))


def correct_illumination(
    image: np.ndarray, degree: int = 2, polarity: str = "bright", iterations: int = 4
) -> np.ndarray:
    """Remove a smooth background so posts stand out on a flat, zero background.

    Uneven illumination (vignetting, a tilted light sheet) is modelled as a polynomial of
    total degree ``degree`` in x, y over the frame, fitted by least squares to the
    *background* pixels only: fit, classify pixels with Otsu's threshold on the residual,
    refit on what is below it, repeat. Fitting on a subsampled grid keeps it cheap; the
    background is smooth, so nothing is lost.

    ``polarity`` is ``"bright"`` for posts brighter than the background (fluorescence) or
    ``"dark"`` (bright field); the returned image always has posts positive.

    Returns the corrected image ``(H, W)``: intensity units of the input, background ~0,
    posts positive.
    """
    skimage_filters = require("skimage.filters")
    if polarity not in ("bright", "dark"):
        raise TrackingInputError(f"polarity must be 'bright' or 'dark', got '{polarity}'")
    signed = image if polarity == "bright" else -image
    height, width = signed.shape
    if degree < 0:
        return signed - np.median(signed)

    step = max(1, min(height, width) // 96)
    rows = np.arange(0, height, step)
    cols = np.arange(0, width, step)
    # Normalised coordinates in [-1, 1] keep the least-squares problem well conditioned.
    y_norm = 2.0 * rows / max(height - 1, 1) - 1.0
    x_norm = 2.0 * cols / max(width - 1, 1) - 1.0
    grid_x, grid_y = np.meshgrid(x_norm, y_norm)
    design = np.stack([t.ravel() for t in _polynomial_terms(grid_x, grid_y, degree)], axis=1)
    sample = signed[np.ix_(rows, cols)].ravel()

    background = np.ones(sample.size, bool)
    coefficients = np.zeros(design.shape[1])
    for _ in range(iterations):
        coefficients, *_ = np.linalg.lstsq(design[background], sample[background], rcond=None)
        residual = sample - design @ coefficients
        if np.ptp(residual) <= 0:
            break
        otsu = skimage_filters.threshold_otsu(residual)
        below = residual < otsu
        if not below.any():
            break
        # Keep out the blurred skirts of the posts too: cut halfway between the background
        # level and Otsu's threshold.
        cut = 0.5 * (np.median(residual[below]) + otsu)
        new_background = residual < cut
        if new_background.sum() < design.shape[1] or np.array_equal(new_background, background):
            break
        background = new_background

    y_full = (2.0 * np.arange(height) / max(height - 1, 1) - 1.0)[:, None]
    x_full = (2.0 * np.arange(width) / max(width - 1, 1) - 1.0)[None, :]
    fitted = sum(c * t for c, t in zip(coefficients, _polynomial_terms(x_full, y_full, degree)))
    return signed - np.broadcast_to(fitted, signed.shape)
