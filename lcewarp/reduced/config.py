"""Scene section ``[reduced]``: parameters of the reduced models (see lcewarp/reduced).

Shared by both reduced models:

    kinetics            false   first-order activation kinetics of the cis fraction (rate Gamma I + 1/tau,
                                exact exponential per step), so that the model follows light schedules;
                                false: the lit material is at its photostationary cis fraction at once
    penetration_depth   None    um, depth l_B of the activated layer; None = material.beer_length

Model 2, ``simulation.model = "analytic"`` (single square posts, lcewarp/reduced/analytic.py):

    branch              "auto"  "seeking" (y = y1 + y2) | "avoiding" (y = y1 - y2) along the shear
                                direction, as printed in the supplement; "auto": per lit face, the shear mode
                                along the shear direction plus the bending mode towards that face
    bending             "closed-form"   the closed form of Supplementary Model 2 (h1, h2, y2) | "balance": the force and
                                moment balance of the bilayer section (they differ, see analytic.py)

Model 3, ``simulation.model = "discrete"`` (arrays of cylindrical posts, lcewarp/reduced/discrete.py):

    l_shadow            300     um, length L_shadow of each post's triangular shadow (fit parameter)
    p_light             None    uN/um^3 per unit cis fraction, force density P_light of activated
                                material; None = 3 E e_zz / h per post (beam theory, see discrete.py)
    k_x, k_y            None    uN/um, tip springs; None = 3 E I / h^3 per post (cantilever, I = pi a^4/64)
    delta_non           1.0     um, thickness delta_non of the non-responsive outer ring
    disks               10      N, disks in each post's stack
    cells               16      Gauss cells across each disk's lit width (kinetics state, colours)
    response_time       None    s, time constant of the tip following its force, du/dt = (F/k - u)/t_r;
                                None = 10 s without kinetics (it then stands for the chemistry),
                                2 s with kinetics (the chemistry sets the pace; this is the lag)
    integrator          "rk4"   "rk4" (classic, fixed steps of min(simulation.dt, response_time)) |
                                "adaptive" (Dormand-Prince 5(4) with error control)
    rtol, atol          1e-4, 1e-3 um   tolerances of the adaptive integrator
    lamp_angle          10      deg, lights whose horizontal directions lie within this angle share one
                                activated crescent (a lamp, e.g. the +-1 deg lamp pair)
    segments            12      sides of the cylinder drawn for each post in the HDF5/USD surface
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

_PositiveLength = Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)]


class ReducedSection(BaseModel):
    """Parameters of model = "analytic" and model = "discrete" (ignored by model = "fem")."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # Shared.
    kinetics: bool = False
    penetration_depth: _PositiveLength | None = None  # um; None = material.beer_length

    # Model 2 (analytic).
    branch: Literal["auto", "seeking", "avoiding"] = "auto"
    bending: Literal["closed-form", "balance"] = "closed-form"

    # Model 3 (discrete).
    l_shadow: _PositiveLength = 300.0  # um
    p_light: Annotated[float, Field(allow_inf_nan=False, ge=-1000.0, le=1000.0)] | None = None  # uN/um^3 per unit n_c
    k_x: Annotated[float, Field(gt=0, le=1000000.0, allow_inf_nan=False)] | None = None  # uN/um
    k_y: Annotated[float, Field(gt=0, le=1000000.0, allow_inf_nan=False)] | None = None  # uN/um
    delta_non: Annotated[float, Field(ge=0, le=1e4, allow_inf_nan=False)] = 1.0  # um
    disks: Annotated[int, Field(ge=2, le=1000)] = 10
    cells: Annotated[int, Field(ge=2, le=256)] = 16
    response_time: Annotated[float, Field(gt=0, le=10000000.0, allow_inf_nan=False)] | None = None  # s
    integrator: Literal["rk4", "adaptive"] = "rk4"
    rtol: Annotated[float, Field(gt=0, lt=1)] = 1e-4
    atol: Annotated[float, Field(gt=0, le=1e3, allow_inf_nan=False)] = 1e-3  # um
    lamp_angle: Annotated[float, Field(ge=0, lt=90, allow_inf_nan=False)] = 10.0  # deg
    segments: Annotated[int, Field(ge=4, le=256)] = 12

    @field_validator("cells", "segments")
    @classmethod
    def _even(cls, v: int) -> int:
        # Cells pair up across the light axis (mirror-exact sums); cylinder caps are split into quads.
        if v % 2:
            raise ValueError(f"must be even, got {v}")
        return v

    @field_validator("p_light")
    @classmethod
    def _nonzero(cls, v):
        if v is not None and v == 0:
            raise ValueError("must be non-zero (negative: activated material pushes the post away from the light)")
        return v

    def resolved_response_time(self) -> float:
        """response_time in s with its default applied (see the module docstring)."""
        if self.response_time is not None:
            return float(self.response_time)
        return 2.0 if self.kinetics else 10.0
