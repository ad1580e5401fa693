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

from ..common import ZERO

# Local node lists of the six hex faces (outward), as in lcewarp/geometry/voxel.py.
FACE_NODES = wp.constant(
    wp.types.matrix(shape=(6, 4), dtype=wp.int32)(
        0, 4, 7, 3, 1, 2, 6, 5, 0, 1, 5, 4, 3, 7, 6, 2, 0, 3, 2, 1, 4, 5, 6, 7
    )
)
MAX_MARCH_STEPS = wp.constant(4096)
# A ray that advances less than the BVH offset this many steps in a row is stuck on a degenerate
# crossing (a grazing ray on a warped face or edge, where float32 round-off decides each side):
# it is moved on by STALL_SKIP offsets (attenuated by the hex it is in), which ends any cycle.
# Measured on 100 posts after one lit step (CPU, benchmarks/light_in_run.py): without this guard
# and the no-way-back rule of element_exit, 7,944 rays ran into MAX_MARCH_STEPS and the light
# took 10.2 s against 4.0 s at rest; with them, no ray does (the longest takes 818 steps), 4.4 s.
MAX_STALLS = wp.constant(8)
STALL_SKIP = wp.constant(64.0)
# march_optical_depth's stages (see its docstring).
EXACT_RAYS = wp.constant(0)
SURFACE_RAYS = wp.constant(1)
INTERIOR_RAYS = wp.constant(2)
# What the surface stage gave a node (outside_ready): nothing; the node's own ray, which starts in
# air (its light is then also the light arriving from outside there); or only the light arriving
# from outside (the node's own ray, into material, is marched by the interior stage).
NOT_MARCHED = wp.constant(0)
OWN_RAY_MARCHED = wp.constant(1)
OUTSIDE_MARCHED = wp.constant(2)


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


mat83f = wp.types.matrix(shape=(8, 3), dtype=wp.float32)


@wp.struct
class RaySpace:
    """A fixed ray direction's shear to ray space (Woop, Benthin and Wald, JCGT 2013): the
    direction's largest axis kz becomes the ray axis, kx and ky the image plane (swapped where
    d[kz] < 0, which keeps the handedness); shear = (d[kx]/d[kz], d[ky]/d[kz], 1/d[kz]).
    Built once per light on the host (ray_space in lcewarp/light.py)."""

    kx: int
    ky: int
    kz: int
    shear: wp.vec3


@wp.func
def to_ray_space(x: wp.vec3, origin: wp.vec3, ray: RaySpace) -> wp.vec3:
    """x relative to the ray origin, sheared so that the ray is the +z axis: a point is on the
    ray iff its first two coordinates vanish, and the third is then its ray parameter."""
    a = x - origin
    return wp.vec3(a[ray.kx] - ray.shear[0] * a[ray.kz], a[ray.ky] - ray.shear[1] * a[ray.kz], ray.shear[2] * a[ray.kz])


@wp.func
def edge_function(corners: mat83f, i: int, j: int) -> float:
    """2D cross product of ray-space corners i and j, always evaluated in the order (min, max):
    edge_function(j, i) is then exactly -edge_function(i, j), so the two triangles on either side of
    an edge see the ray on opposite sides of it, never on neither (watertight), and a ray exactly
    through the edge (value 0) crosses both."""
    lo = wp.min(i, j)
    hi = wp.max(i, j)
    v = corners[lo, 0] * corners[hi, 1] - corners[lo, 1] * corners[hi, 0]
    return wp.where(i < j, v, -v)


