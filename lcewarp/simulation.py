"""The coupled time step, assembled from the effects a scene calls for.

One sub-step reads like a sentence: light from the current shape and chemistry, isomerization
over the step, then mechanical equilibrium for the new order field. Each stage is skipped when
its effect is off or when nothing it depends on changed:

- light: no kernel while every light is off; optical depths recomputed only after the shape or
  the chemistry changed;
- chemistry: no kernel in the dark without relaxation (nothing changes), and none once the
  structure has relaxed to rest (``skip_steady``; the skipped dark time is applied exactly, in one
  kernel, when a light comes back on);
- mechanics: no solve when neither the trans fraction nor the temperature changed.

Couplings:

- ``split`` (first order in dt): I(t_n) from (x_n, n_t,n); n_t,n+1 with I(t_n) held over the
  step; x_n+1 = equilibrium(n_t,n+1).
- ``predictor-corrector`` (second order): the split step gives a prediction (x*, n_t*); the light
  I* through it; n_t,n+1 from n_t,n with the mean (I(t_n) + I*) / 2 held over the step; x_n+1 =
  equilibrium(n_t,n+1). Twice the light and mechanics work of ``split``.

Steps are cut at light switching times. A sub-step whose equilibrium fails is halved (up to
``MAX_SUBDIVISIONS`` times, logged); beyond that :class:`StepFailed` names the time, dt and the
structure with the largest residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from lcewarp.chemistry import Isomerization
from lcewarp.device import host_copy
from lcewarp.effects import Effects, order_parameter, temperature_at
from lcewarp.kernels.simulation import average_fields, extrapolate_to, split_error_estimate
from lcewarp.light import LightTransport
from lcewarp.mechanics import EquilibriumError, EquilibriumSolver, SolverOptions
from lcewarp.scene import SimulationSection

COUPLINGS = ("split", "predictor-corrector")
REST_CIS_TOLERANCE = 1e-6  # below this cis fraction everywhere, a dark structure is at rest
STEP_ERROR_WARNING = 0.02  # estimated local error of n_t per step above which dt is called too large


class StepFailed(RuntimeError):
    """A time step could not be completed even after subdividing it."""


@dataclass
class StepLog:
    """What happened during a run: sub-steps, skipped work, subdivisions, solver effort."""

    substeps: int = 0
    subdivisions: list = field(default_factory=list)
    newton_iterations: int = 0
    cg_iterations: int = 0
    stiffness_assemblies: int = 0  # below newton_iterations where simulation.tangent = "reuse"
    mechanics_solves: int = 0
    extrapolated_starts: int = 0  # solves that started from the shape extrapolated from the last two
    light_updates: int = 0
    chemistry_steps: int = 0
    steady_skips: int = 0
    min_jacobian: float = 1.0  # smallest det F met after any equilibrium solve
    energy_increases: int = 0  # equilibrium solves whose energy rose between iterations (beyond round-off)
    max_step_error: float = 0.0  # largest estimated local n_t error of a split step
    step_warnings: list = field(default_factory=list)  # (t s, dt s, estimate) where dt looked too large

    def as_dict(self) -> dict:
        return {k: (v if not isinstance(v, list) else [list(x) for x in v]) for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, stored: dict) -> StepLog:
        """The log as_dict() gave (a resumed run continues the log of the run it resumes)."""
        known = {k: v for k, v in stored.items() if k in cls.__dataclass_fields__}
        return cls(**{k: ([tuple(x) for x in v] if isinstance(v, list) else v) for k, v in known.items()})


class ShapeHistory:
    """The last two solved shapes and, from them, the start of the next equilibrium solve: the
    linear extrapolation x1 + r (x1 - x0), r = (t - t1) / (t1 - t0) (capped at MAX_RATIO).

    Under a smoothly moving front it is an O(dt^2) guess where the last shape is O(dt): on the
    1-post benchmark (3 um, dt = 1 s) a step then takes 3 Newton / ~100 PCG iterations instead of
    4 / ~190. The solver takes the guess only if its energy is the lower one, so a bad guess (a
    light just switched) costs one energy evaluation and nothing else.
    """

    MAX_RATIO = 4.0

    def __init__(self, model):
        self.model = model
        with wp.ScopedDevice(model.device):
            self._spare = [wp.zeros(model.node_count, dtype=wp.vec3d) for _ in range(2)]
            self.guess = wp.zeros(model.node_count, dtype=wp.vec3d)
        self.entries = []  # [(time s, positions)], ascending in time, at most 2

    def clear(self) -> None:
        self._spare += [a for _, a in self.entries]
        self.entries = []

    def record(self, t: float, positions) -> None:
        """positions (um) solved for time t; a shape at or after t (a step redone) is dropped."""
        while self.entries and self.entries[-1][0] >= t:
            self._spare.append(self.entries.pop()[1])
        if len(self.entries) == 2:
            self._spare.append(self.entries.pop(0)[1])
        slot = self._spare.pop()
        wp.copy(slot, positions)
        self.entries.append((t, slot))

    def extrapolate(self, t: float):
        """The guess for time t (self.guess), or None without two earlier shapes."""
        if len(self.entries) < 2:
            return None
        (t0, x0), (t1, x1) = self.entries
        if not t0 < t1 < t:
            return None
        ratio = min((t - t1) / (t1 - t0), self.MAX_RATIO)
        wp.launch(
            extrapolate_to,
            dim=self.model.node_count,
            inputs=[x0, x1, ratio],
            outputs=[self.guess],
            device=self.model.device,
        )
        return self.guess

    def snapshot(self):
        """(t0, t1, x0 (N, 3)) for a checkpoint, with t0 = NaN and x0 None if only one shape is
        held, or None if none; the newest shape (at t1) is the state's positions then."""
        if not self.entries:
            return None
        if len(self.entries) == 1:
            return math.nan, self.entries[0][0], None
        (t0, x0), (t1, _) = self.entries
        return t0, t1, host_copy(x0)

    def restore(self, snapshot, positions) -> None:
        """Undo snapshot(): positions is the state's (solved at t1)."""
        self.clear()
        if snapshot is not None:
            t0, t1, x0 = snapshot
            if x0 is not None and math.isfinite(t0):
                self.record(t0, wp.array(np.asarray(x0), dtype=wp.vec3d, device=self.model.device))
            self.record(t1, positions)


