"""the study's upstream recursion of the light transport (LightTransport with transport = "recursion",
lcewarp/light.py): each node's transmission as a combination of the transmissions of the nodes
upstream of it (upstream_system), solved by Jacobi sweeps (upstream_sweep).
"""

import warp as wp

from ..common import BoundarySurface, HexTopology
from .rays import FACE_NODES, RaySpace, Transport, element_exit, face_crossing_weights, first_element


@wp.kernel(enable_backward=False)
def upstream_system(
    # Model:
    topology: HexTopology,
    surface: BoundarySurface,
    # In:
    transport: Transport,
    ray: RaySpace,
    points: wp.array(dtype=wp.vec3),
    attenuation: wp.array(dtype=wp.float64),
    # Out:
    upstream: wp.array2d(dtype=wp.int32),
    coefficient: wp.array2d(dtype=wp.float64),
    source: wp.array(dtype=wp.float64),
):
    """One row of the upstream recursion of docs/physics.md, "Light transport" per node i (transmission
    T = I / I0): T_i = source_i + sum_k coefficient[i, k] T[upstream[i, k]].

    Inside material the ray towards the light leaves the first hex through a face at path length
    l; the crossing interpolates the face's corners (weights a_j): coefficient = exp(-lambda_e l) a_j.
    A node whose ray starts in air takes the light leaving the boundary triangle the BVH finds
    upstream (barycentric weights; air does not attenuate), or the source (T = 1) if none.
    """
    i = wp.tid()
    w = ray.direction
    offset = transport.offset
    hexes = topology.hexes
    face_neighbors = topology.face_neighbors
    p = points[i]
    for k in range(4):
        upstream[i, k] = -1
        coefficient[i, k] = wp.float64(0.0)
    source[i] = wp.float64(0.0)
    element = first_element(topology, points, i, w)
    if element >= 0:
        hit = element_exit(points, hexes, face_neighbors, element, p, ray, -1)
        # A ray that leaves its first hex at once (t = 0: through a face a deformation warped
        # across it, for light along the lattice) runs on in the hex across that face. Taken as
        # starting in air, it had the full light, and every node downstream with it (up to 1 I0
        # after a 1e-4 um deformation).
        previous = int(-1)
        for _ in range(4):
            if hit[0] != 0.0:
                break
            neighbor = face_neighbors[element, int(hit[1])]
            if neighbor < 0:
                break
            previous = element
            element = neighbor
            hit = element_exit(points, hexes, face_neighbors, element, p, ray, previous)
        t = hit[0]
        if t > 0.0:
            f = int(hit[1])
            c0 = hexes[element, FACE_NODES[f, 0]]
            c1 = hexes[element, FACE_NODES[f, 1]]
            c2 = hexes[element, FACE_NODES[f, 2]]
            c3 = hexes[element, FACE_NODES[f, 3]]
            a = face_crossing_weights(points[c0], points[c1], points[c2], points[c3], p + t * w)
            damp = wp.exp(-attenuation[element] * wp.float64(t))
            upstream[i, 0] = c0
            upstream[i, 1] = c1
            upstream[i, 2] = c2
            upstream[i, 3] = c3
            for k in range(4):
                coefficient[i, k] = damp * wp.float64(a[k])
            return
    # The ray starts in air (or grazes a face with no length inside): what reaches the node is
    # what leaves the first material upstream, if any.
    start = p + offset * w
    for _ in range(64):
        if transport.use_bvh == 0:
            break
        q = wp.mesh_query_ray(transport.bvh, start, w, 1.0e7)
        if not q.result:
            break
        same = surface.triangle_structure[q.face] == surface.node_structure[i]
        t0 = surface.triangles[3 * q.face + 0]
        t1 = surface.triangles[3 * q.face + 1]
        t2 = surface.triangles[3 * q.face + 2]
        # A ray leaving along the node's own face (grazing light) re-meets that face within
        # round-off: no light is shaded there, and linking to it would close a loop of weight 1.
        grazing = same and (q.t <= 10.0 * offset or t0 == i or t1 == i or t2 == i)
        # A back face (q.sign <= 0) is no entry: met only within round-off of a face the ray left
        # (see march_optical_depth).
        followed = (same and transport.self_shadowing != 0) or ((not same) and transport.inter_shadowing != 0)
        if q.sign > 0.0 and not grazing and followed:
            upstream[i, 0] = t0
            upstream[i, 1] = t1
            upstream[i, 2] = t2
            coefficient[i, 0] = wp.float64(q.u)
            coefficient[i, 1] = wp.float64(q.v)
            coefficient[i, 2] = wp.float64(1.0 - q.u - q.v)
            return
        start = start + (q.t + offset) * w
    source[i] = wp.float64(1.0)


@wp.kernel(enable_backward=False)
def upstream_sweep(
    # In:
    upstream: wp.array2d(dtype=wp.int32),
    coefficient: wp.array2d(dtype=wp.float64),
    source: wp.array(dtype=wp.float64),
    previous: wp.array(dtype=wp.float64),
    # Out:
    updated: wp.array(dtype=wp.float64),
    change: wp.array(dtype=wp.float64),
):
    """One Jacobi sweep of the upstream recursion: updated = source + W previous;
    change[0] = max(change[0], max |updated - previous|)."""
    i = wp.tid()
    t = source[i]
    for k in range(4):
        j = upstream[i, k]
        if j >= 0:
            t += coefficient[i, k] * previous[j]
    updated[i] = t
    wp.atomic_max(change, 0, wp.abs(t - previous[i]))


@wp.kernel(enable_backward=False)
def transmission_to_depth(
    # In:
    transmission: wp.array(dtype=wp.float64),
    max_optical_depth: wp.float64,
    # Out:
    optical_depth: wp.array(dtype=wp.float64),
):
    """tau = -ln T, capped at max_optical_depth (the march's cutoff)."""
    i = wp.tid()
    t = transmission[i]
    if t <= wp.exp(-max_optical_depth):
        optical_depth[i] = max_optical_depth
    else:
        optical_depth[i] = -wp.log(t)
