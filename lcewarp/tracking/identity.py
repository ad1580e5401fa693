"""Identity tracking: every post followed from frame to frame under one number, measured where
its component is whole and fitted, marked lost (with the reason) where not."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from lcewarp.tracking.errors import TrackingInputError
from lcewarp.tracking.frames import iter_frames, to_grayscale
from lcewarp.tracking.result import FIT_FAILED, MISSING, OUT_OF_FRAME, TRACKED, TrackParameters, TrackResult
from lcewarp.tracking.segmentation import Detection, FrameSegmentation, detect_posts, post_boundary
from lcewarp.tracking.shapes import CircleFit, SquareFit, fit_circle, fit_square, image_to_xy, xy_to_image


@dataclass
class _Track:
    """State of one post while frames are processed (all in the y-up frame, px)."""

    first_frame: int
    last_xy: np.ndarray
    size_px: float
    last_fit: SquareFit | CircleFit
    last_reason: int = TRACKED
    records: dict = field(default_factory=dict)  # frame -> (reason, fit or None)

    def record(self, frame_index: int, reason: int, fit: SquareFit | CircleFit | None = None) -> None:
        """What this post is in a frame: tracked with its fit, or lost for a reason (no fit)."""
        self.records[frame_index] = (reason, fit)
        self.last_reason = reason
        if fit is not None:
            self.last_fit = fit
            self.last_xy = fit.center_xy

    def missed(self, frame_index: int) -> None:
        """No component within the gate: still out of frame if it left it, else missing."""
        self.record(frame_index, OUT_OF_FRAME if self.last_reason == OUT_OF_FRAME else MISSING)


def _grid_order(detections_xy: np.ndarray, sizes_px: np.ndarray) -> np.ndarray:
    """Order posts row by row (top to bottom), then left to right, as a person reads the image.

    Rows of posts are found as gaps: sorted by height, a new row starts where the next post
    is more than half a post size lower than the previous one -- so a slightly tilted grid
    still numbers row by row. ``detections_xy`` is ``(N, 2)`` px in the y-up frame.
    """
    if len(detections_xy) == 0:
        return np.zeros(0, int)
    size = max(float(np.median(sizes_px)), 1.0)
    rows = -detections_xy[:, 1]  # image row, growing downwards
    by_row = np.argsort(rows, kind="stable")
    band = np.zeros(len(rows), int)
    band[by_row] = np.concatenate([[0], np.cumsum(np.diff(rows[by_row]) > 0.5 * size)])
    return np.lexsort((detections_xy[:, 0], band))


def _fit_detection(segmentation, detection, post, previous, offset_colrow, pad_px, max_rms_fraction=0.05):
    """Boundary and shape fit of one detection; returns the fit in the y-up frame or None."""
    boundary = post_boundary(segmentation, detection, pad_px=pad_px)
    if boundary is None:
        return None
    points_xy = image_to_xy(boundary + offset_colrow)
    try:
        if post == "square":
            fit = fit_square(points_xy, initial=previous if isinstance(previous, SquareFit) else None)
        else:
            fit = fit_circle(points_xy)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not (fit.converged and np.all(np.isfinite(fit.center_xy))):
        return None
    # A good fit sits within the noise of the boundary; a much larger RMS means the component
    # is not one post of the expected shape (two posts merged, debris, a torn outline).
    size_px = 2 * (fit.half_edge if isinstance(fit, SquareFit) else fit.radius)
    if fit.rms_px > max(1.0, max_rms_fraction * size_px):
        return None
    return fit


def _roi_offset(roi, frame_shape) -> np.ndarray:
    """Full-image (col, row) px of the ROI's top-left pixel; raises if the ROI leaves the frame."""
    if roi is None:
        return np.zeros(2)
    x, y, w, h = roi
    height, width = frame_shape
    if x + w > width or y + h > height:
        raise TrackingInputError(
            f"roi x={x} y={y} w={w} h={h} px exceeds the frame of "
            f"{width} x {height} px (need x + w <= {width}, y + h <= {height})"
        )
    return np.array([x, y], float)


