"""State: the arrays one time step changes (positions, trans fraction, intensity, time)."""

from __future__ import annotations

import numpy as np
import warp as wp


class State:
    """Per-step fields on the model's device.

    positions (N,) vec3d, um (deformed configuration; constrained components hold their
    prescribed values); trans_fraction (N,) float64 in [0, 1], n_t (1 = fully ordered, dark);
    intensity (N,) float64, mW/cm^2, the light reaching each node; time, s.
    """

    def __init__(self, model, positions=None, trans_fraction=None):
        n = model.node_count
        with wp.ScopedDevice(model.device):
            self.positions = (
                wp.clone(model.rest_positions)
                if positions is None
                else wp.array(np.asarray(positions, dtype=np.float64).reshape(n, 3), dtype=wp.vec3d)
            )
            tf = (
                np.ones(n)
                if trans_fraction is None
                else np.broadcast_to(np.asarray(trans_fraction, dtype=np.float64), (n,))
            )
            self.trans_fraction = wp.array(np.ascontiguousarray(tf), dtype=wp.float64)
            self.intensity = wp.zeros(n, dtype=wp.float64)
        self.time = 0.0

    def set_trans_fraction(self, values) -> None:
        """Overwrite n_t from a scalar or an (N,) array."""
        n = self.trans_fraction.shape[0]
        self.trans_fraction.assign(np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=np.float64), (n,))))

    def displacement(self, model) -> np.ndarray:
        """(N, 3) displacement from rest, um."""
        return self.positions.numpy() - model.rest_positions.numpy()
