"""Reading frames: videos, multi-page TIFFs, single images and image folders, and the reduction of
a frame to the one intensity image that is segmented."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from lcewarp.tracking.errors import TrackingInputError, require

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".wmv", ".webm", ".mpg", ".mpeg", ".gif")


def _natural_key(path: Path):
    """Sort key so that ``frame_2.png`` comes before ``frame_10.png``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def _split_stack(array: np.ndarray) -> Iterator[np.ndarray]:
    """Yield single frames from what a reader returned: one image or a stack of them.

    A trailing axis of length 1, 3 or 4 is a colour axis (grey, RGB, RGBA); any axes before
    the two image axes are frame axes (a multi-page TIFF comes back as ``(N, H, W)``).
    """
    array = np.asarray(array)
    image_ndim = 3 if array.ndim >= 3 and array.shape[-1] in (1, 3, 4) else 2
    if array.ndim < 2:
        raise TrackingInputError(f"not an image: array of shape {array.shape}")
    if array.ndim == image_ndim:
        yield array
        return
    yield from array.reshape((-1,) + array.shape[array.ndim - image_ndim :])


def iter_frames(source: str | Path) -> Iterator[np.ndarray]:
    """Yield the frames of a video, a multi-page TIFF, a single image or a folder of images.

    A folder is read as an image sequence: all PNG/TIFF/JPEG/BMP files in it, sorted by
    name with numbers compared as numbers. Frames are yielded as read (integer or float
    arrays, ``(H, W)`` or ``(H, W, C)``); use :func:`to_grayscale` to pick the channel.
    Videos go through imageio v3 (ffmpeg plugin), images and TIFF stacks through imageio's
    image plugins. Frames are read lazily, so long videos need not fit in memory
    (a TIFF stack is read one series at a time).
    """
    iio = require("imageio.v3")
    path = Path(source)
    if not path.exists():
        raise TrackingInputError(f"input '{path}' does not exist")
    if path.is_dir():
        files = sorted(
            (p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
            key=_natural_key,
        )
        if not files:
            raise TrackingInputError(f"folder '{path}' holds no image files ({', '.join(IMAGE_SUFFIXES)})")
        for file in files:
            yield from _split_stack(iio.imread(file))
        return
    try:
        for array in iio.imiter(path):
            yield from _split_stack(array)
    except (OSError, ValueError, RuntimeError) as err:
        if isinstance(err, TrackingInputError):
            raise
        raise TrackingInputError(f"cannot read '{path}' as a video or image stack: {err}") from err


def to_grayscale(frame: np.ndarray, channel: str = "luma") -> np.ndarray:
    """Reduce a frame to one float64 intensity image ``(H, W)`` (arbitrary intensity units).

    ``channel`` picks what is thresholded: ``"luma"`` (ITU-R 601 weights), ``"red"``,
    ``"green"``, ``"blue"`` (e.g. the fluorescence channel of a confocal video) or ``"max"``
    (brightest channel). Grey frames are returned as they are, whatever the channel. An
    alpha channel is ignored.
    """
    frame = np.asarray(frame)
    if frame.ndim == 3 and frame.shape[-1] == 1:
        frame = frame[..., 0]
    if frame.ndim == 2:
        return frame.astype(np.float64)
    if frame.ndim != 3 or frame.shape[-1] not in (3, 4):
        raise TrackingInputError(f"unsupported frame shape {frame.shape}")
    rgb = frame[..., :3].astype(np.float64)
    if channel == "luma":
        return rgb @ np.array([0.299, 0.587, 0.114])
    if channel == "max":
        return rgb.max(axis=-1)
    index = {"red": 0, "green": 1, "blue": 2}.get(channel)
    if index is None:
        raise TrackingInputError(f"unknown channel '{channel}' (luma, red, green, blue, max)")
    return rgb[..., index]
