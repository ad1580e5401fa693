"""Parameter sweeps: one scene, a table of parameter values, one independent run per row, run on
dask.distributed (a LocalCluster on this machine, or an existing cluster).

A sweep file (TOML) names a scene and the values to vary, as ``--set``-style dotted keys::

    scene = "../intensity-series.toml"        # relative to this sweep file
    name = "intensity-series"                 # optional; default: the sweep file's stem

    [sweep]
    mode = "grid"                             # "grid": every combination; "list": row k of every key
    fixed = ["output.usd=false"]              # optional: --set overrides applied to every run
    name_template = "{sweep}__I{lights.0.intensity}"   # optional run names

    [sweep.parameters]
    "lights.0.intensity" = [1.0, 2.5, 4.8]    # mW/cm^2

    [output]
    dir = "results/intensity-series"          # optional; default results/<name> (from the cwd)

Every run is the scene with the fixed overrides, then its parameter values, then
``simulation.name=<run name>``; it writes ``<dir>/<run name>/<run name>.h5`` (and whatever the
scene's [output] asks for). Every expanded run's scene is validated before anything is submitted.
Run names are stable: ``<name>__<key>_<value>__...`` in the order the keys are written (the '=' of
key=value, and anything else simulation.name may not hold, becomes '_'; floats in shortest
round-trip form: 15.8, 1.0), or ``name_template`` with {sweep}, {index} and {<key>} placeholders.

A run is finished when its HDF5 file holds ``status/complete == 1`` for the same scene (the scene
TOML stored in the file): restarting a sweep reuses finished runs, resumes interrupted ones from
their last frame (also after a worker was killed mid-write) and refuses results of a different
scene. ``<dir>/<name>_summary.csv`` and ``_summary.h5`` hold per-run (and per-structure) scalars:
max |tip| (um) and its time (s), final tip (x, y, z um), max |twist| (deg), wall time (s) of the
session that completed the run, status, attempts, error; ``<name>_trajectories.png`` shows |tip|(t)
and the x-y tip paths of all runs, coloured by the first swept value.
"""

from __future__ import annotations

import csv
import datetime
import itertools
import json
import math
import os
import re
import threading
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from lcewarp.device import CPU_THREADS_ENV, cpu_cores
from lcewarp.scene import SceneError, load_scene, scene_to_toml

# Set on the workers of a GPU LocalCluster: the device every run of that worker uses. Each worker
# sees only its own GPU (CUDA_VISIBLE_DEVICES), so this is always "cuda:0" there; a worker of an
# existing cluster may set it too (e.g. LCEWARP_SWEEP_DEVICE=cuda:1) to pin its runs.
DEVICE_ENV = "LCEWARP_SWEEP_DEVICE"

# Keys the sweep itself sets for every run: the run name, the output folder and the device.
RESERVED_KEYS = {
    "simulation.name": "the sweep names every run (use name_template)",
    "simulation.device": "the sweep picks each worker's device (use --device)",
    "output.dir": "every run writes under the sweep's output dir (use [output] dir or --out)",
}

_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*(\.([0-9]+|[A-Za-z_][A-Za-z0-9_-]*))*$")
_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")
_NOT_IN_NAME = re.compile(r"[^A-Za-z0-9_.+-]+")  # what simulation.name (and file names) may not hold
MAX_NAME = 200  # characters of a run name (file names are limited to 255 bytes)


class SweepError(SceneError):
    """A sweep that cannot be run: a bad sweep file, a bad run, results of another scene on disk."""


# --------------------------------------------------------------------------------------------
# The sweep file
# --------------------------------------------------------------------------------------------


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _check_toml_value(v, where: str) -> None:
    """Reject what TOML can hold but a scene value cannot: dates and times."""
    if isinstance(v, (datetime.date, datetime.time)):
        raise ValueError(f"{where}: dates and times are not scene values")
    if isinstance(v, list):
        for x in v:
            _check_toml_value(x, where)
    elif isinstance(v, dict):
        for x in v.values():
            _check_toml_value(x, where)


