"""Explicit Runge-Kutta tableaus of the discrete model's time integration (classic RK4 and
Dormand-Prince 5(4) with its embedded error estimate)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tableau:
    """Explicit Runge-Kutta tableau: nodes c, matrix a (stages x stages, strictly lower), weights
    b, embedded weights b_hat (None: no error estimate), order of b, fsal: the last stage is
    evaluated at the new solution (first same as last)."""

    name: str
    c: tuple
    a: tuple
    b: tuple
    b_hat: tuple | None
    order: int
    fsal: bool

    @property
    def stages(self) -> int:
        return len(self.b)

    def coefficients(self) -> np.ndarray:
        """Rows: stage s (s = 0..S-1: a[s]), then b, then b - b_hat (the error estimate)."""
        S = self.stages
        rows = np.zeros((S + 2, S), dtype=np.float64)
        for s in range(S):
            rows[s, : len(self.a[s])] = self.a[s]
        rows[S] = self.b
        if self.b_hat is not None:
            rows[S + 1] = np.asarray(self.b) - np.asarray(self.b_hat)
        return rows


RK4 = Tableau(
    "rk4", (0.0, 0.5, 0.5, 1.0), ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6), None, 4, False
)
DORMAND_PRINCE = Tableau(
    "dormand-prince-5(4)",
    (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0),
    (
        (),
        (1 / 5,),
        (3 / 40, 9 / 40),
        (44 / 45, -56 / 15, 32 / 9),
        (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
        (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
        (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
    ),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0),
    (5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40),
    5,
    True,
)
RK4_STABILITY = 2.78  # |1 + z + z^2/2 + z^3/6 + z^4/24| < 1 on the negative real axis for z > -2.785
