"""A ray through the hex mesh: the hex a ray from a node goes into, where it leaves a hex (in ray
space, watertight), and what the kernels know of a light and of the transport's settings
(RaySpace, Transport). Used by the march (march.py) and the upstream recursion (recursion.py).
"""

import warp as wp

from ..common import HexTopology

# Local node lists of the six hex faces (outward), as in lcewarp/geometry/voxel.py.
FACE_NODES = wp.constant(
    wp.types.matrix(shape=(6, 4), dtype=wp.int32)(
        0, 4, 7, 3, 1, 2, 6, 5, 0, 1, 5, 4, 3, 7, 6, 2, 0, 3, 2, 1, 4, 5, 6, 7
    )
)

mat83f = wp.types.matrix(shape=(8, 3), dtype=wp.float32)


@wp.struct
class RaySpace:
    """A light's ray direction and its shear to ray space (Woop, Benthin and Wald, JCGT 2013): the
    direction's largest axis kz becomes the ray axis, kx and ky the image plane (swapped where
    d[kz] < 0, which keeps the handedness); shear = (d[kx]/d[kz], d[ky]/d[kz], 1/d[kz]).
    Built once per light on the host (ray_space in lcewarp/light.py)."""

    direction: wp.vec3  # d, the unit vector from a node towards the light (toward_light)
    kx: int
    ky: int
    kz: int
    shear: wp.vec3


@wp.struct
class Transport:
    """How a ray goes on where it leaves material (LightTransport's settings, lcewarp/light.py
    march_inputs): a BVH query over the boundary triangles (BoundarySurface) finds where it strikes
    material again, a hit on another structure is followed with inter_shadowing, one on its own
    structure with self_shadowing. A query starts offset (um) beyond the surface just left; the
    march stops at max_optical_depth. Without self-shadowing a ray leaving an isolated structure
    (structure_isolated[s] = 1, fields.isolated_structures) first jumps to where it leaves the
    structure's bounds (structure_lower, structure_upper, um; fields.structure_bounds)."""

    bvh: wp.uint64  # Warp mesh id of the BVH (0: none)
    use_bvh: int  # 0: a ray ends where it leaves its structure
    inter_shadowing: int
    self_shadowing: int
    offset: float
    max_optical_depth: wp.float64
    structure_lower: wp.array(dtype=wp.vec3)
    structure_upper: wp.array(dtype=wp.vec3)
    structure_isolated: wp.array(dtype=wp.int32)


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
def first_element(topology: HexTopology, points: wp.array(dtype=wp.vec3), i: int, direction: wp.vec3) -> int:
    """The hex of node i that a ray from the node along `direction` goes into, or -1 (it starts in air)."""
    for k in range(topology.node_element_offsets[i], topology.node_element_offsets[i + 1]):
        e = topology.node_elements[k]
        if enters_element(points, topology.hexes, e, topology.node_element_corner[k], direction) == 1:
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
    such ray, in this order 2.0 (benchmarks/results, the CPU run of 2026-12-15). Each exit test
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
def on_lit_boundary_face(topology: HexTopology, points: wp.array(dtype=wp.vec3), i: int, toward_light: wp.vec3) -> int:
    """1 if node i is a corner of a boundary face whose outward normal points towards the light
    (a face rays can leave through), else 0."""
    hexes = topology.hexes
    for k in range(topology.node_element_offsets[i], topology.node_element_offsets[i + 1]):
        e = topology.node_elements[k]
        c = topology.node_element_corner[k]
        for f in range(6):
            if topology.face_neighbors[e, f] < 0:
                if FACE_NODES[f, 0] == c or FACE_NODES[f, 1] == c or FACE_NODES[f, 2] == c or FACE_NODES[f, 3] == c:
                    p0 = points[hexes[e, FACE_NODES[f, 0]]]
                    p1 = points[hexes[e, FACE_NODES[f, 1]]]
                    p2 = points[hexes[e, FACE_NODES[f, 2]]]
                    p3 = points[hexes[e, FACE_NODES[f, 3]]]
                    if wp.dot(wp.cross(p2 - p0, p3 - p1), toward_light) > 0.0:
                        return 1
    return 0