def _check_key(key: str) -> None:
    if not _KEY.match(key):
        raise ValueError(f"{key!r} is not a dotted scene key (e.g. lights.0.intensity, structures.0.director.theta)")
    if key in RESERVED_KEYS:
        raise ValueError(f"{key!r} cannot be swept or fixed: {RESERVED_KEYS[key]}")


class SweepSection(_Section):
    mode: Literal["grid", "list"] = "grid"
    parameters: dict[str, list[Any]] = Field(min_length=1)
    fixed: list[str] = []
    name_template: str | None = Field(None, min_length=1)

    @field_validator("parameters")
    @classmethod
    def _parameters(cls, parameters):
        for key, values in parameters.items():
            _check_key(key)
            if not values:
                raise ValueError(f"{key!r} has no values")
            _check_toml_value(values, key)
            literals = [toml_literal(v) for v in values]
            repeated = sorted({s for s in literals if literals.count(s) > 1})
            if repeated:
                raise ValueError(f"{key!r} repeats the value(s) {', '.join(repeated)} (two runs would be the same)")
        return parameters

    @field_validator("fixed")
    @classmethod
    def _fixed(cls, fixed):
        for item in fixed:
            if "=" not in item:
                raise ValueError(f"{item!r}: expected KEY=VALUE, e.g. output.usd=false")
            _check_key(item.split("=", 1)[0].strip())
        return fixed

    @model_validator(mode="after")
    def _consistent(self):
        if self.mode == "list":
            lengths = {k: len(v) for k, v in self.parameters.items()}
            if len(set(lengths.values())) > 1:
                shown = ", ".join(f"{k}: {n}" for k, n in lengths.items())
                raise ValueError(
                    f"mode = 'list' takes value k of every key for run k: the lists need one length (have {shown})"
                )
        both = sorted({i.split("=", 1)[0].strip() for i in self.fixed} & set(self.parameters))
        if both:
            raise ValueError(f"{', '.join(both)} is both fixed and swept")
        if self.name_template is not None:
            known = {"sweep", "index", *self.parameters}
            for p in _PLACEHOLDER.findall(self.name_template):
                if p not in known:
                    raise ValueError(
                        f"name_template: unknown placeholder {{{p}}} (use {{sweep}}, {{index}} or a swept key)"
                    )
        return self


class SweepOutput(_Section):
    dir: str | None = Field(None, min_length=1)


class SweepFile(_Section):
    scene: str = Field(min_length=1)
    name: str | None = Field(None, min_length=1, pattern=r"^[A-Za-z0-9_.+-]+$")
    sweep: SweepSection
    output: SweepOutput = SweepOutput()


def toml_literal(v) -> str:
    """A value as TOML source text (what ``--set KEY=VALUE`` parses back to the same value)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else ("nan" if math.isnan(v) else repr(v))
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_literal(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"not a TOML value: {v!r}")


def _name_text(v) -> str:
    """A value as it appears in a run name: floats in shortest round-trip form (15.8, 1.0)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return toml_literal(v)
    if isinstance(v, list):
        return ",".join(_name_text(x) for x in v)
    if isinstance(v, dict):
        return ",".join(f"{k}={_name_text(x)}" for k, x in v.items())
    return str(v)


def sanitize_name(text: str) -> str:
    """Characters a run name (simulation.name, a file name) may not hold become '_'."""
    return _NOT_IN_NAME.sub("_", text).strip("_")