@dataclass
class StepFlags:
    """What the stepping remembers between sub-steps (reset by a fresh Simulation).

    lights_were_on: whether a light was on in the last sub-step (None before the first);
    split_dt: dt of the last lit split step, s, for the step-error estimate (None after a switch);
    dark_time: skipped dark time not yet applied to the trans fraction, s; max_cis_bound: upper
    bound of the cis fraction while dark (inf: unknown); solved_order_scale: the order scale of
    the last equilibrium solve; shape_current: the shape is solved for the current trans fraction.
    """

    lights_were_on: bool | None = None
    split_dt: float | None = None
    dark_time: float = 0.0
    max_cis_bound: float = math.inf
    solved_order_scale: float | None = None
    shape_current: bool = False


class Simulation:
    """Advances a :class:`State` of a model under lights.

    settings: the scene's [simulation] section (:class:`lcewarp.scene.SimulationSection`; default
    its defaults): start temperature and temperature schedule, coupling, solver tolerance,
    preconditioner, stiffness precision, light transport and light cutoff. effects: which physics
    runs (:class:`lcewarp.effects.Effects`; default all but thermal actuation), normally the
    scene's effect plan. The material (with tau and tau_reference) is the model's.
    """

    MAX_SUBDIVISIONS = 5  # halvings of a sub-step whose equilibrium solve fails
    CHECK_JACOBIAN = True  # log the smallest det F after every solve (one reduction)

    def __init__(self, model, lights, settings: SimulationSection | None = None, effects: Effects | None = None):
        settings = settings if settings is not None else SimulationSection()
        effects = effects if effects is not None else Effects()
        self.model = model
        self.settings = settings
        self.effects = effects
        self._order_reference = order_parameter(self.temperature_now(0.0))
        self.light = LightTransport(
            model,
            lights,
            photobleaching=effects.photobleaching,
            inter_shadowing=effects.inter_shadowing,
            self_shadowing=effects.self_shadowing,
            transport=settings.light_transport,
            max_optical_depth=math.log(1.0 / settings.light_cutoff),
        )
        self.chemistry = Isomerization(model, self._relaxation_time(0.0), model.material.excitation_per_intensity)
        self.solver = EquilibriumSolver(model, SolverOptions.from_settings(settings)) if effects.mechanics else None
        self.shape_history = ShapeHistory(model) if effects.mechanics else None
        self.log = StepLog()
        self.flags = StepFlags(shape_current=not effects.mechanics)  # the first step solves once
        with wp.ScopedDevice(model.device):
            self._intensity_start = wp.zeros(model.node_count, dtype=wp.float64)
            self._intensity_previous = wp.zeros(model.node_count, dtype=wp.float64)
            self._step_error = wp.zeros(1, dtype=wp.float64)
            self._trans_start = wp.zeros(model.node_count, dtype=wp.float64)
            self._positions_start = wp.zeros(model.node_count, dtype=wp.vec3d)
            self._zero_intensity = wp.zeros(model.node_count, dtype=wp.float64)

    @property
    def lights(self):
        return self.light.lights

    def temperature_now(self, t: float) -> float:
        return temperature_at(self.settings.temperature_schedule, self.settings.temperature, t)

    def _relaxation_time(self, t: float) -> float:
        if not self.effects.relaxation:
            return math.inf
        return self.model.material.relaxation_time(self.temperature_now(t))

    def _order_scale(self, t: float) -> float:
        if not self.effects.thermal_actuation or self._order_reference <= 0.0:
            return 1.0
        return order_parameter(self.temperature_now(t)) / self._order_reference

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Light switching and temperature-schedule times strictly inside (t0, t1)."""
        times = {b for light in self.lights for b in light.breakpoints() if t0 < b < t1}
        if self.settings.temperature_schedule:
            times |= {p[0] for p in self.settings.temperature_schedule if t0 < p[0] < t1}
        return sorted(times)

    def update_light(self, state, t: float | None = None) -> list[int]:
        """state.intensity for the current shape and chemistry at time t (default state.time)."""
        self._apply_dark_time(state)
        return self.light.update(state, state.time if t is None else t)

    def step(self, state, dt: float) -> None:
        """Advance state by dt (s), cutting at switches and subdividing failed sub-steps."""
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        t_end = state.time + dt
        edges = [state.time, *self.breakpoints(state.time, t_end), t_end]
        for a, b in zip(edges[:-1], edges[1:]):
            state.time = a
            self._advance_robust(state, b - a, depth=0)
        state.time = t_end

    def _advance_robust(self, state, dt: float, depth: int) -> None:
        if self.light.lights_on(state.time + 0.5 * dt):
            self._apply_dark_time(state)
        wp.copy(self._trans_start, state.trans_fraction)
        wp.copy(self._positions_start, state.positions)
        try:
            self._substep(state, dt)
        except EquilibriumError as err:
            wp.copy(state.trans_fraction, self._trans_start)
            wp.copy(state.positions, self._positions_start)
            self.light.invalidate()
            if depth >= self.MAX_SUBDIVISIONS:
                raise StepFailed(
                    f"equilibrium solve failed at t = {state.time:.6g} s with dt = {dt:.3g} s after {depth} "
                    f"subdivisions (structure {self._worst_structure(state)!r}): {err}"
                ) from err
            self.log.subdivisions.append((state.time, dt, str(err)))
            t0 = state.time
            self._advance_robust(state, dt / 2, depth + 1)
            state.time = t0 + dt / 2
            self._advance_robust(state, dt / 2, depth + 1)
            state.time = t0

    def _worst_structure(self, state) -> str:
        """Name of the structure with the largest force residual (for failure messages)."""
        if self.solver is None:
            return "-"
        self.solver.energy_gradient(state.positions, state.trans_fraction, self.solver.gradient)
        g = np.linalg.norm(self.solver.gradient.numpy(), axis=1)
        per = np.zeros(self.model.mesh.structure_count)
        np.add.at(per, self.model.mesh.structure_of_node, g * g)
        return self.model.mesh.names[int(np.argmax(per))]

    def _equilibrate(self, state, t: float) -> None:
        if self.solver is None:
            return
        self.solver.order_scale = self._order_scale(t)
        report = self.solver.solve(state, guess=self.shape_history.extrapolate(t))
        self.shape_history.record(t, state.positions)
        self.log.extrapolated_starts += int(report.started_from_guess)
        self.flags.solved_order_scale = self.solver.order_scale
        self.flags.shape_current = True
        if self.CHECK_JACOBIAN:
            self.log.min_jacobian = min(self.log.min_jacobian, self.solver.min_jacobian(state.positions))
        self.log.mechanics_solves += 1
        energies = np.asarray(report.energies)
        if np.any(np.diff(energies) > self.solver.energy_noise):
            self.log.energy_increases += 1  # must stay 0: the line search only accepts descent
        self.log.newton_iterations += report.newton_iterations
        self.log.cg_iterations += report.cg_iterations
        self.log.stiffness_assemblies += report.assemblies

    def _advance_chemistry(self, state, intensity, dt: float, t: float, source=None) -> None:
        self.chemistry.relaxation_rate = 0.0 if math.isinf(tau := self._relaxation_time(t)) else 1.0 / tau
        self.chemistry.advance(
            source if source is not None else state.trans_fraction,
            intensity,
            dt,
            out=state.trans_fraction if source is not None else None,
        )
        self.log.chemistry_steps += 1
        self.light.invalidate()
        self.flags.shape_current = self.solver is None

    def _check_step_error(self, state) -> None:
        """Estimate the local error of the last split step from how much the light changed over
        it, and log a warning when it exceeds STEP_ERROR_WARNING (dt too large for the front)."""
        if self.flags.split_dt is None:
            return
        self._step_error.zero_()
        wp.launch(
            split_error_estimate,
            dim=self.model.node_count,
            inputs=[
                state.trans_fraction,
                state.intensity,
                self._intensity_previous,
                self.chemistry.excitation_per_intensity,
                self.flags.split_dt,
            ],
            outputs=[self._step_error],
            device=self.model.device,
        )
        estimate = float(self._step_error.numpy()[0])
        self.log.max_step_error = max(self.log.max_step_error, estimate)
        if estimate > STEP_ERROR_WARNING:
            self.log.step_warnings.append((state.time, self.flags.split_dt, estimate))

    def _apply_dark_time(self, state) -> None:
        """Apply the relaxation of skipped dark steps exactly (one kernel, I = 0)."""
        if self.flags.dark_time > 0.0:
            settled = self.flags.shape_current
            self._advance_chemistry(state, self._zero_intensity, self.flags.dark_time, state.time)
            self.flags.dark_time = 0.0
            # The cis fraction was below REST_CIS_TOLERANCE: the solved shape is still at rest.
            self.flags.shape_current = settled

    def _substep(self, state, dt: float) -> None:
        t_mid = state.time + 0.5 * dt
        self.log.substeps += 1
        on = self.light.lights_on(t_mid)
        if on != self.flags.lights_were_on:
            self.flags.split_dt = None  # a light switched: the intensity jump is no step error
        self.flags.lights_were_on = on
        order_scale = self._order_scale(state.time + dt)
        temperature_changes = self.effects.thermal_actuation and order_scale != self.flags.solved_order_scale
        if not on:
            settled = self.flags.shape_current and not temperature_changes
            if settled and not self.effects.relaxation:
                self.log.steady_skips += 1  # dark, no relaxation: nothing changes
                return
            if settled and self.effects.skip_steady and self.flags.max_cis_bound < REST_CIS_TOLERANCE:
                self.flags.dark_time += dt  # at rest: defer the (exact) relaxation
                self.flags.max_cis_bound *= math.exp(-dt / self._relaxation_time(t_mid))
                self.log.steady_skips += 1
                return
            if self.effects.relaxation:
                if not math.isfinite(self.flags.max_cis_bound):
                    self.flags.max_cis_bound = float(1.0 - state.trans_fraction.numpy().min())
                self._advance_chemistry(state, self._zero_intensity, dt, t_mid)
                self.flags.max_cis_bound *= math.exp(-dt / self._relaxation_time(t_mid))
            self._equilibrate(state, state.time + dt)
            return
        self.flags.max_cis_bound = math.inf
        self.light.update(state, t_mid)
        self.log.light_updates += 1
        if self.settings.coupling == "split":
            self._check_step_error(state)
            wp.copy(self._intensity_previous, state.intensity)
            self.flags.split_dt = dt
            self._advance_chemistry(state, state.intensity, dt, t_mid)
            self._equilibrate(state, state.time + dt)
            self.light.invalidate()
            return
        # Predictor-corrector: predict with I(t_n), correct with the mean of I(t_n) and I(t_n+1*).
        wp.copy(self._intensity_start, state.intensity)
        self._advance_chemistry(state, state.intensity, dt, t_mid)
        self._equilibrate(state, state.time + dt)
        self.light.invalidate()
        self.light.update(state, t_mid)
        self.log.light_updates += 1
        wp.launch(
            average_fields,
            dim=self.model.node_count,
            inputs=[self._intensity_start, state.intensity],
            outputs=[state.intensity],
            device=self.model.device,
        )
        self._advance_chemistry(state, state.intensity, dt, t_mid, source=self._trans_start)
        self._equilibrate(state, state.time + dt)
        self.light.invalidate()
