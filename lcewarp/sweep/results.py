"""The result files of a sweep's runs: what state each is in on disk (absent, complete, resumable,
stale, unusable), and the trajectory and scalars of a finished run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lcewarp.record.hdf5 import checkpoint_slot, open_for_reading


def disk_state(h5_path: str | Path, scene_text: str) -> str:
    """What a run's result file holds: "absent"; "complete" (status/complete = 1, this scene);
    "partial" (this scene, frames and a checkpoint of the last frame: resumable); "stale"
    (written for another scene); "unusable" (no frame, unreadable, or a checkpoint that is not
    the last frame's: the writer died between the two; the run starts again)."""
    h5_path = Path(h5_path)
    if not h5_path.exists():
        return "absent"
    try:
        with open_for_reading(h5_path) as f:
            if "scene" not in f.attrs:  # killed while the file was being created
                return "unusable"
            stored = f.attrs["scene"]
            stored = stored.decode() if isinstance(stored, bytes) else str(stored)
            if stored != scene_text:
                return "stale"
            frames = int(f["time"].shape[0])
            if frames and int(f["status/complete"][0]) == 1:
                return "complete"
            if frames and checkpoint_slot(f)[1] == float(f["time"][frames - 1]):
                return "partial"
            return "unusable"
    except (OSError, KeyError, ValueError):
        return "unusable"


def read_trajectory(h5_path: str | Path) -> dict:
    """time (T,) s, tip (T, P, 3) um, twist (T, P) deg, structure names, wall_time s (of the
    attempt that closed the file), device and completeness of a result file (its written frames
    only)."""
    with open_for_reading(h5_path) as f:
        T = int(f["time"].shape[0])
        names = [v.decode() if isinstance(v, bytes) else str(v) for v in np.atleast_1d(f["structure_names"][()])]
        device = f.attrs.get("device", "")
        return {
            "time": np.asarray(f["time"][:T], dtype=np.float64),
            "tip": np.asarray(f["tip"][:T], dtype=np.float64),
            "twist": np.asarray(f["twist"][:T], dtype=np.float64),
            "structure_names": names,
            "wall_time": float(f["status/wall_time"][0]),
            "complete": bool(f["status/complete"][0]),
            "device": device.decode() if isinstance(device, bytes) else str(device),
        }


def run_scalars(traj: dict) -> list[dict]:
    """Per structure: max |tip| (um), its time (s), final tip x, y, z (um), max |twist| (deg)."""
    time, tip, twist = traj["time"], traj["tip"], traj["twist"]
    out = []
    for p, name in enumerate(traj["structure_names"]):
        magnitude = np.linalg.norm(tip[:, p], axis=1)
        finite = np.isfinite(magnitude)  # frames where a structure was lost are NaN
        k = int(np.argmax(np.where(finite, magnitude, -np.inf))) if finite.any() else None
        abs_twist = np.abs(twist[:, p])
        out.append(
            {
                "structure": name,
                "max_tip_um": float(magnitude[k]) if k is not None else math.nan,
                "max_tip_time_s": float(time[k]) if k is not None else math.nan,
                "final_tip_um": tip[-1, p].tolist() if len(time) else [math.nan] * 3,
                "max_twist_deg": float(np.nanmax(abs_twist)) if np.isfinite(abs_twist).any() else math.nan,
            }
        )
    return out