def _format_errors(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ""
        for part in e["loc"]:
            if isinstance(part, int):
                loc += f"[{part}]"
            else:
                part = f'"{part}"' if "." in part else part
                loc += f".{part}" if loc else part
        value = e.get("input")
        shown = "" if isinstance(value, dict) or e["type"] == "missing" else f" = {value!r}"
        lines.append(f"  {loc or '(sweep)'}{shown}: {e['msg'].removeprefix('Value error, ')}")
    return f"invalid sweep file {source}:\n" + "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Expansion into runs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: index in expansion order, name, swept values (key -> value), every
    ``--set`` override (fixed, swept, simulation.name) and its output folder."""

    index: int
    name: str
    values: dict
    overrides: tuple
    out_dir: Path

    @property
    def h5(self) -> Path:
        return self.out_dir / f"{self.name}.h5"

    def label(self) -> str:
        return ", ".join(f"{k} = {toml_literal(v)}" for k, v in self.values.items())


@dataclass
class Sweep:
    """A validated, expanded sweep. scene_data: the base scene as parsed TOML (sent to the workers,
    so an edit of the scene file during a sweep cannot change later runs); scene_texts: run name ->
    TOML of its validated scene (what a finished result file must hold)."""

    path: Path
    name: str
    scene_path: Path
    scene_data: dict
    mode: str
    keys: list
    runs: list
    out_dir: Path
    scene_texts: dict = field(default_factory=dict)


def _run_name(name: str, template: str | None, index: int, values: dict) -> str:
    if template is None:
        text = name + "".join(f"__{k}={_name_text(v)}" for k, v in values.items())
    else:
        fill = {"sweep": name, "index": str(index), **{k: _name_text(v) for k, v in values.items()}}
        text = _PLACEHOLDER.sub(lambda m: fill[m.group(1)], template)
    return sanitize_name(text)


def load_sweep(path: str | Path, out_dir: str | Path | None = None) -> Sweep:
    """Read, validate and expand a sweep file; every run's scene is validated with
    :func:`lcewarp.scene.load_scene` (raises :class:`SweepError` naming the run and the key).
    ``out_dir`` overrides the file's [output] dir."""
    path = Path(path)
    if not path.is_file():
        raise SweepError(f"sweep file {str(path)!r} does not exist")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"sweep file {str(path)!r} is not valid TOML: {err}") from None
    try:
        spec = SweepFile.model_validate(raw)
    except ValidationError as err:
        raise SweepError(_format_errors(err, str(path))) from None
    scene_path = (path.parent / spec.scene).resolve()
    if not scene_path.is_file():
        raise SweepError(
            f"invalid sweep file {path}:\n  scene = {spec.scene!r}: {scene_path} does not exist "
            "(the path is relative to the sweep file)"
        )
    try:
        scene_data = tomllib.loads(scene_path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"scene file {str(scene_path)!r} is not valid TOML: {err}") from None
    name = spec.name or sanitize_name(path.stem)
    out = Path(out_dir or spec.output.dir or Path("results") / name).resolve()

    keys = list(spec.sweep.parameters)
    columns = [spec.sweep.parameters[k] for k in keys]
    rows = itertools.product(*columns) if spec.sweep.mode == "grid" else zip(*columns)
    runs, problems = [], []
    for index, row in enumerate(rows):
        values = dict(zip(keys, row))
        run_name = _run_name(name, spec.sweep.name_template, index, values)
        swept = tuple(f"{k}={toml_literal(v)}" for k, v in values.items())
        overrides = (*spec.sweep.fixed, *swept, f"simulation.name={toml_literal(run_name)}")
        runs.append(SweepRun(index, run_name, values, overrides, out / run_name))
    if not runs:
        raise SweepError(f"invalid sweep file {path}: the parameters expand into no run")

    seen: dict[str, SweepRun] = {}
    for run in runs:
        if not run.name:
            problems.append(f"  run {run.index} ({run.label()}): name_template gives an empty name")
        elif len(run.name) > MAX_NAME:
            problems.append(
                f"  run {run.index} ({run.label()}): the name has {len(run.name)} characters (at most {MAX_NAME}); "
                "set a shorter sweep.name_template"
            )
        elif run.name in seen:
            problems.append(
                f"  runs {seen[run.name].index} and {run.index} are both named {run.name!r} "
                f"({seen[run.name].label()} / {run.label()}); add the distinguishing keys to sweep.name_template"
            )
        seen.setdefault(run.name, run)
    if problems:
        raise SweepError(f"invalid sweep file {path}:\n" + "\n".join(problems))

    texts = {}
    for run in runs:
        try:
            texts[run.name] = scene_to_toml(load_scene(scene_path, list(run.overrides)))
        except SceneError as err:
            problems.append(f"  run {run.name} ({run.label()}): {err}".replace("\n", "\n    "))
    if problems:
        raise SweepError(
            f"sweep {path}: {len(problems)} of {len(runs)} run(s) have an invalid scene:\n" + "\n".join(problems)
        )
    return Sweep(path.resolve(), name, scene_path, scene_data, spec.sweep.mode, keys, runs, out, texts)


