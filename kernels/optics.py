"""Light transport through the deformed hex mesh (SPEC "Light transport").

Per element attenuation lambda_e = (1 / l_B) * mean of its 8 nodal trans fractions (1/um):
bleached (cis-rich) material becomes transparent, which makes the front travel.

The intensity at a node is I0 exp(-tau) with tau the optical depth along the ray from the node
towards the light. The ray is marched element by element through the current (deformed)
configuration: inside a hex the exit point is the farthest crossing of the ray with the hex's
12 face triangles (each quad split along its 0-2 diagonal), the next hex is the face neighbour
across the exit face, and tau accumulates lambda_e times the path length in each hex, so a
shadow edge is as sharp as the elements (no interpolation blur). Where the ray leaves a
structure, a Warp BVH over the triangulated boundary faces of every structure (refit each step)
finds where it strikes material again: another post, or the same structure once deformed into a
non-convex shape. Air does not attenuate.

Directions: ``toward_light`` is the unit vector from the node to the light (minus the
propagation direction). Ties (a ray exactly along a face or an edge: grazing light, light down
the post axis) are resolved towards the material side, the limit of rays just inside it.
"""

import warp as wp

from .common import HALF, ONE, ZERO, hex_corner_sign, shape_grad_ref

# Local node lists of the six hex faces (outward), as in lcewarp/geometry/voxel.py.
FACE_NODES = wp.constant(wp.types.matrix(shape=(6, 4), dtype=wp.int32)(0, 4, 7, 3, 1, 2, 6, 5, 0, 1, 5, 4, 3, 7, 6, 2, 0, 3, 2, 1, 4, 5, 6, 7))
MAX_MARCH_STEPS = wp.constant(4096)


