"""Kernels of the coupled time step itself (lcewarp/simulation.py launches them): the guess of the
next shape from the last two, the intensity averaged over a predictor-corrector step, the local
error estimate of a split step, and the gathers of a recorded frame. Units: um, mW/cm^2, s."""

import warp as wp


@wp.kernel(enable_backward=False)
def extrapolate_to(
    # In:
    older: wp.array(dtype=wp.vec3d),
    newer: wp.array(dtype=wp.vec3d),
    ratio: wp.float64,
    # Out:
    out: wp.array(dtype=wp.vec3d),
):
    """out = newer + ratio (newer - older): positions (um) extrapolated from two solved shapes."""
    i = wp.tid()
    out[i] = newer[i] + ratio * (newer[i] - older[i])


@wp.kernel(enable_backward=False)
def average_fields(
    # In:
    a: wp.array(dtype=wp.float64),
    b: wp.array(dtype=wp.float64),
    # Out:
    out: wp.array(dtype=wp.float64),
):
    """out = (a + b) / 2 (out may be a or b)."""
    i = wp.tid()
    out[i] = wp.float64(0.5) * (a[i] + b[i])


@wp.kernel(enable_backward=False)
def split_error_estimate(
    # State in:
    trans: wp.array(dtype=wp.float64),
    intensity_now: wp.array(dtype=wp.float64),
    # In:
    intensity_before: wp.array(dtype=wp.float64),
    gamma_per_intensity: wp.float64,
    dt: wp.float64,
    # Out:
    out: wp.array(dtype=wp.float64),
):
    """out[0] = max_i dt/2 Gamma n_t |I_now - I_before|: the first-order term a split step drops by
    holding the intensity of the step's start (an estimate of the local error in n_t)."""
    i = wp.tid()
    e = wp.float64(0.5) * dt * gamma_per_intensity * trans[i] * wp.abs(intensity_now[i] - intensity_before[i])
    wp.atomic_max(out, 0, e)


@wp.kernel(enable_backward=False)
def gather_surface(
    # State in:
    positions: wp.array(dtype=wp.vec3d),
    trans: wp.array(dtype=wp.float64),
    # In:
    nodes: wp.array(dtype=wp.int32),
    # Out:
    surface_positions: wp.array(dtype=wp.vec3f),
    surface_trans: wp.array(dtype=wp.float32),
):
    """The positions (um) and trans fraction of the surface nodes, in the float32 a result stores
    them in, so that a frame downloads the surface alone."""
    k = wp.tid()
    n = nodes[k]
    surface_positions[k] = wp.vec3f(positions[n])
    surface_trans[k] = wp.float32(trans[n])


@wp.kernel(enable_backward=False)
def gather_positions(
    # State in:
    positions: wp.array(dtype=wp.vec3d),
    # In:
    nodes: wp.array(dtype=wp.int32),
    # Out:
    out: wp.array(dtype=wp.vec3d),
):
    """out[k] = positions[nodes[k]] (um): the top faces a frame measures its tips on."""
    k = wp.tid()
    out[k] = positions[nodes[k]]
