"""The coupled time step: light from the current shape and chemistry, isomerization over the
step, then mechanical equilibrium for the new cis field.

Two couplings:

- ``split`` (first order in dt): I(t_n) from (x_n, n_t,n); n_t,n+1 with I(t_n) held over the
  step; x_n+1 = equilibrium(n_t,n+1).
- ``predictor-corrector`` (second order): the split step gives a prediction (x*, n_t*); the light
  I* through it; n_t,n+1 from n_t,n with the mean (I(t_n) + I*) / 2 held over the step (the
  exponential integrator is exact for constant I and second order for I linear in time);
  x_n+1 = equilibrium(n_t,n+1). Twice the light and mechanics work of ``split``.

Steps are cut at light switching times so that every sub-step sees constant lights. A sub-step
whose equilibrium solve fails is halved (up to ``max_subdivisions`` times) and the event logged;
beyond that the run stops with :class:`StepFailed` naming the time, dt and structure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from lcewarp.chemistry import Isomerization
from lcewarp.kernels.isomerization import average_fields
from lcewarp.light import LightTransport
from lcewarp.mechanics import EquilibriumError, EquilibriumSolver, SolverOptions

COUPLINGS = ("split", "predictor-corrector")


class StepFailed(RuntimeError):
    """A time step could not be completed even after subdividing it."""


@dataclass
class StepLog:
    """What happened during a run: sub-steps taken, subdivisions, solver work."""

    substeps: int = 0
    subdivisions: list = field(default_factory=list)
    newton_iterations: int = 0
    cg_iterations: int = 0
    mechanics_solves: int = 0


class Simulation:
    """Advances a :class:`State` of a model under lights.

    temperature: degC (sets tau when material.tau = "arrhenius"); mechanics: solve for the shape
    (False: optics and chemistry only); shadowing, photobleaching: see LightTransport;
    relaxation: thermal cis-to-trans relaxation (False: tau = infinity); coupling: 'split' or
    'predictor-corrector'; tau_reference: tau at 60 C for the Arrhenius law, s.
    """

    def __init__(
        self,
        model,
        lights,
        temperature: float = 60.0,
        mechanics: bool = True,
        shadowing: bool = True,
        photobleaching: bool = True,
        relaxation: bool = True,
        coupling: str = "split",
        solver_options: SolverOptions | None = None,
        tau_reference: float = 120.0,
        max_subdivisions: int = 5,
    ):
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling must be one of {COUPLINGS}, got {coupling!r}")
        self.model = model
        self.coupling = coupling
        self.max_subdivisions = max_subdivisions
        material = model.material
        tau = material.relaxation_time(temperature, tau_reference) if relaxation else float("inf")
        self.light = LightTransport(model, lights, shadowing=shadowing, photobleaching=photobleaching)
        self.chemistry = Isomerization(model, tau, material.excitation_per_intensity)
        self.solver = EquilibriumSolver(model, solver_options) if mechanics else None
        self.log = StepLog()
        with wp.ScopedDevice(model.device):
            self._intensity_start = wp.zeros(model.node_count, dtype=wp.float64)
            self._trans_start = wp.zeros(model.node_count, dtype=wp.float64)
            self._positions_start = wp.zeros(model.node_count, dtype=wp.vec3d)

    @property
    def lights(self):
        return self.light.lights

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Light switching times strictly inside (t0, t1)."""
        times = sorted({b for light in self.lights for b in light.breakpoints() if t0 < b < t1})
        return times

    def update_light(self, state, t: float | None = None) -> list[int]:
        """state.intensity for the current shape and chemistry at time t (default state.time)."""
        return self.light.update(state, state.time if t is None else t)

    def step(self, state, dt: float) -> None:
        """Advance state by dt (s), cutting at light switches and subdividing failed sub-steps."""
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        t_end = state.time + dt
        edges = [state.time, *self.breakpoints(state.time, t_end), t_end]
        for a, b in zip(edges[:-1], edges[1:]):
            state.time = a
            self._advance_robust(state, b - a, depth=0)
        state.time = t_end

    def _advance_robust(self, state, dt: float, depth: int) -> None:
        wp.copy(self._trans_start, state.trans_fraction)
        wp.copy(self._positions_start, state.positions)
        try:
            self._substep(state, dt)
        except EquilibriumError as err:
            wp.copy(state.trans_fraction, self._trans_start)
            wp.copy(state.positions, self._positions_start)
            self.light.invalidate()
            if depth >= self.max_subdivisions:
                worst = self._worst_structure(state)
                raise StepFailed(
                    f"equilibrium solve failed at t = {state.time:.6g} s with dt = {dt:.3g} s after {depth} "
                    f"subdivisions (structure {worst!r}): {err}"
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

    def _equilibrate(self, state) -> None:
        if self.solver is None:
            return
        report = self.solver.solve(state)
        self.log.mechanics_solves += 1
        self.log.newton_iterations += report.newton_iterations
        self.log.cg_iterations += report.cg_iterations

    def _substep(self, state, dt: float) -> None:
        t_mid = state.time + 0.5 * dt
        self.log.substeps += 1
        on = self.light.update(state, t_mid)
        if self.coupling == "split" or not on:
            self.chemistry.advance(state.trans_fraction, state.intensity, dt)
            self.light.invalidate()
            self._equilibrate(state)
            self.light.invalidate()
            return
        # Predictor-corrector: predict with I(t_n), correct with the mean of I(t_n) and I(t_n+1*).
        wp.copy(self._intensity_start, state.intensity)
        self.chemistry.advance(state.trans_fraction, state.intensity, dt)
        self.light.invalidate()
        self._equilibrate(state)
        self.light.invalidate()
        self.light.update(state, t_mid)
        wp.launch(
            average_fields, dim=self.model.node_count, inputs=[self._intensity_start, state.intensity],
            outputs=[state.intensity], device=self.model.device,
        )
        self.chemistry.advance(self._trans_start, state.intensity, dt, out=state.trans_fraction)
        self.light.invalidate()
        self._equilibrate(state)
        self.light.invalidate()