# --------------------------------------------------------------------------------------------
# Results on disk
# --------------------------------------------------------------------------------------------


def disk_state(h5_path: str | Path, scene_text: str) -> str:
    """What a run's result file holds: "absent"; "complete" (status/complete = 1, this scene);
    "partial" (this scene, frames and a checkpoint of the last frame: resumable); "stale"
    (written for another scene); "unusable" (no frame, unreadable, or a checkpoint that is not
    the last frame's: the writer died between the two; the run starts again)."""
    import h5py

    from lcewarp.record.hdf5 import checkpoint_slot

    h5_path = Path(h5_path)
    if not h5_path.exists():
        return "absent"
    try:
        with h5py.File(h5_path, "r", libver="latest", swmr=True) as f:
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


def make_reopenable(h5_path: Path) -> None:
    """Let a result file whose writer was killed be opened for writing again.

    A process killed while it held the file open in SWMR-write mode leaves the superblock's
    "open for write" flag set, and HDF5 then refuses to open the file for writing (what the
    ``h5clear`` tool would fix). The file is read in SWMR mode (every flushed frame is there) and
    copied, datasets with their chunking and compression, into a fresh file that replaces it."""
    import h5py

    try:
        with h5py.File(h5_path, "a", libver="latest"):
            return
    except OSError:
        pass
    fresh = h5_path.with_name(h5_path.name + ".reopen")
    with h5py.File(h5_path, "r", libver="latest", swmr=True) as src, h5py.File(fresh, "w", libver="latest") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for name in src:
            src.copy(src[name], dst, name=name)
    os.replace(fresh, h5_path)


def read_trajectory(h5_path: str | Path) -> dict:
    """time (T,) s, tip (T, P, 3) um, twist (T, P) deg, structure names, wall_time s (the session
    that closed the file), device and completeness of a result file (its written frames only)."""
    import h5py

    with h5py.File(h5_path, "r", libver="latest", swmr=True) as f:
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


# --------------------------------------------------------------------------------------------
# The task (runs inside a worker process)
# --------------------------------------------------------------------------------------------

# One simulation at a time per process: Warp's module and device state is per process, and an
# existing cluster may run workers with several threads.
_PROCESS_LOCK = threading.Lock()


def worker_device(requested: str) -> str:
    """The Warp device of this worker's runs: "cpu" when asked for; else the worker's pinned GPU
    (LCEWARP_SWEEP_DEVICE) if set; else ``requested`` (auto | cuda) resolved on this worker."""
    from lcewarp.device import resolve_device

    pinned = os.environ.get(DEVICE_ENV)
    return resolve_device(requested if requested == "cpu" or not pinned else pinned)


def run_task(scene_data: dict, overrides: list, out_dir: str, device: str) -> dict:
    """Run one sweep run in this worker and return its trajectory (see :func:`read_trajectory`)
    plus "resumed" (continued an interrupted run) and "ran" (False: it was already complete, e.g.
    the worker died after the run finished but before reporting).

    The state on disk decides: complete -> nothing to do; partial -> resume from the last frame
    (after clearing a killed writer's lock); otherwise start from frame 0."""
    import lcewarp

    with _PROCESS_LOCK:
        scene = load_scene(scene_data, overrides)
        text = scene_to_toml(scene)
        out = Path(out_dir)
        h5 = out / f"{scene.simulation.name}.h5"
        state = disk_state(h5, text)
        if state == "stale":
            raise SweepError(f"{h5} was written for a different scene; remove it or use another output dir")
        ran = state != "complete"
        if state == "partial":
            make_reopenable(h5)
        elif state == "unusable":
            h5.unlink()
        if ran:
            lcewarp.run(
                scene_data,
                overrides=overrides,
                device=worker_device(device),
                out_dir=out,
                write_files=True,
                resume=state == "partial",
            )
        report = read_trajectory(h5)
        if not report["complete"]:
            raise RuntimeError(f"{h5}: the run ended without completing")
        report.update(ran=ran, resumed=state == "partial")
        return report