@wp.func
def exit_triangle_t(corners: mat83f, a: int, b: int, c: int) -> float:
    """Ray parameter where the ray leaves through triangle (a, b, c) of ray-space corners
    (outward normal along the ray), or -1e30 if it does not cross it or the triangle faces
    against or along the ray. A ray through an edge or a vertex crosses every triangle there.

    The edge functions u, v, w of an exit triangle are <= 0 where the ray crosses it; up to
    1e-5 of their sum is let through, as the march's origin (the last exit point, rounded to
    float32) can sit a rounding error outside the hex it enters: without this a ray along a face
    or through an edge would miss its exit."""
    u = edge_function(corners, c, b)
    v = edge_function(corners, a, c)
    w = edge_function(corners, b, a)
    det = u + v + w
    if det >= 0.0:  # faces against the ray (det > 0) or contains it (det = 0)
        return -1.0e30
    if wp.max(u, wp.max(v, w)) > 1.0e-5 * (wp.abs(u) + wp.abs(v) + wp.abs(w)):
        return -1.0e30
    return (u * corners[a, 2] + v * corners[b, 2] + w * corners[c, 2]) / det


@wp.func
def element_exit(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    face_neighbors: wp.array2d(dtype=wp.int32),
    e: int,
    origin: wp.vec3,
    ray: RaySpace,
    previous: int,
) -> wp.vec2:
    """(t, face) where the ray from origin leaves hex e: the farthest crossing with a face
    triangle (each quad split along its 0-2 diagonal) whose outward normal faces along the ray.
    Faces the ray enters through or runs along are never exits, so a ray along an edge or through a
    corner cannot bounce back; nor is the face back to `previous`, the hex the ray came from (-1:
    none): on a deformed, warped face shared by two hexes the two sides split the quad along
    different diagonals, and a ray grazing it could otherwise pass back and forth at zero length.
    t = -1 if none; a crossing behind the origin within round-off counts as t = 0.

    The crossings are found in ray space with edge functions shared between the triangles of the
    hex (watertight: a ray from inside always finds its exit); the 8 corners are gathered and
    transformed once per hex (each is shared by three faces)."""
    corners = mat83f()
    for k in range(8):
        corners[k] = to_ray_space(points[hexes[e, k]], origin, ray)
    best_t = float(-1.0e30)
    best_face = float(-1.0)
    for f in range(6):
        if previous >= 0 and face_neighbors[e, f] == previous:
            continue
        q0 = FACE_NODES[f, 0]
        q2 = FACE_NODES[f, 2]
        t = wp.max(
            exit_triangle_t(corners, q0, FACE_NODES[f, 1], q2), exit_triangle_t(corners, q0, q2, FACE_NODES[f, 3])
        )
        if t > best_t:
            best_t = t
            best_face = float(f)
    if best_t <= -1.0e29:
        return wp.vec2(-1.0, -1.0)
    return wp.vec2(wp.max(best_t, 0.0), best_face)


@wp.func
def enters_element(
    points: wp.array(dtype=wp.vec3), hexes: wp.array2d(dtype=wp.int32), e: int, corner: int, direction: wp.vec3
) -> int:
    """1 if a ray leaving local corner `corner` of hex e along `direction` goes into the hex.

    The direction is mapped to the element's reference coordinates with the corner Jacobian;
    it enters if it points inwards along every reference axis (zero counts as inwards).
    """
    sx = ((corner + 1) >> 1) & 1
    sy = (corner >> 1) & 1
    sz = (corner >> 2) & 1
    xi = wp.vec3(float(2 * sx - 1), float(2 * sy - 1), float(2 * sz - 1))
    # Edges from this corner to its neighbours across x, y, z (local indices corner ^ 1, ^ 3, ^ 4):
    # at a corner the trilinear map is exact along them, so they give the corner Jacobian (x 1/2).
    c = points[hexes[e, corner]]
    ex = points[hexes[e, corner ^ 1]] - c
    ey = points[hexes[e, corner ^ 3]] - c
    ez = points[hexes[e, corner ^ 4]] - c
    Jm = wp.matrix_from_cols(-xi[0] * ex, -xi[1] * ey, -xi[2] * ez)
    if wp.abs(wp.determinant(Jm)) <= 0.0:
        return 0
    dxi = wp.inverse(Jm) @ direction
    scale = wp.length(dxi)
    for k in range(3):
        if dxi[k] * xi[k] > 1.0e-5 * scale:
            return 0
    return 1


