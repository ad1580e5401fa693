"""What a tracking run takes (:class:`TrackParameters`) and what it gives (:class:`TrackResult`),
with the codes of why a post has no measurement in a frame."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lcewarp.tracking.errors import TrackingInputError

# Codes of the ``lost_reason`` dataset: why a post has no measurement in a frame.
TRACKED, MISSING, OUT_OF_FRAME, FIT_FAILED = 0, 1, 2, 3
LOST_REASONS = {
    TRACKED: "tracked",
    MISSING: "missing: no component within the gate of the last known position",
    OUT_OF_FRAME: "at the image/ROI border (not fitted) or gone after touching it",
    FIT_FAILED: "boundary could not be extracted or the fit did not converge",
}


@dataclass
class TrackParameters:
    """Everything that determines a tracking run (stored with the result).

    ``post``: ``"square"`` or ``"circle"``; ``um_per_px``: image scale (um/px);
    ``fps``: frame rate (1/s); ``roi``: ``(x, y, w, h)`` px -- left column, top row, width,
    height of the analysed region, or ``None`` for the whole frame; ``channel``,
    ``polarity``, ``background_degree``, ``smooth_px`` (px), ``min_area_px`` and
    ``max_area_px`` (px^2), ``min_snr`` and ``border_margin_px`` (px): see
    :func:`detect_posts`; ``gate_px``: largest jump (px) of a post between two frames at
    which it is still the same post (``None``: half the post's edge/diameter);
    ``max_frames``: read at most this many frames (``None``: all).
    """

    post: str = "square"
    um_per_px: float = 1.0
    fps: float = 1.0
    roi: tuple[int, int, int, int] | None = None
    channel: str = "luma"
    polarity: str = "bright"
    background_degree: int = 2
    smooth_px: float = 1.0
    min_area_px: float = 30.0
    max_area_px: float = math.inf
    min_snr: float = 5.0
    border_margin_px: int = 2
    gate_px: float | None = None
    max_frames: int | None = None

    def validate(self) -> None:
        """Raise :class:`TrackingInputError` naming the bad parameter and its allowed range."""
        if self.post not in ("square", "circle"):
            raise TrackingInputError(f"post must be 'square' or 'circle', got '{self.post}'")
        if not (self.um_per_px > 0 and math.isfinite(self.um_per_px)):
            raise TrackingInputError(f"um_per_px must be > 0 (um/px), got {self.um_per_px}")
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise TrackingInputError(f"fps must be > 0 (frames/s), got {self.fps}")
        if self.roi is not None:
            if len(self.roi) != 4:
                raise TrackingInputError(f"roi must be (x, y, w, h) px, got {self.roi}")
            x, y, w, h = self.roi
            if x < 0 or y < 0 or w <= 0 or h <= 0:
                raise TrackingInputError(f"roi (x, y, w, h) needs x >= 0, y >= 0, w > 0, h > 0 px, got {self.roi}")
        if self.channel not in ("luma", "red", "green", "blue", "max"):
            raise TrackingInputError(f"channel must be luma, red, green, blue or max, got '{self.channel}'")
        if self.polarity not in ("bright", "dark"):
            raise TrackingInputError(f"polarity must be 'bright' or 'dark', got '{self.polarity}'")
        if self.smooth_px < 0:
            raise TrackingInputError(f"smooth_px must be >= 0 px, got {self.smooth_px}")
        if not (0 <= self.min_area_px <= self.max_area_px):
            raise TrackingInputError(
                f"need 0 <= min_area_px <= max_area_px (px^2), got {self.min_area_px}, {self.max_area_px}"
            )
        if self.gate_px is not None and not self.gate_px > 0:
            raise TrackingInputError(f"gate_px must be > 0 px, got {self.gate_px}")
        if self.max_frames is not None and self.max_frames < 1:
            raise TrackingInputError(f"max_frames must be >= 1, got {self.max_frames}")


@dataclass
class TrackResult:
    """Tracked posts over T frames for P posts (numbered in order of first appearance;
    posts of the first frame row by row from the top, left to right).

    * ``time`` (T,) s.
    * ``tip`` (T, P, 3) um: displacement of the top-face centre from its rest position
      (the first frame in which the post was tracked), x right, y up, z = 0 (not measured).
    * ``twist`` (T, P) deg: rotation from the rest frame, counter-clockwise positive
      (NaN for circular posts, whose rotation is not observable).
    * ``rest_centers`` (P, 2) um: rest position in the y-up frame of the full image
      (x = col * um_per_px, y = -row * um_per_px).
    * ``lost`` (T, P) bool and ``lost_reason`` (T, P) int8 (see :data:`LOST_REASONS`);
      where lost, tip and twist are NaN.
    * ``center_px`` (T, P, 2): fitted centre in full-image coordinates (col, row) px.
    * ``rotation_deg`` (T, P): absolute rotation (deg, unwrapped over time).
    * ``size_um`` (T, P): edge length (square) or diameter (circle), um.
    * ``fit_rms_px`` (T, P): RMS distance of boundary points to the fitted shape, px.
    """

    time: np.ndarray
    tip: np.ndarray
    twist: np.ndarray
    rest_centers: np.ndarray
    lost: np.ndarray
    lost_reason: np.ndarray
    center_px: np.ndarray
    rotation_deg: np.ndarray
    size_um: np.ndarray
    fit_rms_px: np.ndarray
    frame_shape: tuple[int, int]
    parameters: TrackParameters = field(default_factory=TrackParameters)

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    @property
    def n_posts(self) -> int:
        return int(self.tip.shape[1])

    def summary(self) -> str:
        """Human-readable per-post account of tracked and lost frames."""
        lines = [f"{self.n_frames} frames ({self.time[-1] if self.n_frames else 0:.3g} s), {self.n_posts} post(s)"]
        for post in range(self.n_posts):
            reasons = self.lost_reason[:, post]
            tracked = np.flatnonzero(reasons == TRACKED)
            line = f"  post {post}: tracked in {tracked.size}/{self.n_frames} frames"
            counts = []
            for code, label in (
                (MISSING, "missing"),
                (OUT_OF_FRAME, "at border/out of frame"),
                (FIT_FAILED, "fit failed"),
            ):
                frames = np.flatnonzero(reasons == code)
                if frames.size:
                    counts.append(f"{label} in {frames.size} (first at frame {frames[0]})")
            if counts:
                line += "; lost: " + ", ".join(counts)
            if tracked.size:
                displacement = np.hypot(self.tip[tracked, post, 0], self.tip[tracked, post, 1])
                line += f"; max |tip| {np.max(displacement):.3g} um"
                twist = self.twist[tracked, post]
                if np.isfinite(twist).any():
                    line += f", twist {np.nanmin(twist):.3g}..{np.nanmax(twist):.3g} deg"
            lines.append(line)
        return "\n".join(lines)
