"""Isomerization stage: advance the trans fraction with the exact exponential integrator."""

from __future__ import annotations

import math

import warp as wp

from lcewarp.kernels.chemistry import isomerization


class Isomerization:
    """n_t per node under the intensity held over each step (kernels/chemistry/isomerization.py).

    relaxation_time: tau, s (math.inf: no thermal relaxation, the relaxation term is not used);
    excitation_per_intensity: Gamma I per mW/cm^2, 1/s.
    """

    def __init__(self, model, relaxation_time: float, excitation_per_intensity: float):
        if not relaxation_time > 0:
            raise ValueError(f"relaxation time tau must be > 0 s, got {relaxation_time!r}")
        self.model = model
        self.relaxation_time = relaxation_time
        self.excitation_per_intensity = excitation_per_intensity
        self.relaxation_rate = 0.0 if math.isinf(relaxation_time) else 1.0 / relaxation_time
        with wp.ScopedDevice(model.device):
            self.scratch = wp.zeros(model.node_count, dtype=wp.float64)

    def advance(self, trans_fraction, intensity, dt: float, out=None) -> None:
        """n_t(t + dt) into ``out`` (default: in place) for ``intensity`` (mW/cm^2) held over dt (s)."""
        target = out if out is not None else self.scratch
        wp.launch(
            isomerization.advance_trans_fraction,
            dim=self.model.node_count,
            inputs=[trans_fraction, intensity, self.excitation_per_intensity, self.relaxation_rate, float(dt)],
            outputs=[target],
            device=self.model.device,
        )
        if out is None:
            wp.copy(trans_fraction, target)
