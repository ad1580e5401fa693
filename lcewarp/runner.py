"""Running a scene: one time loop over the scene's engine, frames recorded as they are made.

    result = lcewarp.run("scenes/paper/fig3ab-dancing.toml")          # files under output.dir
    result = lcewarp.run(scene_dict, write_files=False)       # arrays only, nothing on disk

:func:`run` builds the engine of the scene's model (:mod:`lcewarp.engine`: finite elements,
analytic or discrete) and :func:`time_loop` advances it from frame time to frame time
(output.frame_every; the engine steps by simulation.dt inside, cut at light switches). Frames go
to the HDF5 result as they are made; Ctrl-C, SIGTERM or a failed step leave a valid file holding
every frame so far, and ``resume=True`` continues from its last checkpoint (every frame, or every
output.checkpoint_every) with the wall time and the run log carried on, the frames after it
recomputed to the same bits. An existing result is replaced only with ``overwrite=True``. USD, XDMF and
plots are written from the HDF5 file at the end.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lcewarp.scene import Scene, SceneError, checkpoint_stride, load_scene, scene_to_toml


@dataclass
class Result:
    """Arrays of a run. time (T,) s; tip (T, P, 3) um; twist (T, P) deg; fields: name -> (T, N, ...);
    effects: what ran and why; files: paths written; wall_time s (of the whole run, resumed parts
    included); complete: the run reached its end; device: in words; log: the finite-element
    model's StepLog (None otherwise); resumed_at: the time (s) a resumed run continued from (None:
    a fresh run); frames_in_file: frames in the result file; nothing_to_do: the run was complete
    on disk already and nothing was computed (the arrays are the file's)."""

    name: str
    time: np.ndarray
    tip: np.ndarray
    twist: np.ndarray
    structure_names: list
    rest_centers: np.ndarray
    fields: dict = field(default_factory=dict)
    effects: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    wall_time: float = 0.0
    complete: bool = False
    device: str = ""
    log: object = None
    resumed_at: float | None = None
    frames_in_file: int = 0
    nothing_to_do: bool = False

    @classmethod
    def from_file(cls, path: str | Path, nothing_to_do: bool = False) -> Result:
        """The Result a result file holds (its written frames; fields as recorded)."""
        from lcewarp.record.hdf5 import read_result

        data = read_result(path)
        names = [v.decode() if isinstance(v, bytes) else str(v) for v in np.atleast_1d(data["structure_names"])]
        fields = {k.split("/", 1)[1]: v for k, v in data.items() if k.startswith("fields/")}
        return cls(
            name=str(data["attrs"].get("name", Path(path).stem)),
            time=data["time"],
            tip=data["tip"],
            twist=data["twist"],
            structure_names=names,
            rest_centers=data["rest_centers"],
            fields=fields,
            effects=data["effects"],
            files={"h5": Path(path)},
            wall_time=float(data["status/wall_time"][0]),
            complete=bool(data["status/complete"][0]),
            device=str(data["attrs"].get("device", "")),
            frames_in_file=len(data["time"]),
            nothing_to_do=nothing_to_do,
        )


def result_header(engine, fields: list):
    """The fixed part of a result file: the engine's geometry, the lights and the run's metadata."""
    import warp as wp

    from lcewarp import __version__
    from lcewarp.record.hdf5 import ResultHeader

    scene, lights = engine.scene, engine.lights
    attrs = {
        "name": scene.simulation.name,
        "scene": scene_to_toml(scene),
        "lcewarp_version": __version__,
        "warp_version": wp.__version__,
        "device": engine.device_label,
        "dt": scene.simulation.dt,
        "duration": scene.simulation.duration,
        "frame_every": scene.output.frame_every,
        "effects": json.dumps(engine.effects),
        **engine.attributes(),
    }
    return ResultHeader(
        **engine.geometry(),
        structure_names=engine.structure_names,
        rest_centers=engine.rest_centers,
        light_directions=[light.direction for light in lights],
        light_intensities=[light.intensity for light in lights],
        light_names=[light.name for light in lights],
        light_on_intervals=[light.on for light in lights],
        fields=list(fields),
        attrs=attrs,
    )


def frame_times(duration: float, frame_every: float) -> np.ndarray:
    """0, frame_every, ... up to duration (the last frame at duration itself)."""
    count = int(math.floor(duration / frame_every + 1e-9))
    times = frame_every * np.arange(count + 1)
    if duration - times[-1] > 1e-9 * duration:
        times = np.append(times, duration)
    return times


def run(
    scene: Scene | str | Path | dict,
    overrides: list[str] | None = None,
    device: str | None = None,
    out_dir: str | Path | None = None,
    write_files: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
) -> Result:
    """Run a scene (object, TOML path or dict). Returns the :class:`Result`; with write_files,
    also the HDF5 result (and USD, XDMF, plots as the scene's [output] asks) under out_dir.

    An existing result is never replaced unless ``overwrite``; ``resume`` continues it from its
    last frame (a complete one is left untouched: ``Result.nothing_to_do``)."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene, overrides)
    elif overrides:
        scene = load_scene(scene.model_dump(mode="json", exclude_none=True), overrides)
    h5_path = Path(out_dir or scene.output.dir) / f"{scene.simulation.name}.h5" if write_files else None
    start = _starting_point(scene, h5_path, resume, overwrite)  # before any work
    if start == "complete":
        return Result.from_file(h5_path, nothing_to_do=True)
    from lcewarp.engine import build_engine

    engine = build_engine(scene, device)
    if start is not None and not engine.resumable:
        start = None  # a reduced model runs again from t = 0
    return time_loop(engine, h5_path, start, progress)


def _starting_point(scene: Scene, h5_path: Path | None, resume: bool, overwrite: bool):
    """None (a fresh run), "complete" (resume: nothing to do) or the Checkpoint to resume from;
    SceneError for a result that may not be replaced or was written for another scene."""
    from lcewarp.record.hdf5 import read_checkpoint, result_status

    if h5_path is None or not h5_path.exists():
        return None
    if h5_path.is_dir():
        raise SceneError(f"output: {h5_path} is a folder, where the result file goes; rename it or change output.dir")
    if overwrite and not resume:
        return None
    try:
        complete, frames, stored_scene = result_status(h5_path)
    except (OSError, KeyError):
        if resume:
            return None  # killed while the file was being created: start afresh
        raise SceneError(f"output: {h5_path} exists and is no lcewarp result; remove it or use --overwrite") from None
    if not resume:
        what = "a complete result" if complete else f"an incomplete result ({frames} frames)"
        hint = "" if complete else " or --resume to continue it"
        raise SceneError(f"output: {h5_path} exists, {what}; use --overwrite to replace it{hint}")
    if stored_scene != scene_to_toml(scene):
        raise SceneError(f"--resume: {h5_path} was written for a different scene; remove it or run without --resume")
    if complete:
        return "complete"
    try:
        return read_checkpoint(h5_path)
    except ValueError:
        return None  # killed before its first checkpoint: start afresh


def time_loop(engine, h5_path: Path | None, checkpoint=None, progress: bool = False) -> Result:
    """The one time loop: frames at frame_times(duration, frame_every), the engine advanced from
    each to the next, every frame recorded (to the file as it is made, if h5_path). A checkpoint
    continues an earlier run of the same scene from its last frame."""
    from lcewarp.record.hdf5 import ResultWriter
    from lcewarp.simulation import StepFailed

    scene = engine.scene
    fields = list(dict.fromkeys(scene.output.fields))
    times = frame_times(scene.simulation.duration, scene.output.frame_every)
    stride = checkpoint_stride(scene.output)

    def frame(k: int):  # frame k of times; the first, the last and every stride-th carry a checkpoint
        return engine.frame(fields, checkpoint=k % stride == 0 or k == len(times) - 1)

    recorder = Recorder(fields)
    first, writer = 0, None
    if checkpoint is not None:
        engine.restore(checkpoint)
        first = checkpoint.frames
        recorder.read(h5_path, first)
        writer = ResultWriter(h5_path, resume=True, frames=first)
    elif h5_path is not None:
        writer = ResultWriter(h5_path, result_header(engine, fields))
    bar = _Progress(scene, float(times[-1]), float(times[max(first - 1, 0)])) if progress else None
    guard = RunGuard(writer, bar, engine.log)
    with guard:
        if first == 0:
            recorder.add(frame(0), writer)
        for k in range(max(first, 1), len(times)):
            try:
                engine.advance(float(times[k]), on_step=bar.update if bar is not None else None)
            except StepFailed as err:
                raise StepFailed(f"{err}; the {recorder.count} frames written so far are kept") from err
            recorder.add(frame(k), writer)
        guard.complete = True
    files = {}
    if h5_path is not None:
        files = {"h5": h5_path, **_derived_outputs(scene, h5_path, engine)}
    result = recorder.result(engine, files, guard)
    if checkpoint is not None:
        result.resumed_at, result.wall_time = checkpoint.time, checkpoint.wall_time + guard.wall
    if guard.interrupted is not None:
        raise RunInterrupted(result) from guard.interrupted
    _synchronize(engine)
    return result


def _synchronize(engine) -> None:
    if engine.device != "cpu (numpy)":
        import warp as wp

        wp.synchronize_device(engine.device)


class Recorder:
    """The frames of a run kept in memory (time, tip, twist, the asked-for fields) and written to
    the result file as they are made."""

    def __init__(self, fields: list):
        self.fields = fields
        self.series = {"time": [], "tip": [], "twist": []}
        self.field_values = {n: [] for n in fields}

    @property
    def count(self) -> int:
        return len(self.series["time"])

    def add(self, frame, writer) -> None:
        if writer is not None:
            writer.append(frame)
        for name, values in self.series.items():
            values.append(getattr(frame, name))
        for name in self.fields:
            self.field_values[name].append(frame.fields[name])

    def read(self, h5_path: Path, frames: int) -> None:
        """The first frames of a result being resumed, so that the Result holds the whole run."""
        from lcewarp.record.hdf5 import open_for_reading

        with open_for_reading(h5_path) as f:
            for name, values in self.series.items():
                values.extend(np.asarray(f[name][:frames]))
            for name in self.fields:
                self.field_values[name].extend(np.asarray(f[f"fields/{name}"][:frames]))

    def result(self, engine, files: dict, guard) -> Result:
        P = len(engine.structure_names)
        return Result(
            name=engine.scene.simulation.name,
            time=np.array(self.series["time"], dtype=np.float64),
            tip=np.array(self.series["tip"], dtype=np.float64).reshape(-1, P, 3),
            twist=np.array(self.series["twist"], dtype=np.float64).reshape(-1, P),
            structure_names=engine.structure_names,
            rest_centers=engine.rest_centers,
            fields={n: np.array(v) for n, v in self.field_values.items()},
            effects=engine.effects,
            files=files,
            wall_time=guard.wall,
            complete=guard.complete,
            device=engine.device,
            log=getattr(getattr(engine, "simulation", None), "log", None),
            frames_in_file=self.count if files else 0,
        )


def sigterm_as_interrupt():
    """Make SIGTERM (a scheduler stopping the job) end a run as cleanly as Ctrl-C does; returns
    the function that restores the default. Only the main thread can install signal handlers."""
    install = (
        threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    )
    if install:
        signal.signal(signal.SIGTERM, signal.default_int_handler)

    def restore() -> None:
        if install:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)

    return restore


class RunGuard:
    """The time loop's frame: SIGTERM handled as Ctrl-C, an interruption caught (kept in
    ``interrupted``), and whatever happens the progress bar and the result file closed, the file
    marked complete only if the loop set ``complete``; ``wall`` is the loop's wall time (s).
    log: a callable giving the run log stored with the file (or None)."""

    def __init__(self, writer, bar=None, log=None):
        self.writer, self.bar, self.log = writer, bar, log
        self.complete, self.interrupted, self.wall = False, None, 0.0

    def __enter__(self):
        self._restore_term = sigterm_as_interrupt()
        self.start = time.perf_counter()
        return self

    def __exit__(self, kind, err, traceback) -> bool:
        self.wall = time.perf_counter() - self.start
        self._restore_term()
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close(self.complete, self.wall, self.log() if self.log is not None else None)
        if isinstance(err, KeyboardInterrupt):
            self.interrupted = err
            return True  # the caller raises RunInterrupted with what was recorded
        return False


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped the run; ``result`` holds what was recorded, the file is valid."""

    def __init__(self, result: Result):
        super().__init__(f"run interrupted at t = {result.time[-1] if len(result.time) else 0:.6g} s")
        self.result = result


