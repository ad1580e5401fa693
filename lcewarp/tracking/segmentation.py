"""Segmentation: the posts of one frame as connected components of the thresholded, corrected
image, and the sub-pixel boundary of each post's top face."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lcewarp.tracking.errors import require
from lcewarp.tracking.illumination import correct_illumination, robust_noise_sigma


@dataclass
class Detection:
    """One connected component of the thresholded frame (a post candidate).

    ``centroid_px`` is in image coordinates ``(col, row)`` px, ``area_px`` in px^2,
    ``bbox`` is ``(row_min, col_min, row_max, col_max)`` (max exclusive) and ``label`` the
    component's value in the label image. ``at_border`` is true when the component reaches
    within the border margin of the image: the post is cut by the frame edge and its fit
    would be biased, so it is reported, not fitted.
    """

    label: int
    centroid_px: np.ndarray
    area_px: float
    bbox: tuple[int, int, int, int]
    at_border: bool


@dataclass
class FrameSegmentation:
    """Segmentation of one frame: the corrected and smoothed intensity, labels, components."""

    corrected: np.ndarray
    smoothed: np.ndarray
    labels: np.ndarray
    detections: list[Detection]
    threshold: float
    noise_sigma: float


def detect_posts(
    gray: np.ndarray,
    *,
    polarity: str = "bright",
    background_degree: int = 2,
    smooth_px: float = 1.0,
    min_area_px: float = 30.0,
    max_area_px: float = math.inf,
    min_snr: float = 5.0,
    border_margin_px: int = 2,
) -> FrameSegmentation:
    """Segment the posts of one grey frame into connected components.

    Steps: illumination correction (:func:`correct_illumination`), Gaussian smoothing with
    ``smooth_px`` (px, 0 disables), Otsu threshold -- but never less than ``min_snr`` times
    the pixel noise above the background, so that a frame with no post does not turn noise
    into components -- then 8-connected components, keeping those with an area between
    ``min_area_px`` and ``max_area_px`` (px^2). Components within ``border_margin_px`` (px)
    of the frame edge are flagged ``at_border``.
    """
    skimage_filters = require("skimage.filters")
    skimage_measure = require("skimage.measure")

    corrected = correct_illumination(gray, background_degree, polarity)
    noise_sigma = robust_noise_sigma(corrected)
    smoothed = skimage_filters.gaussian(corrected, sigma=smooth_px, preserve_range=True) if smooth_px > 0 else corrected
    otsu = skimage_filters.threshold_otsu(smoothed) if np.ptp(smoothed) > 0 else math.inf
    threshold = max(otsu, min_snr * noise_sigma)
    labels = skimage_measure.label(smoothed > threshold, connectivity=2)
    # Drop specks and oversized blobs in one pass, so that later steps see only candidates.
    areas = np.bincount(labels.ravel())
    rejected = (areas < min_area_px) | (areas > max_area_px)
    rejected[0] = False
    labels[rejected[labels]] = 0

    height, width = gray.shape
    detections = []
    for region in skimage_measure.regionprops(labels):
        row0, col0, row1, col1 = region.bbox
        at_border = (
            row0 < border_margin_px
            or col0 < border_margin_px
            or row1 > height - border_margin_px
            or col1 > width - border_margin_px
        )
        row_c, col_c = region.centroid
        detections.append(
            Detection(
                label=region.label,
                centroid_px=np.array([col_c, row_c]),
                area_px=float(region.area),
                bbox=(row0, col0, row1, col1),
                at_border=bool(at_border),
            )
        )
    return FrameSegmentation(corrected, smoothed, labels, detections, float(threshold), noise_sigma)


def _fit_plane(rows: np.ndarray, cols: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Least-squares plane ``a + b*row + c*col`` through samples, one outlier-trimming pass.

    The trimming (beyond 3 robust standard deviations) keeps specks and the neighbours'
    blurred skirts from tilting the plane.
    """
    design = np.column_stack([np.ones(rows.size), rows, cols]).astype(float)
    coefficients, *_ = np.linalg.lstsq(design, values, rcond=None)
    residual = values - design @ coefficients
    spread = 1.4826 * np.median(np.abs(residual - np.median(residual)))
    keep = np.abs(residual) <= 3 * spread if spread > 0 else np.ones(rows.size, bool)
    if keep.sum() >= 3 and not keep.all():
        coefficients, *_ = np.linalg.lstsq(design[keep], values[keep], rcond=None)
    return coefficients