def _segment(gray: np.ndarray, parameters: TrackParameters) -> FrameSegmentation:
    """The posts of one grey frame, within the ROI, as the parameters ask (:func:`detect_posts`)."""
    if parameters.roi is not None:
        x, y, w, h = parameters.roi
        gray = gray[y : y + h, x : x + w]
    return detect_posts(
        gray,
        polarity=parameters.polarity,
        background_degree=parameters.background_degree,
        smooth_px=parameters.smooth_px,
        min_area_px=parameters.min_area_px,
        max_area_px=parameters.max_area_px,
        min_snr=parameters.min_snr,
        border_margin_px=parameters.border_margin_px,
    )


def _assign(tracks: list[_Track], centroids_xy: np.ndarray, gate_px: float | None) -> dict[int, int]:
    """Track index -> detection index: greedy on increasing distance (px), inside each post's gate
    (``gate_px``, or half the post's size), so that two posts never share a component."""
    assignment: dict[int, int] = {}
    if not tracks or not len(centroids_xy):
        return assignment
    last_xy = np.array([t.last_xy for t in tracks])
    distances = np.linalg.norm(last_xy[:, None, :] - centroids_xy[None, :, :], axis=-1)
    gates = np.array([gate_px if gate_px is not None else 0.5 * t.size_px for t in tracks])
    used_detections = set()
    for flat in np.argsort(distances, axis=None):
        track_index, detection_index = np.unravel_index(flat, distances.shape)
        distance = distances[track_index, detection_index]
        if distance > gates.max():
            break  # sorted: no later pair is inside any gate
        if distance > gates[track_index]:
            continue
        if track_index in assignment or detection_index in used_detections:
            continue
        assignment[int(track_index)] = int(detection_index)
        used_detections.add(int(detection_index))
    return assignment


def _follow(track: _Track, frame_index: int, detection: Detection, centroid_xy: np.ndarray, fit) -> None:
    """Record a known post in a frame from its matched component: fitted with
    ``fit(detection, previous)``, or the reason why it has no measurement."""
    if detection.at_border:
        track.record(frame_index, OUT_OF_FRAME)
        # Follow the cut post so that it keeps its number if it comes back whole.
        track.last_xy = centroid_xy
        return
    shape = fit(detection, previous=track.last_fit)
    if shape is None:
        track.record(frame_index, FIT_FAILED)
    else:
        track.record(frame_index, TRACKED, shape)


def _new_tracks(frame_index: int, detections: list[Detection], claimed: set, fit, post: str) -> list[_Track]:
    """New posts: the components fully inside the frame that no known post claimed and that fit
    the post's shape, numbered in reading order (:func:`_grid_order`)."""
    fits = [fit(d, previous=None) for i, d in enumerate(detections) if i not in claimed and not d.at_border]
    fits = [f for f in fits if f is not None]
    if not fits:
        return []
    xy = np.array([f.center_xy for f in fits])
    sizes = np.array([2 * (f.half_edge if post == "square" else f.radius) for f in fits])
    tracks = []
    for order_index in _grid_order(xy, sizes):
        shape = fits[order_index]
        size_px = float(sizes[order_index])
        track = _Track(first_frame=frame_index, last_xy=shape.center_xy, size_px=size_px, last_fit=shape)
        track.record(frame_index, TRACKED, shape)
        tracks.append(track)
    return tracks