def _derived_outputs(scene: Scene, h5_path: Path, engine) -> dict:
    """USD, XDMF, plots and the movie from the HDF5 result, as [output] asks (recorders are optional). The
    XDMF sidecar is the finite-element mesh's: the reduced models have no hexes."""
    files = {}
    out = scene.output
    if out.xdmf and scene.simulation.model == "fem":
        from lcewarp.record.xdmf import write_xdmf

        files["xdmf"] = write_xdmf(h5_path)
    if out.usd:
        from lcewarp.record.usd import write_usd

        files["usd"] = write_usd(h5_path)
    if out.plots:
        from lcewarp.record.plots import plot_result

        files["plots"] = plot_result(h5_path) + engine.extra_plots(h5_path)
    if out.movie:
        from lcewarp.render import render

        files["movie"] = render(h5_path, view="oblique", out=h5_path.with_suffix(".mp4"), device=engine.device)
    return files


class _Progress:
    """The progress bar of a run, in simulated seconds."""

    def __init__(self, scene: Scene, end: float, start: float):
        from tqdm import tqdm

        self.bar = tqdm(
            total=end,
            initial=start,
            unit="s sim",
            desc=scene.simulation.name,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]",
        )

    def update(self, t: float) -> None:
        self.bar.update(t - self.bar.n)

    def close(self) -> None:
        self.bar.close()
