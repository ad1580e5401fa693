"""The fields around the light transport (lcewarp/light.py launches them): the attenuation per hex
from the trans fraction, the float32 points of the march and the BVH, each structure's bounds
and whether they meet another's, and the intensity summed over the lights.
"""

import warp as wp

from ..common import ZERO


@wp.kernel(enable_backward=False)
def element_attenuation(
    # Model:
    hexes: wp.array2d(dtype=wp.int32),
    # State in:
    trans: wp.array(dtype=wp.float64),
    # In:
    inverse_beer_length: wp.float64,
    photobleaching: int,
    # Out:
    attenuation: wp.array(dtype=wp.float64),
):
    """lambda_e = (1/l_B) mean_a n_t,a (1/um); with photobleaching off, the fresh 1/l_B."""
    e = wp.tid()
    if photobleaching == 0:
        attenuation[e] = inverse_beer_length
        return
    s = ZERO
    for a in range(8):
        s += trans[hexes[e, a]]
    attenuation[e] = inverse_beer_length * s * wp.float64(0.125)


@wp.kernel(enable_backward=False)
def structure_bounds(
    # Model:
    node_structure: wp.array(dtype=wp.int32),
    # In:
    points: wp.array(dtype=wp.vec3),
    chunk: int,
    # Out:
    lower: wp.array(dtype=wp.vec3),
    upper: wp.array(dtype=wp.vec3),
):
    """Axis-aligned bounds (um) of each structure's nodes (lower, upper preset to +-inf). Thread k
    folds nodes [k chunk, (k + 1) chunk) and merges per structure with one atomic each: a structure's
    nodes are contiguous, so there are few atomics and little contention."""
    begin = wp.tid() * chunk
    end = wp.min(begin + chunk, points.shape[0])
    s = node_structure[begin]
    lo = points[begin]
    hi = lo
    for i in range(begin + 1, end):
        if node_structure[i] != s:
            wp.atomic_min(lower, s, lo)
            wp.atomic_max(upper, s, hi)
            s = node_structure[i]
            lo = points[i]
            hi = lo
        lo = wp.min(lo, points[i])
        hi = wp.max(hi, points[i])
    wp.atomic_min(lower, s, lo)
    wp.atomic_max(upper, s, hi)


@wp.kernel(enable_backward=False)
def isolated_structures(
    # In:
    lower: wp.array(dtype=wp.vec3),
    upper: wp.array(dtype=wp.vec3),
    pad: float,
    # Out:
    isolated: wp.array(dtype=wp.int32),
):
    """isolated[s] = 1 if structure s's bounds, grown by pad (um), meet no other structure's grown
    bounds: then only s's own faces lie in its box, and a ray of s that may pass through them
    (self-shadowing off) can start its BVH query where it leaves the box. Each thread tests all
    boxes: S^2 tests for S structures, 10^6 at 1000 posts, well under a millisecond on a GPU."""
    s = wp.tid()
    free = int(1)
    for t in range(lower.shape[0]):
        if t != s:
            gap = wp.max(lower[t] - upper[s], lower[s] - upper[t])
            if wp.max(wp.max(gap[0], gap[1]), gap[2]) <= 2.0 * pad:
                free = 0
                break
    isolated[s] = free


@wp.kernel(enable_backward=False)
def accumulate_intensity(
    # In:
    optical_depth: wp.array(dtype=wp.float64),
    incident: wp.float64,
    # State out:
    intensity: wp.array(dtype=wp.float64),
):
    """intensity += I0 exp(-tau) (mW/cm^2)."""
    i = wp.tid()
    intensity[i] = intensity[i] + incident * wp.exp(-optical_depth[i])


@wp.kernel(enable_backward=False)
def boundary_points_f32(
    # State in:
    pos: wp.array(dtype=wp.vec3d),
    # Out:
    points: wp.array(dtype=wp.vec3),
):
    """float32 copy of the deformed positions for the ray march and the BVH (Warp meshes are float32)."""
    i = wp.tid()
    p = pos[i]
    points[i] = wp.vec3(wp.float32(p[0]), wp.float32(p[1]), wp.float32(p[2]))