@wp.func
def first_element(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    node_element_offsets: wp.array(dtype=wp.int32),
    node_elements: wp.array(dtype=wp.int32),
    node_element_corner: wp.array(dtype=wp.int32),
    i: int,
    direction: wp.vec3,
) -> int:
    """The hex of node i that a ray from the node along `direction` goes into, or -1 (it starts in air)."""
    for k in range(node_element_offsets[i], node_element_offsets[i + 1]):
        e = node_elements[k]
        if enters_element(points, hexes, e, node_element_corner[k], direction) == 1:
            return e
    return -1


@wp.func
def probe_face(ray: RaySpace, k: int) -> int:
    """The k-th face (0..5) across which a ray that found no exit tries the neighbour: first the
    two faces normal to the axis of the ray direction's smallest component (the faces it runs most
    nearly along), then those of the other image-plane axis, the ray axis' last. A voxel hex's
    faces 2a and 2a + 1 are normal to axis a at rest (lcewarp/geometry/voxel.py HEX_FACES), and a
    ray misses its exit where it runs along a face: after 20 s lit, in the 16-post array, 20 % of
    the interior rays did, and the neighbours tried in face order cost 4.6 failed exit tests per
    such ray, in this order 2.0 (benchmarks/results/cpu-2026-12-15-session14.txt). Each exit test
    costs what a hex step does, and on a GPU the few rays that probe hold up their warps."""
    first = ray.kx
    second = ray.ky
    if wp.abs(ray.shear[1]) < wp.abs(ray.shear[0]):
        first = ray.ky
        second = ray.kx
    axis = ray.kz
    if k < 2:
        axis = first
    elif k < 4:
        axis = second
    return 2 * axis + (k & 1)


@wp.func
def round_off_band(p: wp.vec3, normal: wp.vec3, w: wp.vec3, offset: float) -> float:
    """Length (um) along the unit w over which a ray through p stays within float32 round-off of
    a face with this normal: 4 ulps of p's largest coordinate over the sine of the angle between
    ray and face (1 deg to a face 200 um from the origin: 5e-3 um), between offset and 1e4
    offsets (a voxel; the ray is then within round-off of the face's plane all along it, where
    which side it runs on is a tie)."""
    scale = wp.max(wp.abs(p[0]), wp.max(wp.abs(p[1]), wp.abs(p[2]))) + 1.0
    sine = wp.abs(wp.dot(normal, w)) / wp.max(wp.length(normal), 1.0e-30)
    band = 4.0 * 1.1920929e-07 * scale / wp.max(sine, 1.0e-12)
    return wp.clamp(band, offset, 1.0e4 * offset)


@wp.func
def box_exit(p: wp.vec3, w: wp.vec3, lower: wp.vec3, upper: wp.vec3) -> float:
    """Distance (um) along the unit w from p, inside the box [lower, upper], to where it leaves the box."""
    t = float(1.0e30)
    for k in range(3):
        if w[k] > 0.0:
            t = wp.min(t, (upper[k] - p[k]) / w[k])
        elif w[k] < 0.0:
            t = wp.min(t, (lower[k] - p[k]) / w[k])
    return wp.max(t, 0.0)


