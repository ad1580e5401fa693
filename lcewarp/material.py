"""Material constants of the LCE (Model 1 of docs/physics.md), with units and the study's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from lcewarp.kernels.mechanics.hyperelastic import MaterialParams

VOLUMETRIC_LAWS = {"log": 0, "quadratic": 1}
GAS_CONSTANT = 8.314462618  # J/(mol K)
REFERENCE_TEMPERATURE = 60.0  # degC, where tau = the reference tau
# Measured cis half-lives in the LCE (docs/physics.md): (temperature degC, half-life s).
CIS_HALF_LIVES = ((60.0, 40.0), (65.0, 34.0), (85.0, 17.0), (105.0, 6.0))


def arrhenius_activation_energy() -> float:
    """Activation energy Ea (J/mol) of cis-to-trans relaxation: least-squares fit of
    ln t_half = c + Ea / (R T) to the measured half-lives."""
    import numpy as np

    t = np.array([c + 273.15 for c, _ in CIS_HALF_LIVES])
    y = np.log([h for _, h in CIS_HALF_LIVES])
    slope = np.polyfit(1.0 / t, y, 1)[0]
    return float(slope * GAS_CONSTANT)


@dataclass(frozen=True)
class Material:
    """Elastic and nematic constants.

    kappa: bulk modulus, MPa (28). mu: shear modulus, MPa (0.57). Im: Gent limit of Ibar (30);
    math.inf gives neo-Hookean. alpha_ratio: alpha / mu (0.175). beta: order lost per unit cis
    fraction (1). volumetric: 'log' (kappa/2 ln^2 J, the model) or 'quadratic' (kappa/2 (J-1)^2,
    used by common FE codes). locking_free: evaluate the volumetric energy on each element's mean
    dilatation (True, the default) instead of at every Gauss point (False: plain full integration,
    which locks in bending at kappa/mu ~ 49).

    Photochemistry: beer_length l_B, um (5): attenuation length of fresh (all-trans) material;
    tau: cis-to-trans thermal relaxation time, s (120, the FE study's calibration), or
    "arrhenius": tau(T) = tau_reference * exp(Ea/R (1/T - 1/T_60C)) with Ea fitted to the measured
    cis half-lives (see :func:`arrhenius_activation_energy`); tau_reference: tau at 60 C, s (120);
    gamma: Gamma, s^2/kg (1e-5), the excitation rate per W/m^2 (Gamma I is in 1/s).

    Temperature (an assumption of lcewarp; the study states that a hotter stage softens the
    elastomer but gives no law): softening, 1/degC (0): mu(T) = mu exp(-softening (T - 60 C)),
    kappa unchanged; nematic_coupling: "with_modulus" (alpha = alpha_ratio mu(T): the coupling is a
    spontaneous strain times the modulus, as in the neoclassical theory of nematic rubbers, so
    softening changes no free actuation strain and, the post being one material, no bending) or
    "fixed" (alpha stays alpha_ratio mu(60 C): the actuation strain grows as mu(60 C) / mu(T)).
    :meth:`at_temperature` gives the material at a stage temperature.
    """

    kappa: float = 28.0
    mu: float = 0.57
    Im: float = 30.0
    alpha_ratio: float = 0.175
    beta: float = 1.0
    volumetric: str = "log"
    locking_free: bool = True
    beer_length: float = 5.0
    tau: float | str = 120.0
    tau_reference: float = 120.0
    gamma: float = 1.0e-5
    softening: float = 0.0
    nematic_coupling: str = "with_modulus"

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
                raise ValueError(
                    f"material.{name} = {value!r} is out of range (kappa, mu > 0; Im > 3; alpha_ratio, beta >= 0)"
                )
        if not (math.isfinite(self.beer_length) and self.beer_length > 0):
            raise ValueError(f"material.beer_length = {self.beer_length!r} um must be positive and finite")
        if not (math.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"material.gamma = {self.gamma!r} s^2/kg must be positive and finite")
        if isinstance(self.tau, str):
            if self.tau != "arrhenius":
                raise ValueError(f"material.tau must be a time in s (> 0) or 'arrhenius', got {self.tau!r}")
        elif not (self.tau > 0 and not math.isnan(self.tau)):
            raise ValueError(
                f"material.tau = {self.tau!r} s must be > 0 (use math.inf for no relaxation) or 'arrhenius'"
            )
        if not (math.isfinite(self.softening) and self.softening >= 0):
            raise ValueError(f"material.softening = {self.softening!r} 1/degC must be >= 0 and finite")
        if self.nematic_coupling not in ("with_modulus", "fixed"):
            raise ValueError(
                f"material.nematic_coupling must be 'with_modulus' or 'fixed', got {self.nematic_coupling!r}"
            )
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

    @property
    def excitation_per_intensity(self) -> float:
        """Gamma I per unit intensity, 1/s per mW/cm^2 (1 mW/cm^2 = 10 W/m^2): 1e-4 by default."""
        return self.gamma * 10.0

    @classmethod
    def from_section(cls, section) -> Material:
        """The material of a scene's [material] section (:class:`lcewarp.scene.MaterialSection`)."""
        names = ("kappa", "mu", "Im", "alpha_ratio", "beta", "beer_length", "tau", "tau_reference", "softening")
        return cls(nematic_coupling=section.nematic_coupling, **{name: getattr(section, name) for name in names})

    @classmethod
    def of_scene(cls, scene) -> Material:
        """The scene's material at its stage temperature (a schedule's start): mu softened as
        [material] softening says (:meth:`at_temperature`)."""
        return cls.from_section(scene.material).at_temperature(scene.simulation.start_temperature)

    def shear_modulus(self, temperature: float = REFERENCE_TEMPERATURE) -> float:
        """mu(T), MPa, at a stage temperature (degC)."""
        return self.mu * math.exp(-self.softening * (temperature - REFERENCE_TEMPERATURE))

    def at_temperature(self, temperature: float) -> Material:
        """This material at a stage temperature (degC): mu softened, alpha as nematic_coupling says,
        everything else (and the temperature dependence of tau, which relaxation_time applies) as is.
        The result carries softening = 0, so it is not softened twice."""
        from dataclasses import replace

        mu = self.shear_modulus(temperature)
        ratio = self.alpha_ratio if self.nematic_coupling == "with_modulus" else self.alpha_ratio * self.mu / mu
        return replace(self, mu=mu, alpha_ratio=ratio, softening=0.0)

    def relaxation_time(self, temperature: float = REFERENCE_TEMPERATURE) -> float:
        """Cis-to-trans relaxation time tau (s) at ``temperature`` (degC)."""
        if self.tau == "arrhenius":
            ea = arrhenius_activation_energy()
            t, t0 = temperature + 273.15, REFERENCE_TEMPERATURE + 273.15
            return self.tau_reference * math.exp(ea / GAS_CONSTANT * (1.0 / t - 1.0 / t0))
        return float(self.tau)

    def kernel_params(self) -> MaterialParams:
        p = MaterialParams()
        p.kappa = wp.float64(self.kappa)
        p.mu = wp.float64(self.mu)
        p.Im = wp.float64(-1.0 if self.Im == math.inf else self.Im)
        p.nematic = wp.float64(self.alpha * self.beta)
        p.order_scale = wp.float64(1.0)
        p.volumetric = VOLUMETRIC_LAWS[self.volumetric]
        p.mean_dilatation = 1 if self.locking_free else 0
        return p
