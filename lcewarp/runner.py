"""Running a scene: build the model, step it in time, record frames, resume.

    result = lcewarp.run("scenes/fig3a-dancing.toml")          # files under output.dir
    result = lcewarp.run(scene_dict, write_files=False)       # arrays only, nothing on disk

The time loop steps by simulation.dt, cut at frame times (output.frame_every) and, inside the
step, at light switches. Frames go to the HDF5 result as they are made; Ctrl-C or a failed step
leaves a valid file holding every frame so far, and ``resume=True`` continues from its last
frame. USD, XDMF and plots are written from the HDF5 file at the end.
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

from lcewarp.scene import Scene, SceneError, load_scene, scene_to_toml


@dataclass
class Result:
    """Arrays of a run. time (T,) s; tip (T, P, 3) um; twist (T, P) deg; fields: name -> (T, N, ...);
    effects: what ran and why; files: paths written; wall_time s; complete: the run reached its end."""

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


@dataclass
class Setup:
    """Everything built from a scene before the first step."""

    scene: Scene
    mesh: object
    model: object
    simulation: object
    lights: list
    names: list
    rest_centers: np.ndarray
    effects: dict
    surface_nodes: np.ndarray  # boundary nodes (indices into the mesh's nodes)
    surface_quads: np.ndarray  # boundary quads as indices into surface_nodes


def build(scene: Scene, device: str | None = None) -> Setup:
    """Scene -> mesh, model, lights and the time stepper (raises SceneError for what only shows
    at build time, e.g. a mesh too large for the device)."""
    from lcewarp.device import resolve_device
    from lcewarp.effects import plan_effects, structure_geometry
    from lcewarp.geometry import build_hex_mesh
    from lcewarp.geometry.build import structures_from_scene
    from lcewarp.light import DirectionalLight, lamp_pair
    from lcewarp.material import Material
    from lcewarp.mechanics import SolverOptions
    from lcewarp.model import Model
    from lcewarp.preflight import check_memory, estimated_hexes
    from lcewarp.simulation import Simulation

    if scene.simulation.model != "fem":
        raise SceneError(f"simulation.model = {scene.simulation.model!r} is not available yet; use 'fem'")
    sim = scene.simulation
    try:
        device = resolve_device(device or sim.device)
    except ValueError as err:
        raise SceneError(f"simulation.device: {err}") from None
    check_memory(estimated_hexes(scene), device)  # before voxelizing anything
    try:
        structures, names, rest_centers = structures_from_scene(scene)
    except ValueError as err:
        raise SceneError(str(err)) from None
    check_memory(sum(int(s.cells.sum()) for s in structures), device)
    mesh = build_hex_mesh(structures)
    m = scene.material
    material = Material(
        kappa=m.kappa, mu=m.mu, Im=m.Im, alpha_ratio=m.alpha_ratio, beta=m.beta, beer_length=m.beer_length, tau=m.tau
    )
    model = Model(mesh, material, device=device)
    lights = []
    for k, l in enumerate(scene.lights):
        name = l.name or f"light{k}"
        on = [tuple(iv) for iv in l.on] if l.on is not None else None
        lights += (
            lamp_pair(l.direction, l.intensity, l.half_angle, on, name)
            if l.lamp_pair
            else [DirectionalLight(l.direction, l.intensity, on, name)]
        )
    plan = plan_effects(scene, mesh, *structure_geometry(mesh))
    effects = plan.decisions
    simulation = Simulation(
        model,
        lights,
        temperature=sim.temperature,
        mechanics=plan.ran("mechanics"),
        inter_shadowing=plan.ran("inter_shadowing"),
        self_shadowing=plan.ran("self_shadowing"),
        photobleaching=plan.ran("photobleaching"),
        relaxation=plan.ran("relaxation"),
        coupling=sim.coupling,
        solver_options=SolverOptions(
            rtol=sim.rtol, preconditioner=sim.preconditioner, stiffness_precision=sim.stiffness_precision
        ),
        tau_reference=m.tau_reference,
        temperature_schedule=sim.temperature_schedule,
        thermal_actuation=plan.ran("thermal_actuation"),
        skip_steady=plan.ran("skip_steady"),
        light_transport=sim.light_transport,
        light_cutoff=sim.light_cutoff,
    )
    surface_nodes, surface_quads = np.unique(mesh.boundary_quads, return_inverse=True)
    return Setup(
        scene,
        mesh,
        model,
        simulation,
        lights,
        names,
        rest_centers,
        effects,
        surface_nodes,
        surface_quads.reshape(-1, 4),
    )


def _header(setup: Setup, fields):
    from lcewarp.record.hdf5 import ResultHeader

    mesh = setup.mesh
    import warp as wp

    from lcewarp import __version__
    from lcewarp.device import device_description

    scene = setup.scene
    attrs = {
        "name": scene.simulation.name,
        "scene": scene_to_toml(scene),
        "lcewarp_version": __version__,
        "warp_version": wp.__version__,
        "device": f"{device_description(setup.model.device)} ({setup.model.device})",
        "dt": scene.simulation.dt,
        "duration": scene.simulation.duration,
        "frame_every": scene.output.frame_every,
        "effects": json.dumps(setup.effects),
    }
    return ResultHeader(
        rest_positions=mesh.rest_positions,
        hexes=mesh.hexes,
        structure_of_node=mesh.structure_of_node,
        structure_names=setup.names,
        rest_centers=setup.rest_centers,
        surface_nodes=setup.surface_nodes,
        surface_quads=setup.surface_quads,
        structure_of_quad=mesh.structure_of_element[mesh.boundary_element],
        light_directions=[l.direction for l in setup.lights],
        light_intensities=[l.intensity for l in setup.lights],
        light_names=[l.name for l in setup.lights],
        light_on_intervals=[l.on for l in setup.lights],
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
    progress: bool = False,
) -> Result:
    """Run a scene (object, TOML path or dict). Returns the :class:`Result`; with write_files,
    also the HDF5 result (and USD, XDMF, plots as the scene's [output] asks) under out_dir."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene, overrides)
    elif overrides:
        scene = load_scene(scene.model_dump(mode="json", exclude_none=True), overrides)
    if scene.simulation.model != "fem":
        from lcewarp.reduced import run_reduced

        return run_reduced(
            scene, device=device, out_dir=Path(out_dir or scene.output.dir), write_files=write_files, progress=progress
        )
    setup = build(scene, device)
    return _time_loop(setup, Path(out_dir or scene.output.dir), write_files, resume, progress)


def _time_loop(setup: Setup, out_dir: Path, write_files: bool, resume: bool, progress: bool) -> Result:
    import warp as wp

    from lcewarp.observables import TopFaces
    from lcewarp.record.hdf5 import Frame, ResultWriter, read_checkpoint
    from lcewarp.simulation import StepFailed
    from lcewarp.state import State

    scene, model, simulation = setup.scene, setup.model, setup.simulation
    fields = list(dict.fromkeys(scene.output.fields))
    times = frame_times(scene.simulation.duration, scene.output.frame_every)
    h5_path = out_dir / f"{scene.simulation.name}.h5"
    state = State(model)
    first = 0
    writer = None
    if write_files:
        checkpoint = None
        if resume and h5_path.exists():
            try:
                checkpoint = read_checkpoint(h5_path)
            except ValueError:
                checkpoint = None  # killed before its first checkpoint: start afresh
        if checkpoint is not None:
            t0, positions, trans, frames, scene_text, shape_history = checkpoint
            if scene_text != scene_to_toml(scene):
                raise SceneError(
                    f"--resume: {h5_path} was written for a different scene; remove it or run without --resume"
                )
            state.positions.assign(positions)
            state.trans_fraction.assign(trans)
            state.time = t0
            if simulation.shape_history is not None:
                simulation.shape_history.restore(shape_history, state.positions)
            first = frames
            writer = ResultWriter(h5_path, resume=True, frames=frames)
        else:
            writer = ResultWriter(h5_path, _header(setup, fields))
    surface_nodes = setup.surface_nodes
    top = TopFaces(model.mesh)
    recorded = {k: [] for k in ("time", "tip", "twist")}
    recorded_fields = {n: [] for n in fields}

    def record():
        simulation.update_light(state)
        # .numpy() of a CPU array is a view of the live state: copy what is kept.
        x = state.positions.numpy().copy()
        trans = state.trans_fraction.numpy().copy()
        tip, twist = top.measure(x)
        values = {
            "positions": x,
            "trans_fraction": trans,
            "intensity": state.intensity.numpy().copy() if "intensity" in fields else None,
        }
        frame = Frame(
            time=state.time,
            tip=tip,
            twist=twist,
            surface_positions=x[surface_nodes].astype(np.float32),
            surface_trans_fraction=trans[surface_nodes].astype(np.float32),
            light_on=np.array([l.is_on(state.time) for l in setup.lights], dtype=np.int8),
            positions=x,
            trans_fraction=trans,
            fields={n: values[n] for n in fields},
            shape_history=simulation.shape_history.snapshot()
            if writer is not None and simulation.shape_history
            else None,
        )
        if writer is not None:
            writer.append(frame)
        for k in recorded:
            recorded[k].append(getattr(frame, k))
        for n in fields:
            recorded_fields[n].append(frame.fields[n])

    guard = RunGuard(writer, _progress(progress, scene, times[-1], state.time), simulation.log.as_dict)
    bar = guard.bar
    steps = 0
    with guard:
        if first == 0:
            record()
        for target in times[max(first, 1) :]:
            while state.time < target - 1e-9 * max(target, 1.0):
                dt = min(scene.simulation.dt, target - state.time)
                try:
                    simulation.step(state, dt)
                except StepFailed as err:
                    raise StepFailed(
                        f"{scene.simulation.name}: step {steps + 1}: {err}; the {len(recorded['time'])} "
                        f"frames written so far are kept"
                    ) from err
                steps += 1
                if bar is not None:
                    bar.update(state.time, time.perf_counter() - guard.start)
            state.time = float(target)
            record()
        guard.complete = True
    files = {}
    if write_files:
        files["h5"] = h5_path
        files.update(_derived_outputs(scene, h5_path))
    result = Result(
        name=scene.simulation.name,
        time=np.array(recorded["time"]),
        tip=np.array(recorded["tip"]),
        twist=np.array(recorded["twist"]),
        structure_names=setup.names,
        rest_centers=setup.rest_centers,
        fields={n: np.array(v) for n, v in recorded_fields.items()},
        effects=setup.effects,
        files=files,
        wall_time=guard.wall,
        complete=guard.complete,
        device=model.device,
        log=simulation.log,
    )
    if guard.interrupted is not None:
        raise RunInterrupted(result) from guard.interrupted
    wp.synchronize_device(model.device)
    return result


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


def _derived_outputs(scene: Scene, h5_path: Path) -> dict:
    """USD, XDMF and plots from the HDF5 result, as [output] asks (recorders are optional)."""
    files = {}
    out = scene.output
    if out.xdmf:
        from lcewarp.record.xdmf import write_xdmf

        files["xdmf"] = write_xdmf(h5_path)
    if out.usd:
        from lcewarp.record.usd import write_usd

        files["usd"] = write_usd(h5_path)
    if out.plots:
        from lcewarp.record.plots import plot_result

        files["plots"] = plot_result(h5_path)
    return files


class _Progress:
    def __init__(self, scene: Scene, end: float, start: float):
        from tqdm import tqdm

        self.bar = tqdm(
            total=end,
            initial=start,
            unit="s sim",
            desc=scene.simulation.name,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]",
        )

    def update(self, t: float, wall: float) -> None:
        self.bar.update(t - self.bar.n)

    def close(self) -> None:
        self.bar.close()


def _progress(enabled: bool, scene: Scene, end: float, start: float):
    return _Progress(scene, end, start) if enabled else None
