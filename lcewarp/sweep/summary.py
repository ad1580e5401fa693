"""The summary of a sweep: one row per run and structure (values, scalars, status, attempts,
error) as ``<name>_summary.csv`` and ``<name>_summary.h5`` (with every run's trajectory), and the
combined plot beside them."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import h5py
import numpy as np

from lcewarp.record.hdf5 import create_file
from lcewarp.sweep.expansion import Sweep
from lcewarp.sweep.naming import param_text
from lcewarp.sweep.plots import plot_sweep
from lcewarp.sweep.results import run_scalars

SCALAR_UNITS = {
    "max_tip_um": "um",
    "max_tip_time_s": "s",
    "final_tip_um": "um",
    "max_twist_deg": "deg",
    "wall_time_s": "s",
}


def summary_rows(sweep: Sweep, statuses: dict, reports: dict, errors: dict, attempts: dict) -> list[dict]:
    """One row per run and structure (one per run for a failed run), in expansion order."""
    rows = []
    for run in sweep.runs:
        report = reports.get(run.name)
        base = {
            "run": run.name,
            "index": run.index,
            "status": statuses.get(run.name, "failed"),
            "values": run.values,
            "attempts": attempts.get(run.name, 0),
            "resumed": bool(report and report.get("resumed")),
            "error": (errors.get(run.name) or [""])[-1],
            "h5": str(run.h5.relative_to(sweep.out_dir)),
        }
        if report is None:
            rows.append(
                {
                    **base,
                    "structure": "",
                    "max_tip_um": math.nan,
                    "max_tip_time_s": math.nan,
                    "final_tip_um": [math.nan] * 3,
                    "max_twist_deg": math.nan,
                    "wall_time_s": math.nan,
                    "device": "",
                }
            )
            continue
        for scalars in run_scalars(report):
            rows.append({**base, **scalars, "wall_time_s": report["wall_time"], "device": report["device"]})
    return rows


def write_summary(sweep: Sweep, rows: list[dict], reports: dict) -> dict:
    """``<name>_summary.csv``, ``<name>_summary.h5`` (table + every run's time, tip and twist
    under ``trajectories/<run>``) and ``<name>_trajectories.png`` in the sweep's output dir."""
    sweep.out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = sweep.out_dir / f"{sweep.name}_summary.csv"
    h5_path = sweep.out_dir / f"{sweep.name}_summary.h5"
    _write_csv(csv_path, sweep, rows)
    _write_h5(h5_path, sweep, rows, reports)
    return {"csv": csv_path, "h5": h5_path, "plot": plot_sweep(h5_path)}


def _write_csv(csv_path: Path, sweep: Sweep, rows: list[dict]) -> None:
    """The table, one line per row: swept values, scalars with 9 significant digits, bookkeeping."""
    header = [
        "run",
        "status",
        *sweep.keys,
        "structure",
        "max_tip_um",
        "max_tip_time_s",
        "final_tip_x_um",
        "final_tip_y_um",
        "final_tip_z_um",
        "max_twist_deg",
        "wall_time_s",
        "attempts",
        "resumed",
        "device",
        "h5",
        "error",
    ]
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow(
                [
                    r["run"],
                    r["status"],
                    *(param_text(r["values"][k]) for k in sweep.keys),
                    r["structure"],
                    *(f"{r[c]:.9g}" for c in ("max_tip_um", "max_tip_time_s")),
                    *(f"{x:.9g}" for x in r["final_tip_um"]),
                    f"{r['max_twist_deg']:.9g}",
                    f"{r['wall_time_s']:.6g}",
                    r["attempts"],
                    int(r["resumed"]),
                    r["device"],
                    r["h5"],
                    r["error"],
                ]
            )


def _write_h5(h5_path: Path, sweep: Sweep, rows: list[dict], reports: dict) -> None:
    """The table as one dataset per column (units as attributes), the swept values under
    ``parameters/<key>`` and every finished run's trajectory under ``trajectories/<run>``."""
    text = h5py.string_dtype()
    with create_file(h5_path) as f:
        f.attrs.update(
            {
                "format": "lcewarp-sweep-summary",
                "sweep": sweep.name,
                "sweep_file": str(sweep.path),
                "scene_file": str(sweep.scene_path),
                "mode": sweep.mode,
                "parameters": json.dumps(sweep.keys),
            }
        )
        for c in ("run", "status", "structure", "device", "h5", "error"):
            f[c] = np.array([r[c] for r in rows], dtype=text)
        f["index"] = np.array([r["index"] for r in rows], dtype=np.int32)
        f["attempts"] = np.array([r["attempts"] for r in rows], dtype=np.int32)
        f["resumed"] = np.array([r["resumed"] for r in rows], dtype=np.int8)
        for c, units in SCALAR_UNITS.items():
            f[c] = np.array([r[c] for r in rows], dtype=np.float64)
            f[c].attrs["units"] = units
        g = f.create_group("parameters")
        for k in sweep.keys:
            values = [r["values"][k] for r in rows]
            numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
            g[k] = (
                np.array(values, dtype=np.float64) if numeric else np.array([param_text(v) for v in values], dtype=text)
            )
        t = f.create_group("trajectories")
        for run in sweep.runs:
            report = reports.get(run.name)
            if report is None:
                continue
            r = t.create_group(run.name)
            r["time"], r["tip"], r["twist"] = report["time"], report["tip"], report["twist"]
            r["time"].attrs["units"], r["tip"].attrs["units"], r["twist"].attrs["units"] = "s", "um", "deg"
            r["structure_names"] = np.array(report["structure_names"], dtype=text)
            r.attrs["values"] = json.dumps(run.values)
