"""Per-node trans-to-cis isomerization (docs/physics.md, "Isomerization"), launched by lcewarp/chemistry.py.

    dn_t/dt = -Gamma I n_t + (1 - n_t) / tau

For intensity I held over a step the ODE is linear with constant coefficients; its exact
solution (an exponential integrator, unconditionally stable for any dt) is

    k = Gamma I + 1/tau,   n_eq = (1/tau) / k,   n_t(t + dt) = n_eq + (n_t(t) - n_eq) exp(-k dt)

Units: I in mW/cm^2, Gamma_per_intensity = Gamma * 10 W/m^2 per mW/cm^2 = 1e-4 per (s mW/cm^2),
relaxation_rate = 1/tau in 1/s (0 switches thermal relaxation off).
"""

import warp as wp

from ..common import ONE, ZERO


@wp.func
def trans_after(
    n_t: wp.float64, excitation_rate: wp.float64, relaxation_rate: wp.float64, dt: wp.float64
) -> wp.float64:
    """Exact n_t after dt for constant excitation rate Gamma I (1/s) and relaxation rate 1/tau (1/s)."""
    k = excitation_rate + relaxation_rate
    if k <= ZERO:
        return n_t
    n_eq = relaxation_rate / k
    return n_eq + (n_t - n_eq) * wp.exp(-k * dt)


@wp.kernel(enable_backward=False)
def advance_trans_fraction(
    # State in:
    trans: wp.array(dtype=wp.float64),
    intensity: wp.array(dtype=wp.float64),
    # In:
    gamma_per_intensity: wp.float64,
    relaxation_rate: wp.float64,
    dt: wp.float64,
    # Out:
    out: wp.array(dtype=wp.float64),
):
    """out[i] = n_t(t + dt) with the node's intensity (mW/cm^2) held over the step."""
    i = wp.tid()
    rate = gamma_per_intensity * wp.max(intensity[i], ZERO)
    out[i] = wp.clamp(trans_after(trans[i], rate, relaxation_rate, dt), ZERO, ONE)
