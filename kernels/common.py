"""Shared types, the trilinear hexahedron (hex8) reference element and the mesh tables as the
kernels see them (HexTopology, BoundarySurface: built once by lcewarp/model.py).

Node order of a hex (local index a -> corner of the unit cube, (x, y, z) bits)::

    0:(0,0,0) 1:(1,0,0) 2:(1,1,0) 3:(0,1,0) 4:(0,0,1) 5:(1,0,1) 6:(1,1,1) 7:(0,1,1)

The 2x2x2 Gauss points use the same order, at xi = +-1/sqrt(3) with unit weights (the
reference cube [-1, 1]^3 has volume 8; weights are 1 each).
"""

import warp as wp

# Mechanics runs in float64: equilibrium to a relative force residual of 1e-6 and an energy line
# search need more than float32's 7 digits once the residuals cancel.
float64 = wp.float64
vec3d = wp.vec3d
mat33d = wp.mat33d
vec8d = wp.types.vector(8, wp.float64)
mat83d = wp.types.matrix((8, 3), wp.float64)

# Storage types of the stiffness blocks (SolverOptions.stiffness_precision).
BLOCK_TYPES = (wp.mat33d, wp.mat33f)


def overload_block_types(kernel, *names: str):
    """Instantiate a kernel generic in its stiffness-block arrays `names` for every BLOCK_TYPES at
    import. The module is then complete before its first launch: its content hash, the kernel
    cache's key, does not depend on which precision ran first, each precision does not recompile
    the module, and it can be compiled ahead of time (benchmarks/prebuild_cuda.py)."""
    for block in BLOCK_TYPES:
        wp.overload(kernel, {name: wp.array(dtype=block) for name in names})
    return kernel


ZERO = wp.constant(wp.float64(0.0))
ONE = wp.constant(wp.float64(1.0))
TWO = wp.constant(wp.float64(2.0))
HALF = wp.constant(wp.float64(0.5))
EIGHTH = wp.constant(wp.float64(0.125))
INV_SQRT3 = wp.constant(wp.float64(0.5773502691896257645))
TWO_THIRDS = wp.constant(wp.float64(2.0 / 3.0))
TEN_NINTHS = wp.constant(wp.float64(10.0 / 9.0))
INF = wp.constant(wp.float64(float("inf")))


@wp.func
def hex_corner_sign(a: int) -> wp.vec3d:
    """Signs (-1 or +1 per axis) of local corner a of the reference cube [-1, 1]^3."""
    sx = ((a + 1) >> 1) & 1
    sy = (a >> 1) & 1
    sz = (a >> 2) & 1
    return wp.vec3d(wp.float64(2 * sx - 1), wp.float64(2 * sy - 1), wp.float64(2 * sz - 1))


@wp.func
def gauss_point(g: int) -> wp.vec3d:
    """Reference coordinates of 2x2x2 Gauss point g (weight 1)."""
    return hex_corner_sign(g) * INV_SQRT3


@wp.func
def shape_value(a: int, xi: wp.vec3d) -> wp.float64:
    """Trilinear shape function N_a at reference point xi (dimensionless)."""
    s = hex_corner_sign(a)
    return EIGHTH * (ONE + s[0] * xi[0]) * (ONE + s[1] * xi[1]) * (ONE + s[2] * xi[2])


@wp.func
def shape_grad_ref(a: int, xi: wp.vec3d) -> wp.vec3d:
    """dN_a/dxi at reference point xi."""
    s = hex_corner_sign(a)
    fx = ONE + s[0] * xi[0]
    fy = ONE + s[1] * xi[1]
    fz = ONE + s[2] * xi[2]
    return EIGHTH * wp.vec3d(s[0] * fy * fz, s[1] * fx * fz, s[2] * fx * fy)


@wp.func
def cofactor(F: wp.mat33d) -> wp.mat33d:
    """cof(F) = dJ/dF = J F^-T, built from column cross products (no division, valid at J = 0)."""
    f0 = wp.vec3d(F[0, 0], F[1, 0], F[2, 0])
    f1 = wp.vec3d(F[0, 1], F[1, 1], F[2, 1])
    f2 = wp.vec3d(F[0, 2], F[1, 2], F[2, 2])
    c0 = wp.cross(f1, f2)
    c1 = wp.cross(f2, f0)
    c2 = wp.cross(f0, f1)
    return wp.mat33d(c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2])


@wp.struct
class HexTopology:
    """The hex mesh's connectivity (Model.topology): what a ray needs to go from a node into a hex
    and from hex to hex. Int32 index arrays, built once per model (lcewarp/topology.py)."""

    hexes: wp.array2d(dtype=wp.int32)  # (E, 8) node indices, in the corner order above
    face_neighbors: wp.array2d(dtype=wp.int32)  # (E, 6) the hex across each face (voxel.HEX_FACES order), -1 outside
    node_element_offsets: wp.array(dtype=wp.int32)  # (N + 1,) CSR of the hexes around each node ...
    node_elements: wp.array(dtype=wp.int32)  # ... the hexes ...
    node_element_corner: wp.array(dtype=wp.int32)  # ... and the node's local corner in each


@wp.struct
class BoundarySurface:
    """The boundary faces of every structure, split along their 0-2 diagonal into the triangles the
    BVH holds (Model.surface), and which structure each triangle and each node belongs to."""

    triangles: wp.array(dtype=wp.int32)  # (3 T,) node indices of the triangles, outward
    triangle_element: wp.array(dtype=wp.int32)  # (T,) the hex behind each triangle
    triangle_structure: wp.array(dtype=wp.int32)  # (T,) its structure
    node_structure: wp.array(dtype=wp.int32)  # (N,) the structure of each node