# --------------------------------------------------------------------------------------------
# Running a sweep (the client)
# --------------------------------------------------------------------------------------------


@dataclass
class SweepResult:
    """What a sweep did. statuses: run name -> "ran" | "reused" | "failed" | "interrupted";
    errors: run name -> error messages of its attempts; attempts: run name -> tasks submitted for it;
    rows: the summary table (one row per run and structure; "resumed": continued from an
    interrupted run's last frame); files: "csv", "h5", "plot" paths; submitted: tasks submitted."""

    sweep: Sweep
    statuses: dict
    errors: dict
    attempts: dict
    rows: list
    files: dict
    submitted: int

    @property
    def failed(self) -> list:
        return [n for n, s in self.statuses.items() if s in ("failed", "interrupted")]


def cuda_device_ids() -> list[str]:
    """The CUDA devices this process may use, as CUDA_VISIBLE_DEVICES entries (one per GPU)."""
    from lcewarp.device import init_warp

    init_warp()
    import warp as wp

    count = wp.get_cuda_device_count()
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible:
        # Ordinal k of this process is the k-th entry of its own CUDA_VISIBLE_DEVICES.
        return [v.strip() for v in visible.split(",") if v.strip()][:count]
    return [str(k) for k in range(count)]


def plan_workers(device: str, workers: int | None, pending: int) -> tuple[str, list]:
    """("cuda", [CUDA_VISIBLE_DEVICES entry per worker]) or ("cpu", [None] * workers) for a
    LocalCluster: one worker per GPU (at most ``workers``), else CPU workers (default: one per
    core); never more workers than runs to do."""
    if device not in ("auto", "cpu", "cuda"):
        raise SweepError(f"--device must be auto, cpu or cuda, got {device!r}")
    gpus = cuda_device_ids() if device != "cpu" else []
    if device == "cuda" and not gpus:
        raise SweepError("--device cuda: no CUDA device found; use --device cpu or auto")
    if gpus:
        if workers is not None and workers > len(gpus):
            raise SweepError(
                f"--workers {workers}: this machine has {len(gpus)} GPU(s) and a sweep runs one worker per GPU"
            )
        n = min(workers or len(gpus), max(pending, 1))
        return "cuda", gpus[:n]
    n = min(workers or os.cpu_count() or 1, max(pending, 1))
    return "cpu", [None] * n