@wp.kernel(enable_backward=False)
def element_attenuation(
    hexes: wp.array2d(dtype=wp.int32),
    trans: wp.array(dtype=wp.float64),
    inverse_beer_length: wp.float64,
    photobleaching: int,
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


@wp.func
def ray_triangle_t(origin: wp.vec3d, direction: wp.vec3d, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, tol: wp.float64) -> wp.float64:
    """Ray parameter of the crossing with triangle abc (barycentric tolerance tol), or -1."""
    e1 = b - a
    e2 = c - a
    pvec = wp.cross(direction, e2)
    det = wp.dot(e1, pvec)
    scale = wp.length(e1) * wp.length(e2)
    if wp.abs(det) <= wp.float64(1.0e-12) * scale:
        return wp.float64(-1.0)  # ray parallel to the triangle's plane
    inv = ONE / det
    s = origin - a
    u = wp.dot(s, pvec) * inv
    if u < -tol or u > ONE + tol:
        return wp.float64(-1.0)
    qvec = wp.cross(s, e1)
    v = wp.dot(direction, qvec) * inv
    if v < -tol or u + v > ONE + tol:
        return wp.float64(-1.0)
    return wp.dot(e2, qvec) * inv


@wp.func
def element_exit(
    pos: wp.array(dtype=wp.vec3d), hexes: wp.array2d(dtype=wp.int32), e: int, origin: wp.vec3d, direction: wp.vec3d
) -> wp.vec2d:
    """(t, face) where the ray leaves hex e: the farthest crossing with a face triangle whose
    outward normal faces along the ray. Faces the ray enters through or runs along are never
    exits, so a ray along an edge or through a corner cannot bounce back; t = -1 if none."""
    best_t = wp.float64(-1.0)
    best_face = wp.float64(-1.0)
    tol = wp.float64(1.0e-9)
    for f in range(6):
        p0 = pos[hexes[e, FACE_NODES[f, 0]]]
        p1 = pos[hexes[e, FACE_NODES[f, 1]]]
        p2 = pos[hexes[e, FACE_NODES[f, 2]]]
        p3 = pos[hexes[e, FACE_NODES[f, 3]]]
        t = wp.float64(-1.0)
        if wp.dot(wp.cross(p1 - p0, p2 - p0), direction) > ZERO:
            t = wp.max(t, ray_triangle_t(origin, direction, p0, p1, p2, tol))
        if wp.dot(wp.cross(p2 - p0, p3 - p0), direction) > ZERO:
            t = wp.max(t, ray_triangle_t(origin, direction, p0, p2, p3, tol))
        if t > best_t:
            best_t = t
            best_face = wp.float64(f)
    if best_t > wp.float64(-1.0) and best_t < ZERO:
        best_t = ZERO  # a crossing at the start point, within round-off
    return wp.vec2d(best_t, best_face)


@wp.func
def enters_element(pos: wp.array(dtype=wp.vec3d), hexes: wp.array2d(dtype=wp.int32), e: int, corner: int, direction: wp.vec3d) -> int:
    """1 if a ray leaving local corner `corner` of hex e along `direction` goes into the hex.

    The direction is mapped to the element's reference coordinates with the corner Jacobian;
    it enters if it points inwards along every reference axis (zero counts as inwards).
    """
    xi = hex_corner_sign(corner)
    Jm = wp.mat33d()
    for a in range(8):
        Jm += wp.outer(pos[hexes[e, a]], shape_grad_ref(a, xi))
    if wp.abs(wp.determinant(Jm)) <= ZERO:
        return 0
    dxi = wp.inverse(Jm) @ direction
    scale = wp.length(dxi)
    for k in range(3):
        if dxi[k] * xi[k] > wp.float64(1.0e-9) * scale:
            return 0
    return 1


@wp.kernel(enable_backward=False)
def march_optical_depth(
    pos: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    face_neighbors: wp.array2d(dtype=wp.int32),
    node_element_offsets: wp.array(dtype=wp.int32),
    node_elements: wp.array(dtype=wp.int32),
    node_element_corner: wp.array(dtype=wp.int32),
    attenuation: wp.array(dtype=wp.float64),
    bvh: wp.uint64,
    use_bvh: int,
    triangle_element: wp.array(dtype=wp.int32),
    toward_light: wp.vec3d,
    max_optical_depth: wp.float64,
    offset: wp.float64,
    optical_depth: wp.array(dtype=wp.float64),
    path_steps: wp.array(dtype=wp.int32),
):
    """Optical depth (dimensionless) from every node to the light along `toward_light` (unit).

    offset (um) moves the start of a BVH query off the surface just left; path_steps counts the
    hexes each ray crossed (for the benchmark and the tests).
    """
    i = wp.tid()
    w = toward_light
    p = pos[i]
    element = int(-1)
    for k in range(node_element_offsets[i], node_element_offsets[i + 1]):
        if element < 0:
            e = node_elements[k]
            if enters_element(pos, hexes, e, node_element_corner[k], w) == 1:
                element = e
    depth = ZERO
    steps = int(0)
    while steps < MAX_MARCH_STEPS and depth < max_optical_depth:
        if element >= 0:
            hit = element_exit(pos, hexes, element, p, w)
            t = hit[0]
            if t < ZERO:
                element = -1  # degenerate crossing: continue from here as if outside
            else:
                depth += attenuation[element] * t
                p = p + t * w
                steps += 1
                element = face_neighbors[element, int(hit[1])]
        else:
            if use_bvh == 0:
                break
            start = p + offset * w
            q = wp.mesh_query_ray(bvh, wp.vec3(wp.float32(start[0]), wp.float32(start[1]), wp.float32(start[2])),
                                  wp.vec3(wp.float32(w[0]), wp.float32(w[1]), wp.float32(w[2])), wp.float32(1.0e7))
            if not q.result:
                break
            p = start + wp.float64(q.t) * w
            element = triangle_element[q.face]
            steps += 1
    optical_depth[i] = depth
    path_steps[i] = steps


@wp.kernel(enable_backward=False)
def accumulate_intensity(
    optical_depth: wp.array(dtype=wp.float64), incident: wp.float64, intensity: wp.array(dtype=wp.float64)
):
    """intensity += I0 exp(-tau) (mW/cm^2)."""
    i = wp.tid()
    intensity[i] = intensity[i] + incident * wp.exp(-optical_depth[i])


@wp.kernel(enable_backward=False)
def boundary_points_f32(pos: wp.array(dtype=wp.vec3d), points: wp.array(dtype=wp.vec3)):
    """float32 copy of the deformed positions for the BVH (Warp meshes are float32)."""
    i = wp.tid()
    p = pos[i]
    points[i] = wp.vec3(wp.float32(p[0]), wp.float32(p[1]), wp.float32(p[2]))
