"""The engines the runner's one time loop drives, and the finite-element engine.

An engine is one model of a scene advanced in time (:class:`Engine`): the finite-element model
below (``simulation.model = "fem"``), or the analytic and discrete reduced models
(:mod:`lcewarp.reduced`). The runner (:mod:`lcewarp.runner`) owns everything else: the frame
times, the result file, resuming, the progress bar and the derived outputs.

    engine = build_engine(scene)          # the scene's model
    engine.advance(10.0)                  # to t = 10 s
    frame = engine.frame(["trans_fraction"])
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from lcewarp.record.hdf5 import Checkpoint, Frame
from lcewarp.scene import Scene, SceneError


class Engine(Protocol):
    """What the time loop needs of a model.

    scene: the validated scene; effects: what ran and why ({name: {"ran", "why"}}); device: the
    Warp device it runs on ("cpu", "cuda:0"; "cpu (numpy)" for numpy code); device_label: the
    device in words, for the result file; structure_names (P,); rest_centers (P, 2) um; lights: the expanded
    :class:`lcewarp.light.DirectionalLight` list; resumable: whether :meth:`restore` can continue
    a run from a checkpoint (otherwise a resumed run starts again from t = 0).
    """

    scene: Scene
    effects: dict
    device: str
    device_label: str
    structure_names: list
    rest_centers: np.ndarray
    lights: list
    resumable: bool

    def geometry(self) -> dict:
        """The fixed arrays of the result header (ResultHeader's geometry fields)."""

    def attributes(self) -> dict:
        """Root attributes the engine adds to the result header (beyond the runner's)."""

    def advance(self, t: float, on_step=None) -> None:
        """Advance to time t (s); on_step(t) after every internal step (progress)."""

    def frame(self, fields: list, checkpoint: bool = True) -> Frame:
        """The current instant as a frame, with the per-node fields asked for; with checkpoint, also
        the state a run can be resumed from (the finite-element engine then forgets a kept
        stiffness, so that the resumed run repeats this one)."""

    def log(self) -> dict | None:
        """The run log stored with the result (None: none)."""

    def restore(self, checkpoint: Checkpoint) -> None:
        """Continue from a checkpoint of an earlier run of the same scene."""

    def extra_plots(self, h5_path) -> list:
        """Plots only this model makes (paths)."""


class FiniteElementEngine:
    """The finite-element model of a scene: mesh, model, lights and the time stepper
    (:class:`lcewarp.simulation.Simulation`) with its state. Built by :func:`build`."""

    resumable = True

    def __init__(self, scene, mesh, model, simulation, lights, names, rest_centers, effects):
        import warp as wp

        from lcewarp.device import device_description
        from lcewarp.observables import TopFaces
        from lcewarp.state import State
        from lcewarp.topology import surface_numbering

        self.scene, self.mesh, self.model, self.simulation = scene, mesh, model, simulation
        self.lights, self.structure_names, self.rest_centers, self.effects = lights, names, rest_centers, effects
        self.device = model.device
        self.device_label = f"{device_description(model.device)} ({model.device})"
        surface_nodes, surface_quads = surface_numbering(mesh)
        self.surface_nodes = surface_nodes  # boundary nodes (indices into the mesh's nodes)
        self.surface_quads = surface_quads  # boundary quads as indices into surface_nodes
        self.state = State(model)
        self.top = TopFaces(mesh)
        self.steps = 0
        with wp.ScopedDevice(model.device):  # a frame's gathers, on the device
            self._surface_index = wp.array(surface_nodes, dtype=wp.int32)
            self._surface_positions = wp.zeros(len(surface_nodes), dtype=wp.vec3f)
            self._surface_trans = wp.zeros(len(surface_nodes), dtype=wp.float32)
            self._top_index = wp.array(self.top.nodes, dtype=wp.int32)
            self._top_positions = wp.zeros(len(self.top.nodes), dtype=wp.vec3d)

    def geometry(self) -> dict:
        mesh = self.mesh
        return dict(
            rest_positions=mesh.rest_positions,
            hexes=mesh.hexes,
            structure_of_node=mesh.structure_of_node,
            surface_nodes=self.surface_nodes,
            surface_quads=self.surface_quads,
            structure_of_quad=mesh.structure_of_element[mesh.boundary_element],
        )

    def attributes(self) -> dict:
        return {}

    def advance(self, t: float, on_step=None) -> None:
        """Step by simulation.dt (the last step cut at t) until the state reaches t (s)."""
        from lcewarp.simulation import StepFailed

        state, dt = self.state, self.scene.simulation.dt
        while state.time < t - 1e-9 * max(t, 1.0):
            try:
                self.simulation.step(state, min(dt, t - state.time))
            except StepFailed as err:
                raise StepFailed(f"{self.scene.simulation.name}: step {self.steps + 1}: {err}") from err
            self.steps += 1
            if on_step is not None:
                on_step(state.time)
        state.time = float(t)

    def frame(self, fields: list, checkpoint: bool = True) -> Frame:
        from lcewarp.device import host_copy, launch
        from lcewarp.kernels import simulation as kernels

        state, simulation, device = self.state, self.simulation, self.device
        simulation.update_light(state)
        if checkpoint and simulation.solver is not None:
            # A run resumed from this frame starts without a kept stiffness: so does this one.
            simulation.solver.forget_tangent()
        launch(
            kernels.gather_surface,
            len(self.surface_nodes),
            [state.positions, state.trans_fraction, self._surface_index],
            [self._surface_positions, self._surface_trans],
            device,
        )
        top = self._top_positions
        launch(kernels.gather_positions, len(self.top.nodes), [state.positions, self._top_index], [top], device)
        tip, twist = self.top.measure_top(host_copy(top))
        x = host_copy(state.positions) if checkpoint or "positions" in fields else None
        trans = host_copy(state.trans_fraction) if checkpoint or "trans_fraction" in fields else None
        values = {"positions": x, "trans_fraction": trans}
        if "intensity" in fields:
            values["intensity"] = host_copy(state.intensity)
        history = simulation.shape_history
        return Frame(
            time=state.time,
            tip=tip,
            twist=twist,
            surface_positions=host_copy(self._surface_positions),
            surface_trans_fraction=host_copy(self._surface_trans),
            light_on=np.array([light.is_on(state.time) for light in self.lights], dtype=np.int8),
            positions=x if checkpoint else None,
            trans_fraction=trans if checkpoint else None,
            fields={n: values[n] for n in fields},
            shape_history=history.snapshot() if checkpoint and history is not None else None,
            log=self.log() if checkpoint else None,
        )

    def log(self) -> dict:
        return self.simulation.log.as_dict()

    def restore(self, checkpoint: Checkpoint) -> None:
        from lcewarp.simulation import StepLog

        state, simulation = self.state, self.simulation
        state.positions.assign(checkpoint.positions)
        state.trans_fraction.assign(checkpoint.trans_fraction)
        state.time = checkpoint.time
        if simulation.shape_history is not None:
            simulation.shape_history.restore(checkpoint.shape_history, state.positions)
        simulation.log = StepLog.from_dict(checkpoint.log)

    def extra_plots(self, h5_path) -> list:
        return []


def build(scene: Scene, device: str | None = None) -> FiniteElementEngine:
    """Scene -> the finite-element engine (raises SceneError for what only shows at build time,
    e.g. a mesh too large for the device)."""
    from lcewarp.device import resolve_device
    from lcewarp.effects import plan_effects, structure_geometry
    from lcewarp.geometry import build_hex_mesh
    from lcewarp.geometry.build import structures_from_scene
    from lcewarp.light import scene_lights
    from lcewarp.material import Material
    from lcewarp.model import Model
    from lcewarp.preflight import check_memory, estimated_hexes
    from lcewarp.simulation import Simulation

    if scene.simulation.model != "fem":
        raise SceneError(f"simulation.model = {scene.simulation.model!r}: build() makes the finite-element model")
    device = _resolve(resolve_device, device or scene.simulation.device)
    check_memory(estimated_hexes(scene), device)  # before voxelizing anything
    try:
        structures, names, rest_centers = structures_from_scene(scene)
    except ValueError as err:
        raise SceneError(str(err)) from None
    check_memory(sum(int(s.cells.sum()) for s in structures), device)
    mesh = build_hex_mesh(structures)
    model = Model(mesh, Material.of_scene(scene), device=device)
    lights = scene_lights(scene)
    plan = plan_effects(scene, mesh, *structure_geometry(mesh))
    simulation = Simulation(model, lights, scene.simulation, plan.effects())
    return FiniteElementEngine(scene, mesh, model, simulation, lights, names, rest_centers, plan.decisions)


def _resolve(resolve_device, device: str) -> str:
    try:
        return resolve_device(device)
    except ValueError as err:
        raise SceneError(f"simulation.device: {err}") from None


def build_engine(scene: Scene, device: str | None = None) -> Engine:
    """The engine of the scene's simulation.model: "fem", "analytic" or "discrete"."""
    if scene.simulation.model == "fem":
        return build(scene, device)
    from lcewarp.device import resolve_device
    from lcewarp.reduced import build_reduced

    if scene.simulation.model == "discrete":
        device = _resolve(resolve_device, device or scene.simulation.device)
    return build_reduced(scene, device)