def local_cluster(kind: str, slots: list, dashboard_address: str | None = ":8787"):
    """A cluster of worker processes (not threads: Warp state is per process), one thread each.
    GPU workers each see one GPU through CUDA_VISIBLE_DEVICES and run on its cuda:0.
    dashboard_address: where the Dask dashboard listens (None: no dashboard)."""
    from distributed import LocalCluster, Nanny, Scheduler, SpecCluster

    if kind == "cpu":
        # CPU workers see no GPU: on a GPU host, many CPU workers would otherwise each hold a
        # CUDA context once Warp starts. They share the cores: each runs its CPU kernels on
        # cores / workers threads.
        threads = max(1, cpu_cores() // max(len(slots), 1))
        return LocalCluster(
            n_workers=len(slots),
            threads_per_worker=1,
            processes=True,
            name="lcewarp-sweep",
            dashboard_address=dashboard_address,
            env={"CUDA_VISIBLE_DEVICES": "", CPU_THREADS_ENV: str(threads)},
        )
    workers = {
        f"gpu-{gpu}": {
            "cls": Nanny,
            "options": {"nthreads": 1, "env": {"CUDA_VISIBLE_DEVICES": gpu, DEVICE_ENV: "cuda:0"}},
        }
        for gpu in slots
    }
    scheduler = {
        "cls": Scheduler,
        "options": {"dashboard": dashboard_address is not None, "dashboard_address": dashboard_address},
    }
    return SpecCluster(workers=workers, scheduler=scheduler, name="lcewarp-sweep")


def connect(scheduler: str):
    """A client of an existing cluster: a scheduler address (tcp://host:8786) or scheduler file."""
    from distributed import Client

    if Path(scheduler).is_file():
        return Client(scheduler_file=scheduler)
    return Client(scheduler)


def run_sweep(
    sweep: Sweep | str | Path,
    out_dir: str | Path | None = None,
    scheduler: str | None = None,
    client=None,
    workers: int | None = None,
    device: str = "auto",
    retries: int = 2,
    progress: bool = True,
    log=print,
) -> SweepResult:
    """Run every unfinished run of a sweep on dask.distributed and write the summary.

    client: an existing ``distributed.Client``; else ``scheduler`` (address or scheduler file)
    connects to an existing cluster; else a LocalCluster is started (see :func:`plan_workers`)
    and closed at the end. No cluster is started when every run is finished on disk.
    device: auto | cpu | cuda, resolved on each worker (a pinned GPU worker uses its GPU).
    retries: a run whose task fails (an exception other than a SceneError, or its worker died
    more often than the scheduler's ``allowed-failures``) is submitted again at most this many
    times, resuming from its last frame. A worker that dies mid-run needs no retry: the scheduler
    moves its task to another worker, where the run resumes from its last frame on disk.
    Ctrl-C cancels the sweep after writing the summary of what finished (runs "interrupted")."""
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep, out_dir)
    elif out_dir is not None:
        sweep = load_sweep(sweep.path, out_dir)
    if retries < 0:
        raise SweepError(f"--retries must be >= 0, got {retries}")
    if device not in ("auto", "cpu", "cuda"):
        raise SweepError(f"--device must be auto, cpu or cuda, got {device!r}")
    if workers is not None and (scheduler is not None or client is not None):
        raise SweepError("--workers sizes the local cluster; an existing cluster (--scheduler) runs on its own workers")

    states = {r.name: disk_state(r.h5, sweep.scene_texts[r.name]) for r in sweep.runs}
    stale = [r for r in sweep.runs if states[r.name] == "stale"]
    if stale:
        shown = "\n".join(f"  {r.h5}" for r in stale[:10]) + (
            f"\n  ... and {len(stale) - 10} more" if len(stale) > 10 else ""
        )
        raise SweepError(
            f"sweep {sweep.name}: {len(stale)} result file(s) under {sweep.out_dir} were written for a different scene; "
            f"remove them or use another output dir (--out):\n{shown}"
        )

    statuses = {r.name: "reused" for r in sweep.runs if states[r.name] == "complete"}
    reports = {r.name: read_trajectory(r.h5) for r in sweep.runs if r.name in statuses}
    pending = [r for r in sweep.runs if r.name not in statuses]
    errors: dict[str, list] = {r.name: [] for r in sweep.runs}
    attempts: dict[str, int] = {r.name: 0 for r in sweep.runs}
    interrupted = None

    if pending:
        cluster = own_client = None
        try:
            if client is None:
                if scheduler is not None:
                    client = own_client = connect(scheduler)
                else:
                    from distributed import Client

                    kind, slots = plan_workers(device, workers, len(pending))
                    cluster = local_cluster(kind, slots)
                    client = own_client = Client(cluster)
                    log(
                        f"sweep {sweep.name}: local cluster of {len(slots)} {'GPU' if kind == 'cuda' else 'CPU'} worker(s)"
                        + (f", dashboard {client.dashboard_link}" if client.dashboard_link else "")
                    )
            _execute(client, sweep, pending, device, retries, progress, statuses, reports, errors, attempts)
        except KeyboardInterrupt as err:
            interrupted = err
        finally:
            for r in pending:
                statuses.setdefault(r.name, "interrupted")
            if own_client is not None:
                own_client.close()
            if cluster is not None:
                cluster.close()

    statuses = {r.name: statuses[r.name] for r in sweep.runs}  # expansion order, not completion order
    rows = summary_rows(sweep, statuses, reports, errors, attempts)
    files = write_summary(sweep, rows, reports)
    result = SweepResult(sweep, statuses, errors, attempts, rows, files, sum(attempts.values()))
    if interrupted is not None:
        raise SweepInterrupted(result) from interrupted
    return result


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a sweep; ``result`` holds the summary written for what had finished."""

    def __init__(self, result: SweepResult):
        super().__init__(f"sweep {result.sweep.name} interrupted; {len(result.failed)} run(s) unfinished")
        self.result = result


def _execute(client, sweep, pending, device, retries, progress, statuses, reports, errors, attempts) -> None:
    """Submit the pending runs, resubmit failed ones (bounded), fill statuses/reports/errors and
    attempts (tasks submitted per run)."""
    from distributed import as_completed
    from tqdm import tqdm

    futures = {}

    def submit(run: SweepRun):
        attempts[run.name] += 1
        # pure=False and a unique key: a resubmitted run is a new task, never a cached result.
        key = f"{run.name}-attempt{attempts[run.name]}-{uuid.uuid4().hex[:8]}"
        fut = client.submit(
            run_task, sweep.scene_data, list(run.overrides), str(run.out_dir), device, key=key, pure=False, retries=0
        )
        futures[fut] = run
        return fut

    bar = tqdm(
        total=len(sweep.runs), initial=len(sweep.runs) - len(pending), unit="run", desc=sweep.name, disable=not progress
    )
    try:
        done = as_completed([submit(r) for r in pending])
        for fut in done:
            run = futures.pop(fut)
            if fut.status == "finished":
                reports[run.name] = fut.result()
                statuses[run.name] = "ran" if reports[run.name]["ran"] else "reused"
                bar.update(1)
            else:
                exc = fut.exception() if fut.status == "error" else None
                message = (
                    f"{type(exc).__name__}: {exc}"
                    if exc is not None
                    else f"the task was {fut.status} (lost by the scheduler)"
                )
                errors[run.name].append(message)
                # A SceneError is a property of the run's input (e.g. a mesh too large for the
                # device): another attempt would fail the same way.
                if attempts[run.name] <= retries and not isinstance(exc, SceneError):
                    bar.write(f"{run.name}: attempt {attempts[run.name]} failed ({message.splitlines()[0]}); retrying")
                    done.add(submit(run))
                else:
                    bar.write(f"{run.name}: failed after {attempts[run.name]} attempt(s): {message.splitlines()[0]}")
                    statuses[run.name] = "failed"
                    bar.update(1)
                    bar.set_postfix(failed=sum(s == "failed" for s in statuses.values()))
            fut.release()
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise
    finally:
        bar.close()


# --------------------------------------------------------------------------------------------
# Summary: CSV, HDF5 and the combined plot
# --------------------------------------------------------------------------------------------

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


def _param_text(v) -> str:
    """A parameter value in a table cell: numbers and strings as they are, compound values as JSON."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, str)):
        return repr(v) if isinstance(v, float) else str(v)
    return json.dumps(v)


