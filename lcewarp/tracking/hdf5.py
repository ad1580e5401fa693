"""Tracking results on disk: a :class:`TrackResult` written with the simulation's HDF5 layout, and
the tip and twist histories read back from any result (simulation or tracking)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lcewarp.record.hdf5 import create_file, open_for_reading
from lcewarp.tracking.errors import TrackingInputError
from lcewarp.tracking.result import LOST_REASONS, TrackParameters, TrackResult


def lcewarp_version() -> str:
    """Version of the installed lcewarp, or ``"unknown"``."""
    try:
        import lcewarp

        version = getattr(lcewarp, "__version__", None)
        if version:
            return str(version)
    except ImportError:
        pass
    try:
        from importlib.metadata import PackageNotFoundError
        from importlib.metadata import version as dist_version

        return dist_version("lcewarp")
    except (ImportError, PackageNotFoundError):
        return "unknown"


def _parameters_json(parameters: TrackParameters) -> str:
    values = asdict(parameters)
    values["max_area_px"] = None if math.isinf(parameters.max_area_px) else parameters.max_area_px
    return json.dumps(values)


def write_track_h5(path: str | Path, result: TrackResult, command_line: str = "", source: str = "") -> Path:
    """Write a tracking result with the simulation's HDF5 layout.

    Datasets: ``time`` (T,) s, ``tip`` (T, P, 3) um, ``twist`` (T, P) deg,
    ``rest_centers`` (P, 2) um, ``lost`` (T, P) bool, ``lost_reason`` (T, P) int8 (codes in
    its ``codes`` attribute), ``center_px`` (T, P, 2) image (col, row) px,
    ``rotation_deg`` (T, P) deg, ``size_um`` (T, P) um, ``fit_rms_px`` (T, P) px.
    Root attributes: ``source="track"``, ``input`` (the video/folder), ``command_line``,
    ``parameters`` (JSON), ``um_per_px``, ``fps``, ``post``, ``tip_z_measured=False``,
    ``twist_measured``, ``frame_width_px``, ``frame_height_px``, ``lcewarp_version``.
    """
    path = Path(path)
    parameters = result.parameters
    with create_file(path) as h5:
        h5.attrs["source"] = "track"
        h5.attrs["input"] = str(source)
        h5.attrs["command_line"] = command_line
        h5.attrs["parameters"] = _parameters_json(parameters)
        h5.attrs["um_per_px"] = float(parameters.um_per_px)
        h5.attrs["fps"] = float(parameters.fps)
        h5.attrs["post"] = parameters.post
        h5.attrs["tip_z_measured"] = False
        h5.attrs["twist_measured"] = parameters.post == "square"
        h5.attrs["frame_height_px"], h5.attrs["frame_width_px"] = result.frame_shape
        h5.attrs["lcewarp_version"] = lcewarp_version()
        datasets = {
            "time": (result.time.astype(np.float64), "s"),
            "tip": (result.tip.astype(np.float64), "um"),
            "twist": (result.twist.astype(np.float64), "deg"),
            "rest_centers": (result.rest_centers.astype(np.float64), "um"),
            "lost": (result.lost.astype(bool), ""),
            "lost_reason": (result.lost_reason.astype(np.int8), ""),
            "center_px": (result.center_px.astype(np.float64), "px"),
            "rotation_deg": (result.rotation_deg.astype(np.float64), "deg"),
            "size_um": (result.size_um.astype(np.float64), "um"),
            "fit_rms_px": (result.fit_rms_px.astype(np.float64), "px"),
        }
        for name, (data, unit) in datasets.items():
            dataset = h5.create_dataset(name, data=data)
            if unit:
                dataset.attrs["units"] = unit
        h5["lost_reason"].attrs["codes"] = json.dumps({str(k): v for k, v in LOST_REASONS.items()})
        h5["tip"].attrs["frame"] = "x right, y up (image rows grow down), z out of the substrate"
        h5["twist"].attrs["convention"] = "rotation about +z, counter-clockwise seen from above positive"
    return path


@dataclass
class Trajectory:
    """Tip and twist histories read from an HDF5 result (simulation or tracking).

    ``time`` (T,) s, ``tip_xy`` (T, P, 2) um, ``twist`` (T, P) deg (NaN if absent),
    ``lost`` (T, P) bool (all False for a simulation), ``source`` (root attribute, e.g.
    ``"track"``), ``path``.
    """

    time: np.ndarray
    tip_xy: np.ndarray
    twist: np.ndarray
    lost: np.ndarray
    source: str
    path: Path

    @property
    def n_posts(self) -> int:
        return int(self.tip_xy.shape[1])


def read_trajectory_h5(path: str | Path) -> Trajectory:
    """Read ``time``, ``tip`` (x, y used) and ``twist`` (and ``lost`` if present) from an HDF5 result."""
    path = Path(path)
    if not path.is_file():
        raise TrackingInputError(f"HDF5 file '{path}' does not exist")
    try:
        with open_for_reading(path) as h5:
            missing = [name for name in ("time", "tip") if name not in h5]
            if missing:
                raise TrackingInputError(f"'{path}' has no dataset(s) {', '.join(missing)}")
            time = np.asarray(h5["time"], np.float64)
            tip = np.asarray(h5["tip"], np.float64)
            if tip.ndim == 2:  # a single post stored as (T, 3)
                tip = tip[:, None, :]
            if tip.ndim != 3 or tip.shape[0] != time.shape[0] or tip.shape[2] < 2:
                raise TrackingInputError(f"'{path}': tip must be (T, P, 3) with T = len(time), got {tip.shape}")
            twist = (
                np.asarray(h5["twist"], np.float64).reshape(tip.shape[:2])
                if "twist" in h5
                else np.full(tip.shape[:2], np.nan)
            )
            lost = (
                np.asarray(h5["lost"], bool).reshape(tip.shape[:2]) if "lost" in h5 else np.zeros(tip.shape[:2], bool)
            )
            source = h5.attrs.get("source", "")
            source = source.decode() if isinstance(source, bytes) else str(source)
    except OSError as err:
        raise TrackingInputError(f"cannot read '{path}' as HDF5: {err}") from err
    lost = lost | ~np.all(np.isfinite(tip[..., :2]), axis=-1)
    return Trajectory(time=time, tip_xy=tip[..., :2], twist=twist, lost=lost, source=source, path=path)