def _local_planes(patch: np.ndarray, own: np.ndarray, others: np.ndarray):
    """(interior, background) intensity surfaces over a patch, as planes fitted to the pixels
    inside the post (eroded by 2 px) and around it (beyond 4 px of any post); background is
    None when fewer than 10 pixels are far enough from every post to fit it."""
    skimage_morphology = require("skimage.morphology")
    ndimage = require("scipy.ndimage")  # scipy comes with scikit-image

    interior = ndimage.binary_erosion(own, skimage_morphology.disk(2))
    if interior.sum() < 3:
        interior = own
    surroundings = ~ndimage.binary_dilation(own | others, skimage_morphology.disk(4))
    rows, cols = np.mgrid[0 : patch.shape[0], 0 : patch.shape[1]]

    def surface(mask):
        a, b, c = _fit_plane(rows[mask], cols[mask], patch[mask])
        return a + b * rows + c * cols

    return surface(interior), surface(surroundings) if surroundings.sum() >= 10 else None


def _enclosing_contour(patch: np.ndarray, centroid_rc: np.ndarray) -> np.ndarray | None:
    """The longest closed zero contour of a patch, ``(N, 2)`` (row, col) px without the repeated
    last point, if it encloses the component's centroid (a stray noise ring would not)."""
    skimage_measure = require("skimage.measure")

    best = None
    for contour in skimage_measure.find_contours(patch, 0.0):
        closed = len(contour) > 8 and np.allclose(contour[0], contour[-1])
        if closed and (best is None or len(contour) > len(best)):
            best = contour
    if best is None or not skimage_measure.points_in_poly(centroid_rc[None, :], best)[0]:
        return None
    return best[:-1]


def post_boundary(
    segmentation: FrameSegmentation, detection: Detection, pad_px: int = 8, level_fraction: float = 0.5
) -> np.ndarray | None:
    """Sub-pixel boundary of one post's top face, as ``(N, 2)`` image coordinates ``(col, row)`` px.

    The binary mask only tells which pixels belong to the post; its staircase edge would
    limit the fit to about a pixel. Instead the boundary is the iso-intensity contour
    (marching squares, linear interpolation between pixels) of the smoothed, corrected image
    where it crosses ``level_fraction`` of the way from the local background to the post's
    interior (0.5: halfway, where a symmetrically blurred step edge crosses exactly at the
    edge, whatever the blur). Interior and background are planes fitted to the pixels inside
    the post (eroded by 2 px) and around it (beyond 4 px), so contrast changing across the
    post does not shift the level. Neighbouring posts in the patch are blanked below the
    level so that their contours do not interfere. ``pad_px`` (px) is the margin of the
    patch around the component's bounding box.

    Returns ``None`` when no closed contour encloses the component (e.g. clipped by the
    frame) or the post is not brighter than its surroundings.
    """
    skimage_morphology = require("skimage.morphology")
    ndimage = require("scipy.ndimage")

    image = segmentation.smoothed
    labels = segmentation.labels
    height, width = image.shape
    row0, col0, row1, col1 = detection.bbox
    r0, c0 = max(row0 - pad_px, 0), max(col0 - pad_px, 0)
    r1, c1 = min(row1 + pad_px, height), min(col1 + pad_px, width)
    patch = image[r0:r1, c0:c1]
    patch_labels = labels[r0:r1, c0:c1]
    own = patch_labels == detection.label
    others = (patch_labels != 0) & ~own

    interior_surface, background_surface = _local_planes(patch, own, others)
    if background_surface is None:  # posts fill the patch: the frame's background level
        background_surface = np.full(patch.shape, float(np.median(image[labels == 0])))
    # Halfway between the local interior and background planes: under uneven illumination
    # the contrast changes across a post, and one level for the whole post would shift the
    # edges on the bright side outwards and on the dark side inwards (a biased centre).
    level_surface = background_surface + level_fraction * (interior_surface - background_surface)
    if not np.mean((interior_surface - background_surface)[own]) > 0:
        return None
    patch = patch - level_surface
    if others.any():
        patch[ndimage.binary_dilation(others, skimage_morphology.disk(3))] = float(patch.min()) - 1.0

    centroid_rc = np.array([detection.centroid_px[1] - r0, detection.centroid_px[0] - c0])
    points = _enclosing_contour(patch, centroid_rc)
    if points is None:
        return None
    return np.column_stack([points[:, 1] + c0, points[:, 0] + r0])