def track_posts(
    frames: Iterable[np.ndarray],
    parameters: TrackParameters,
    progress: Callable[[int], None] | None = None,
) -> TrackResult:
    """Track all posts through a sequence of frames (arrays as from :func:`iter_frames`).

    Per frame: segmentation (:func:`detect_posts`), then identity: every known post takes
    the nearest component within its gate (px) of its last tracked position (greedy on
    increasing distance, so two posts never share a component). A matched component is
    fitted unless it touches the border; unmatched components that are fully inside start
    new posts. A post without a measurement gets ``lost_reason`` MISSING, or OUT_OF_FRAME if
    it was last seen at the border -- never an interpolated value.

    ``progress`` is called with the frame index after each frame (for long videos).
    """
    parameters.validate()
    tracks: list[_Track] = []
    frame_shape = None
    offset = np.zeros(2)
    n_frames = 0
    pad_px = int(math.ceil(3 * parameters.smooth_px)) + 6

    for frame_index, frame in enumerate(frames):
        if parameters.max_frames is not None and frame_index >= parameters.max_frames:
            break
        gray = to_grayscale(frame, parameters.channel)
        if frame_shape is None:
            frame_shape = gray.shape
            offset = _roi_offset(parameters.roi, frame_shape)
        elif gray.shape != frame_shape:
            raise TrackingInputError(
                f"frame {frame_index} is {gray.shape[1]} x {gray.shape[0]} px, "
                f"the first was {frame_shape[1]} x {frame_shape[0]} px"
            )
        segmentation = _segment(gray, parameters)
        detections = segmentation.detections
        centroids_xy = image_to_xy(np.array([d.centroid_px for d in detections]).reshape(-1, 2) + offset)
        fit = partial(_fit_detection, segmentation, post=parameters.post, offset_colrow=offset, pad_px=pad_px)

        assignment = _assign(tracks, centroids_xy, parameters.gate_px)
        for track_index, track in enumerate(tracks):
            k = assignment.get(track_index)
            if k is None:
                track.missed(frame_index)
            else:
                _follow(track, frame_index, detections[k], centroids_xy[k], fit)
        tracks += _new_tracks(frame_index, detections, set(assignment.values()), fit, parameters.post)
        n_frames = frame_index + 1
        if progress is not None:
            progress(frame_index)

    if frame_shape is None:
        raise TrackingInputError("the source holds no frames")
    return _assemble_result(tracks, n_frames, frame_shape, parameters)


def _assemble_result(tracks: list[_Track], n_frames: int, frame_shape, parameters: TrackParameters) -> TrackResult:
    """Turn per-track records into the (T, P) arrays of a :class:`TrackResult`."""
    n_posts = len(tracks)
    scale = parameters.um_per_px
    center_xy = np.full((n_frames, n_posts, 2), np.nan)
    rotation = np.full((n_frames, n_posts), np.nan)
    size = np.full((n_frames, n_posts), np.nan)
    rms = np.full((n_frames, n_posts), np.nan)
    reason = np.full((n_frames, n_posts), MISSING, dtype=np.int8)
    for p, track in enumerate(tracks):
        for frame_index, (code, fit) in track.records.items():
            reason[frame_index, p] = code
            if fit is None:
                continue
            center_xy[frame_index, p] = fit.center_xy
            rms[frame_index, p] = fit.rms_px
            if isinstance(fit, SquareFit):
                rotation[frame_index, p] = fit.rotation_deg
                size[frame_index, p] = 2 * fit.half_edge * scale
            else:
                size[frame_index, p] = 2 * fit.radius * scale
    # Frames before a post first appeared: it was not (yet) in view.
    lost = reason != TRACKED
    rest_xy = np.array([center_xy[t.first_frame, p] for p, t in enumerate(tracks)]).reshape(n_posts, 2)
    rest_rotation = np.array([rotation[t.first_frame, p] for p, t in enumerate(tracks)]).reshape(n_posts)
    tip = np.zeros((n_frames, n_posts, 3))
    tip[..., :2] = (center_xy - rest_xy[None]) * scale
    tip[lost] = np.nan
    twist = rotation - rest_rotation[None]
    twist[lost] = np.nan
    return TrackResult(
        time=np.arange(n_frames) / parameters.fps,
        tip=tip,
        twist=twist,
        rest_centers=rest_xy * scale,
        lost=lost,
        lost_reason=reason,
        center_px=xy_to_image(center_xy),
        rotation_deg=rotation,
        size_um=size,
        fit_rms_px=rms,
        frame_shape=tuple(int(s) for s in frame_shape),
        parameters=parameters,
    )


def track_source(
    source: str | Path, parameters: TrackParameters, progress: Callable[[int], None] | None = None
) -> TrackResult:
    """Track the posts of a video file, TIFF stack, image or image folder (see :func:`iter_frames`)."""
    parameters.validate()
    return track_posts(iter_frames(source), parameters, progress=progress)