def write_summary(sweep: Sweep, rows: list[dict], reports: dict) -> dict:
    """``<name>_summary.csv``, ``<name>_summary.h5`` (table + every run's time, tip and twist
    under ``trajectories/<run>``) and ``<name>_trajectories.png`` in the sweep's output dir."""
    import h5py

    sweep.out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = sweep.out_dir / f"{sweep.name}_summary.csv"
    h5_path = sweep.out_dir / f"{sweep.name}_summary.h5"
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
                    *(_param_text(r["values"][k]) for k in sweep.keys),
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

    text = h5py.string_dtype()
    with h5py.File(h5_path, "w") as f:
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
                np.array(values, dtype=np.float64)
                if numeric
                else np.array([_param_text(v) for v in values], dtype=text)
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
    return {"csv": csv_path, "h5": h5_path, "plot": plot_sweep(h5_path)}


# Units of scene fields by their last key part, for plot labels (lcewarp/scene.py).
KEY_UNITS = {
    "intensity": "mW/cm^2",
    "theta": "deg",
    "phi": "deg",
    "half_angle": "deg",
    "temperature": "degC",
    "size": "um",
    "height": "um",
    "voxel": "um",
    "center": "um",
    "beer_length": "um",
    "duration": "s",
    "dt": "s",
    "tau": "s",
    "tau_reference": "s",
    "frame_every": "s",
    "kappa": "MPa",
    "mu": "MPa",
}


