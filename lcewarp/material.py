"""Material constants of the LCE (SPEC Model 1), with units and the study's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass

from lcewarp.kernels.hyperelastic import MaterialParams

import warp as wp

VOLUMETRIC_LAWS = {"log": 0, "quadratic": 1}


@dataclass(frozen=True)
class Material:
    """Elastic and nematic constants.

    kappa: bulk modulus, MPa (28). mu: shear modulus, MPa (0.57). Im: Gent limit of Ibar (30);
    math.inf gives neo-Hookean. alpha_ratio: alpha / mu (0.175). beta: order lost per unit cis
    fraction (1). volumetric: 'log' (kappa/2 ln^2 J, the model) or 'quadratic' (kappa/2 (J-1)^2,
    used by common FE codes). locking_free: evaluate the volumetric energy on each element's mean
    dilatation (True, the default) instead of at every Gauss point (False: plain full integration,
    which locks in bending at kappa/mu ~ 49).
    """

    kappa: float = 28.0
    mu: float = 0.57
    Im: float = 30.0
    alpha_ratio: float = 0.175
    beta: float = 1.0
    volumetric: str = "log"
    locking_free: bool = True

    def __post_init__(self):
        checks = {
            "kappa": self.kappa > 0,
            "mu": self.mu > 0,
            "Im": self.Im > 3,
            "alpha_ratio": self.alpha_ratio >= 0,
            "beta": self.beta >= 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not ok or not (math.isfinite(value) or (name == "Im" and value == math.inf)):
                raise ValueError(f"material.{name} = {value!r} is out of range (kappa, mu > 0; Im > 3; alpha_ratio, beta >= 0)")
        if self.volumetric not in VOLUMETRIC_LAWS:
            raise ValueError(f"material.volumetric must be one of {sorted(VOLUMETRIC_LAWS)}, got {self.volumetric!r}")

    @property
    def alpha(self) -> float:
        """Strain-order coupling alpha = alpha_ratio * mu, MPa."""
        return self.alpha_ratio * self.mu

    @property
    def youngs_modulus(self) -> float:
        """Small-strain Young's modulus E = 9 kappa mu / (3 kappa + mu), MPa."""
        return 9 * self.kappa * self.mu / (3 * self.kappa + self.mu)

    @property
    def poisson_ratio(self) -> float:
        return (3 * self.kappa - 2 * self.mu) / (2 * (3 * self.kappa + self.mu))

    def kernel_params(self) -> MaterialParams:
        p = MaterialParams()
        p.kappa = wp.float64(self.kappa)
        p.mu = wp.float64(self.mu)
        p.Im = wp.float64(-1.0 if self.Im == math.inf else self.Im)
        p.nematic = wp.float64(self.alpha * self.beta)
        p.volumetric = VOLUMETRIC_LAWS[self.volumetric]
        p.mean_dilatation = 1 if self.locking_free else 0
        return p