@wp.kernel(enable_backward=False)
def structure_bounds(
    points: wp.array(dtype=wp.vec3),
    node_structure: wp.array(dtype=wp.int32),
    chunk: int,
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
    lower: wp.array(dtype=wp.vec3),
    upper: wp.array(dtype=wp.vec3),
    pad: float,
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


@wp.func
def face_crossing_weights(p0: wp.vec3, p1: wp.vec3, p2: wp.vec3, p3: wp.vec3, x: wp.vec3) -> wp.vec4:
    """Interpolation weights of point x (on the face) over the face's 4 corners: barycentric on
    the face triangle (0, 1, 2) or (0, 2, 3) that holds it (the triangulation the march uses)."""
    n = wp.cross(p1 - p0, p2 - p0) + wp.cross(p2 - p0, p3 - p0)
    nn = wp.dot(n, n)
    if nn <= 0.0:
        return wp.vec4(0.25, 0.25, 0.25, 0.25)
    # Barycentrics from signed sub-areas projected on the face normal.
    a = wp.dot(wp.cross(p1 - x, p2 - x), n)
    b = wp.dot(wp.cross(p2 - x, p0 - x), n)
    c = wp.dot(wp.cross(p0 - x, p1 - x), n)
    if wp.min(a, wp.min(b, c)) >= -1.0e-6 * nn:
        total = a + b + c
        return wp.vec4(a / total, b / total, c / total, 0.0)
    a = wp.dot(wp.cross(p2 - x, p3 - x), n)
    b = wp.dot(wp.cross(p3 - x, p0 - x), n)
    c = wp.dot(wp.cross(p0 - x, p2 - x), n)
    total = a + b + c
    return wp.vec4(a / total, 0.0, b / total, c / total)


@wp.func
def on_lit_boundary_face(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    face_neighbors: wp.array2d(dtype=wp.int32),
    node_element_offsets: wp.array(dtype=wp.int32),
    node_elements: wp.array(dtype=wp.int32),
    node_element_corner: wp.array(dtype=wp.int32),
    i: int,
    toward_light: wp.vec3,
) -> int:
    """1 if node i is a corner of a boundary face whose outward normal points towards the light
    (a face rays can leave through), else 0."""
    for k in range(node_element_offsets[i], node_element_offsets[i + 1]):
        e = node_elements[k]
        c = node_element_corner[k]
        for f in range(6):
            if face_neighbors[e, f] < 0:
                if FACE_NODES[f, 0] == c or FACE_NODES[f, 1] == c or FACE_NODES[f, 2] == c or FACE_NODES[f, 3] == c:
                    p0 = points[hexes[e, FACE_NODES[f, 0]]]
                    p1 = points[hexes[e, FACE_NODES[f, 1]]]
                    p2 = points[hexes[e, FACE_NODES[f, 2]]]
                    p3 = points[hexes[e, FACE_NODES[f, 3]]]
                    if wp.dot(wp.cross(p2 - p0, p3 - p1), toward_light) > 0.0:
                        return 1
    return 0


@wp.kernel(enable_backward=False)
def surface_stage_marches(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    face_neighbors: wp.array2d(dtype=wp.int32),
    node_element_offsets: wp.array(dtype=wp.int32),
    node_elements: wp.array(dtype=wp.int32),
    node_element_corner: wp.array(dtype=wp.int32),
    nodes: wp.array(dtype=wp.int32),
    toward_light: wp.vec3,
    self_shadowing: int,
    marched: wp.array(dtype=wp.int32),
):
    """marched[k] = 1 if the surface march's first stage (march_optical_depth, SURFACE_RAYS)
    marches node nodes[k] at this shape: its ray starts in air, or without self-shadowing the
    node is a corner of a face rays leave through."""
    k = wp.tid()
    i = nodes[k]
    e = first_element(points, hexes, node_element_offsets, node_elements, node_element_corner, i, toward_light)
    m = wp.where(e < 0, 1, 0)
    if m == 0 and self_shadowing == 0:
        m = on_lit_boundary_face(
            points, hexes, face_neighbors, node_element_offsets, node_elements, node_element_corner, i, toward_light
        )
    marched[k] = m


@wp.kernel(enable_backward=False)
def partition_marched(
    nodes: wp.array(dtype=wp.int32),
    marched: wp.array(dtype=wp.int32),
    before: wp.array(dtype=wp.int32),
    first: int,
    order: wp.array(dtype=wp.int32),
):
    """order[first : first + n] = the n nodes, those with marched[k] = 1 first, each part in the
    order of nodes (a stable partition); before: the exclusive prefix sum of marched."""
    k = wp.tid()
    n = nodes.shape[0]
    count = before[n - 1] + marched[n - 1]
    if marched[k] != 0:
        order[first + before[k]] = nodes[k]
    else:
        order[first + count + k - before[k]] = nodes[k]


@wp.func
def surface_transmission(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    outside_depth: wp.array(dtype=wp.float64),
    outside_ready: wp.array(dtype=wp.int32),
    e: int,
    f: int,
    x: wp.vec3,
) -> wp.float64:
    """Transmission exp(-tau) of the light arriving from outside at x on boundary face f of hex e,
    interpolated from the face's corners (the surface stage's outside_depth), or -1 if the stage
    did not give a corner that light: the ray then goes on exactly.

    Transmission rather than depth is interpolated: across a shadow edge a face then takes the
    mean of its lit and shadowed corners' light. With self-shadowing on, a concave corner of a
    voxel staircase has no outside light (its ray runs into the next step, which then counts), and
    rays leaving next to it go on exactly: leaving such corners out instead, and interpolating the
    others, gave the flanks of posts behind a post up to 9 % too much light under diagonal light."""
    c = wp.vec4i(
        hexes[e, FACE_NODES[f, 0]], hexes[e, FACE_NODES[f, 1]], hexes[e, FACE_NODES[f, 2]], hexes[e, FACE_NODES[f, 3]]
    )
    for k in range(4):
        if outside_ready[c[k]] == NOT_MARCHED:
            return wp.float64(-1.0)
    a = face_crossing_weights(points[c[0]], points[c[1]], points[c[2]], points[c[3]], x)
    transmission = ZERO
    for k in range(4):
        transmission += wp.float64(a[k]) * wp.exp(-outside_depth[c[k]])
    return wp.max(transmission, ZERO)


def _march_kernel(stage: int, name: str):
    """march_optical_depth specialized to one stage at compile time: each stage keeps the
    registers of its own code (sm_90, benchmarks/gpu_registers.py: 128 each since session 11, two
    256-thread blocks per SM; at 129 and above only one fits; in session 9 the exact march took
    107 against 128 for one kernel branching on the stage at run time)."""

    @wp.kernel(enable_backward=False, name=name)
    def march_optical_depth(
        points: wp.array(dtype=wp.vec3),
        hexes: wp.array2d(dtype=wp.int32),
        face_neighbors: wp.array2d(dtype=wp.int32),
        node_element_offsets: wp.array(dtype=wp.int32),
        node_elements: wp.array(dtype=wp.int32),
        node_element_corner: wp.array(dtype=wp.int32),
        attenuation: wp.array(dtype=wp.float64),
        bvh: wp.uint64,
        use_bvh: int,
        triangle_element: wp.array(dtype=wp.int32),
        triangle_structure: wp.array(dtype=wp.int32),
        node_structure: wp.array(dtype=wp.int32),
        inter_shadowing: int,
        self_shadowing: int,
        structure_lower: wp.array(dtype=wp.vec3),
        structure_upper: wp.array(dtype=wp.vec3),
        structure_isolated: wp.array(dtype=wp.int32),
        toward_light: wp.vec3,
        ray: RaySpace,
        max_optical_depth: wp.float64,
        offset: float,
        nodes: wp.array(dtype=wp.int32),
        first_node: int,
        optical_depth: wp.array(dtype=wp.float64),
        path_steps: wp.array(dtype=wp.int32),
        bvh_queries: wp.array(dtype=wp.int32),
        outside_ready: wp.array(dtype=wp.int32),
        outside_depth: wp.array(dtype=wp.float64),
    ):
        """Optical depth (dimensionless) from every node to the light along `toward_light` (unit).

        The geometry runs in float32 (the same deformed points the BVH holds; ray-march throughput
        doubles over float64 and path lengths keep ~1e-6 relative accuracy); the depth sums in
        float64. offset (um) moves the start of a BVH query off the surface just left. A BVH hit on
        another structure is followed only with inter_shadowing, a hit on the ray's own structure
        only with self_shadowing; a hit that is not followed is passed through (the query restarts
        beyond it). path_steps counts the hexes and bvh_queries the BVH ray casts (hits and the
        final miss) of each ray: what the march costs. Thread k marches node first_node + k (the CPU
        splits the nodes between threads).

        Without self-shadowing, a ray leaving an isolated structure (structure_isolated, from
        isolated_structures with pad = 2 offset) first jumps to where it leaves the structure's bounds
        grown by offset: its own faces, all it could meet there, would only be passed through, one BVH
        query each (a bent voxel post's staircase surface made some rays take hundreds). The query
        then starts within 2 offsets of the bounds, where no other structure's face can be.

        The stages (one kernel each, the others' code compiled out): EXACT_RAYS marches every ray
        to the end. The surface march runs two launches. SURFACE_RAYS, over the boundary nodes,
        marches to the end the rays that start in air (nodes of the faces towards the light) and,
        without self-shadowing, the light from outside at the concave corners of those faces (as if
        their rays started in air); outside_ready and outside_depth record what it gave.
        INTERIOR_RAYS then marches every other ray through its own material only: where it leaves
        into air, it takes the light arriving from outside there, interpolated from the exit face's
        corners (surface_transmission), instead of following the ray upstream; a ray leaving
        through a face with a corner without that light goes on exactly. nodes: the nodes
        SURFACE_RAYS marches, thread k taking nodes[first_node + k] (the other stages take node
        first_node + k).
        """
        i = first_node + wp.tid()
        if wp.static(stage == SURFACE_RAYS):
            i = nodes[i]
        if wp.static(stage == INTERIOR_RAYS):
            if outside_ready[i] == OWN_RAY_MARCHED:
                return
        w = toward_light
        p = points[i]
        element = first_element(points, hexes, node_element_offsets, node_elements, node_element_corner, i, w)
        mark = int(OWN_RAY_MARCHED)
        if wp.static(stage == SURFACE_RAYS):
            if element >= 0:
                # A ray into material at the corner of a face rays leave through (a concave corner
                # of a staircase): without self-shadowing its own faces are passed through, so the
                # light arriving there from outside is the ray's from the node as if in air.
                if (
                    self_shadowing == 0
                    and on_lit_boundary_face(
                        points,
                        hexes,
                        face_neighbors,
                        node_element_offsets,
                        node_elements,
                        node_element_corner,
                        i,
                        toward_light,
                    )
                    == 1
                ):
                    element = -1
                    mark = OUTSIDE_MARCHED
                else:
                    outside_ready[i] = NOT_MARCHED
                    return
        depth = wp.float64(0.0)
        steps = int(0)
        queries = int(0)
        stalls = int(0)
        skip = STALL_SKIP * offset
        previous = int(-1)
        exit_face = int(-1)
        left_own_box = int(0)
        # A hex whose exit test found no exit (home): its face neighbours are tried in turn (probe).
        home = int(-1)
        home_previous = int(-1)
        probe = int(0)
        while steps + queries < MAX_MARCH_STEPS and depth < max_optical_depth:
            # Through material, hex by hex, until the ray leaves it. Marching in an inner loop keeps
            # the rays of a GPU warp together: they cast into the BVH at the same time afterwards,
            # instead of each ray's cast costing the whole warp at an iteration of its own.
            while element >= 0 and steps + queries < MAX_MARCH_STEPS and depth < max_optical_depth:
                if stalls >= MAX_STALLS:
                    depth += attenuation[element] * wp.float64(skip)
                    p = p + skip * w
                    stalls = 0
                hit = element_exit(points, hexes, face_neighbors, element, p, ray, previous)
                t = hit[0]
                if t < 0.0:
                    # No exit: the ray left the hex through a face it runs along (on a deformed
                    # mesh a face warped across the ray within float32), so it is in a neighbour
                    # there: try them, those across faces along the ray first (probe_face), each
                    # through this same exit test (one copy of it keeps the
                    # kernel's registers). Sent on as if in air, the ray would skip the rest of its
                    # material (5 % of the interior nodes of a 16-post array after one lit second,
                    # up to 0.54 I0 too much light).
                    if home < 0:
                        home = element
                        home_previous = previous
                        probe = int(0)
                    element = int(-1)
                    while probe < 6 and element < 0:
                        candidate = face_neighbors[home, probe_face(ray, probe)]
                        probe += 1
                        if candidate >= 0 and candidate != home_previous:
                            element = candidate
                    if element >= 0:
                        previous = home
                    else:
                        home = int(-1)
                        previous = int(-1)  # degenerate crossing: continue from here as if outside
                        stalls += 1
                else:
                    home = int(-1)
                    depth += attenuation[element] * wp.float64(t)
                    p = p + t * w
                    steps += 1
                    stalls = wp.where(t < offset, stalls + 1, 0)
                    previous = element
                    exit_face = int(hit[1])
                    element = face_neighbors[element, exit_face]
            if element >= 0 or depth >= max_optical_depth or steps + queries >= MAX_MARCH_STEPS:
                break
            if wp.static(stage == INTERIOR_RAYS):
                if previous >= 0:
                    surface = surface_transmission(points, hexes, outside_depth, outside_ready, previous, exit_face, p)
                    if surface >= ZERO:
                        depth += wp.where(surface > ZERO, -wp.log(surface), max_optical_depth)
                        break
            if use_bvh == 0:
                break
            # In air: where does the ray strike material again?
            if stalls >= MAX_STALLS:
                p = p + skip * w
                stalls = 0
            if self_shadowing == 0 and left_own_box == 0:
                left_own_box = 1
                s = node_structure[i]
                if structure_isolated[s] != 0:
                    grow = wp.vec3(offset)
                    p = p + box_exit(p, w, structure_lower[s] - grow, structure_upper[s] + grow) * w
            start = p + offset * w
            q = wp.mesh_query_ray(bvh, start, w, 1.0e7)
            queries += 1
            if not q.result:
                break
            p = start + q.t * w
            stalls = wp.where(q.t < offset, stalls + 1, 0)
            previous = -1
            same = triangle_structure[q.face] == node_structure[i]
            # Only a face the ray crosses inwards is an entry (q.sign > 0: its outward normal faces
            # against the ray). A back face is a face the ray has just left, met again because the
            # exit test and the BVH's own test put the crossing a round-off apart. Entered, the hex
            # let the ray out again at once, and the next cast met the face again, each cycle
            # ~1e-3 um further: a horizontal lamp's ray along a row of posts (100 posts, after a
            # lit step) took 131 casts, 123 of them such (on an H100 +3 ms per light). The ray is
            # passed through, and on beyond that face's round-off band.
            if q.sign <= 0.0:
                p = p + round_off_band(p, q.normal, w, offset) * w
            elif (same and self_shadowing != 0) or ((not same) and inter_shadowing != 0):
                element = triangle_element[q.face]
        if wp.static(stage == SURFACE_RAYS):
            outside_depth[i] = depth
            outside_ready[i] = mark
        optical_depth[i] = depth
        path_steps[i] = steps
        bvh_queries[i] = queries

    return march_optical_depth


march_optical_depth = _march_kernel(EXACT_RAYS, "march_optical_depth")
march_surface_rays = _march_kernel(SURFACE_RAYS, "march_surface_rays")
march_interior_rays = _march_kernel(INTERIOR_RAYS, "march_interior_rays")


@wp.kernel(enable_backward=False)
def upstream_system(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    face_neighbors: wp.array2d(dtype=wp.int32),
    node_element_offsets: wp.array(dtype=wp.int32),
    node_elements: wp.array(dtype=wp.int32),
    node_element_corner: wp.array(dtype=wp.int32),
    attenuation: wp.array(dtype=wp.float64),
    bvh: wp.uint64,
    use_bvh: int,
    triangles: wp.array(dtype=wp.int32),
    triangle_structure: wp.array(dtype=wp.int32),
    node_structure: wp.array(dtype=wp.int32),
    inter_shadowing: int,
    self_shadowing: int,
    toward_light: wp.vec3,
    ray: RaySpace,
    offset: float,
    upstream: wp.array2d(dtype=wp.int32),
    coefficient: wp.array2d(dtype=wp.float64),
    source: wp.array(dtype=wp.float64),
):
    """One row of the upstream recursion of SPEC "Light transport" per node i (transmission
    T = I / I0): T_i = source_i + sum_k coefficient[i, k] T[upstream[i, k]].

    Inside material the ray towards the light leaves the first hex through a face at path length
    l; the crossing interpolates the face's corners (weights a_j): coefficient = exp(-lambda_e l) a_j.
    A node whose ray starts in air takes the light leaving the boundary triangle the BVH finds
    upstream (barycentric weights; air does not attenuate), or the source (T = 1) if none.
    """
    i = wp.tid()
    w = toward_light
    p = points[i]
    for k in range(4):
        upstream[i, k] = -1
        coefficient[i, k] = wp.float64(0.0)
    source[i] = wp.float64(0.0)
    element = first_element(points, hexes, node_element_offsets, node_elements, node_element_corner, i, w)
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
        if use_bvh == 0:
            break
        q = wp.mesh_query_ray(bvh, start, w, 1.0e7)
        if not q.result:
            break
        same = triangle_structure[q.face] == node_structure[i]
        t0 = triangles[3 * q.face + 0]
        t1 = triangles[3 * q.face + 1]
        t2 = triangles[3 * q.face + 2]
        # A ray leaving along the node's own face (grazing light) re-meets that face within
        # round-off: no light is shaded there, and linking to it would close a loop of weight 1.
        grazing = same and (q.t <= 10.0 * offset or t0 == i or t1 == i or t2 == i)
        # A back face (q.sign <= 0) is no entry: met only within round-off of a face the ray left
        # (see march_optical_depth).
        if q.sign > 0.0 and not grazing and ((same and self_shadowing != 0) or ((not same) and inter_shadowing != 0)):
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
    upstream: wp.array2d(dtype=wp.int32),
    coefficient: wp.array2d(dtype=wp.float64),
    source: wp.array(dtype=wp.float64),
    previous: wp.array(dtype=wp.float64),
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
    transmission: wp.array(dtype=wp.float64), max_optical_depth: wp.float64, optical_depth: wp.array(dtype=wp.float64)
):
    """tau = -ln T, capped at max_optical_depth (the march's cutoff)."""
    i = wp.tid()
    t = transmission[i]
    if t <= wp.exp(-max_optical_depth):
        optical_depth[i] = max_optical_depth
    else:
        optical_depth[i] = -wp.log(t)


@wp.kernel(enable_backward=False)
def accumulate_intensity(
    optical_depth: wp.array(dtype=wp.float64), incident: wp.float64, intensity: wp.array(dtype=wp.float64)
):
    """intensity += I0 exp(-tau) (mW/cm^2)."""
    i = wp.tid()
    intensity[i] = intensity[i] + incident * wp.exp(-optical_depth[i])


@wp.kernel(enable_backward=False)
def boundary_points_f32(pos: wp.array(dtype=wp.vec3d), points: wp.array(dtype=wp.vec3)):
    """float32 copy of the deformed positions for the ray march and the BVH (Warp meshes are float32)."""
    i = wp.tid()
    p = pos[i]
    points[i] = wp.vec3(wp.float32(p[0]), wp.float32(p[1]), wp.float32(p[2]))