def key_label(key: str) -> str:
    """A swept key with its units, e.g. 'lights.0.intensity (mW/cm^2)'."""
    units = KEY_UNITS.get(key.rsplit(".", 1)[-1])
    return f"{key} ({units})" if units else key


def plot_sweep(summary_h5: str | Path, out_path: str | Path | None = None) -> Path | None:
    """The combined figure of a sweep summary: |tip|(t) of every run in one panel and the x-y tip
    paths (top view) beside it, coloured by the first swept value (a colour bar for numbers, log
    scaled when they span a factor of 10 or more; a legend otherwise); a second swept key sets the
    line style. Returns the PNG path, or None when no run has a trajectory."""
    import h5py
    from matplotlib import colormaps
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    summary_h5 = Path(summary_h5)
    with h5py.File(summary_h5, "r") as f:
        name = f.attrs["sweep"]
        keys = json.loads(f.attrs["parameters"])
        runs = []
        for run_name in f["trajectories"]:
            g = f["trajectories"][run_name]
            runs.append((json.loads(g.attrs["values"]), g["time"][...], g["tip"][...]))
    if not runs:
        return None
    out_path = Path(out_path) if out_path else summary_h5.with_name(f"{name}_trajectories.png")
    colour_key = keys[0]
    first = [v[colour_key] for v, _, _ in runs]
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in first)
    if numeric:
        lo, hi = min(first), max(first)
        norm = LogNorm(lo, hi) if lo > 0 and hi >= 10 * lo else Normalize(lo, hi if hi > lo else lo + 1)
        cmap = colormaps["viridis"]
        colour = lambda v: cmap(norm(v))  # noqa: E731
    else:
        distinct = list(dict.fromkeys(json.dumps(x) for x in first))
        colour = lambda v: colormaps["tab10"](distinct.index(json.dumps(v)) % 10)  # noqa: E731
    styles = ("-", "--", ":", "-.")
    style_key = keys[1] if len(keys) > 1 else None
    style_values = list(dict.fromkeys(json.dumps(v[style_key]) for v, _, _ in runs)) if style_key else []

    fig = Figure(figsize=(12.0, 5.0), layout="constrained")
    ax_t, ax_xy = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1.0]})
    for values, time, tip in sorted(
        runs, key=lambda r: json.dumps(r[0][colour_key]) if not numeric else r[0][colour_key]
    ):
        c = colour(values[colour_key])
        ls = styles[style_values.index(json.dumps(values[style_key])) % len(styles)] if style_key else "-"
        for p in range(tip.shape[1]):
            ax_t.plot(time, np.linalg.norm(tip[:, p], axis=1), color=c, ls=ls, lw=1.4)
            ax_xy.plot(tip[:, p, 0], tip[:, p, 1], color=c, ls=ls, lw=1.2)
            ax_xy.plot(tip[-1:, p, 0], tip[-1:, p, 1], "o", color=c, ms=3)
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("|tip displacement| (um)")
    ax_t.grid(alpha=0.3)
    ax_xy.set_xlabel("tip x (um)")
    ax_xy.set_ylabel("tip y (um)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.axhline(0, color="0.8", lw=0.6)
    ax_xy.axvline(0, color="0.8", lw=0.6)
    ax_xy.grid(alpha=0.3)
    ax_xy.set_title("tip paths, top view (dot: last frame)", fontsize=9)
    if numeric:
        from matplotlib.cm import ScalarMappable

        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=[ax_t, ax_xy], label=key_label(colour_key), shrink=0.9)
    else:
        handles = [
            Line2D([], [], color=colormaps["tab10"](k % 10), label=json.loads(s)) for k, s in enumerate(distinct)
        ]
        ax_t.legend(handles=handles, title=key_label(colour_key), fontsize=8)
    if style_key:
        handles = [
            Line2D([], [], color="0.3", ls=styles[k % len(styles)], label=_param_text(json.loads(s)))
            for k, s in enumerate(style_values)
        ]
        ax_xy.legend(handles=handles, title=key_label(style_key), fontsize=8)
    fig.suptitle(f"sweep {name}: {len(runs)} run(s)")
    fig.savefig(out_path, dpi=150)
    return out_path
