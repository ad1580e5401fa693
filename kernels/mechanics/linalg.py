"""Block-sparse linear algebra for the Newton steps: 3x3-block matrix stored slot-major (block s
of row i at s * N + i, lcewarp/topology.py block_sparsity), masks for
constrained degrees of freedom, the block-Jacobi preconditioner and the device-side updates of
a preconditioned conjugate-gradient (PCG) solve whose scalars never leave the device (so the loop
can run under ``wp.capture_while`` in a CUDA graph). Launched by lcewarp/mechanics.py
(EquilibriumSolver) and, for the operators of the coarse levels, lcewarp/multigrid.py.

``fixed`` (N,) vec3d holds 1 on constrained components and 0 on free ones; all vectors of the
solve live in the free subspace (constrained components are zero).

The kernels serve every multigrid level, each with its own operator and constraint mask, so
their parameters come in ``# In:`` / ``# Out:`` groups rather than as one Model's arrays.
Kernels of independent rows take ``first`` as their last input: thread k handles row first + k,
so that the CPU can split the rows between threads (lcewarp.device.launch_rows).
"""

from typing import Any

import warp as wp

from ..common import ONE, ZERO, overload_block_types

# CUDA kernels of small meshes run a block row on ROW_LANES threads (one warp, launched with
# block_dim = ROW_LANES and a (rows, ROW_LANES) grid; lcewarp.device.launch_rows picks them): one
# post's 6,171 rows fill too few threads for a thread per row, and each thread's chain of 27
# dependent block loads then sets the kernel's time. The lanes split a row's blocks (a voxel
# mesh's row has at most 27) and sum them with a tile reduction. Each "_lanes" twin takes the same
# inputs as its thread-per-row kernel, and both come from one definition (row_kernels); CPU
# launches never use the twins (a CPU block has one thread).
ROW_LANES = wp.constant(32)


def row_kernels(build):
    """(thread-per-row kernel, its "_lanes" twin) from ``build(lanes)``, which defines the kernel for
    one layout: with ``lanes`` a row's work is split between the ROW_LANES threads of a block
    (``row_lane`` unpacks the thread index, ``lane_stride`` steps a row's loop), without it one
    thread does it all (lane 0, stride 1: the same operations in the same order)."""
    return build(False), build(True)


def row_kernel_name(name: str, lanes: bool) -> str:
    return name + "_lanes" if lanes else name


def lane_stride(lanes: bool) -> int:
    """Step of a row's loop over its slots in one layout (the lanes start at their own index)."""
    return ROW_LANES if lanes else 1


@wp.func
def lanes_total(s: wp.vec3d) -> wp.vec3d:
    """The sum of s over the ROW_LANES threads of the block, on every lane (all lanes must call it)."""
    return wp.tile_sum(wp.tile(s, preserve_type=True))[0]


@wp.func
def free_part(v: wp.vec3d, fixed: wp.vec3d) -> wp.vec3d:
    return wp.cw_mul(wp.vec3d(ONE, ONE, ONE) - fixed, v)


@wp.kernel(enable_backward=False)
def project_free(
    # In:
    fixed: wp.array(dtype=wp.vec3d),
    # Out:
    v: wp.array(dtype=wp.vec3d),
):
    """v = P v, P the projection on free components (in place)."""
    i = wp.tid()
    v[i] = free_part(v[i], fixed[i])


@wp.func
def row_product(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    x: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    i: int,
    lane: int,
    stride: int,
) -> wp.vec3d:
    """Lane `lane`'s share of block row i of (A + shift[0] I) x, summed in float64 (values mat33d or
    mat33f): the slots lane, lane + stride, ... and, on lane 0, the shift term. With lane 0 and
    stride 1, the whole row."""
    n = row_length.shape[0]
    s = wp.vec3d()
    if lane == 0:
        s = shift[0] * x[i]
    for slot in range(lane, row_length[i], stride):
        k = slot * n + i
        s += wp.mat33d(values[k]) @ x[columns[k]]
    return s


def _bsr_mv_free(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("bsr_mv_free", lanes))
    def bsr_mv_free(
        # In:
        row_length: wp.array(dtype=wp.int32),
        columns: wp.array(dtype=wp.int32),
        values: wp.array(dtype=Any),
        x: wp.array(dtype=wp.vec3d),
        fixed: wp.array(dtype=wp.vec3d),
        shift: wp.array(dtype=wp.float64),
        first: int,
        # Out:
        y: wp.array(dtype=wp.vec3d),
    ):
        """y = P (A + shift[0] I) x, P the projection on free components (a block row per thread,
        or per ROW_LANES threads); values mat33d or mat33f (float32 storage), the products summed
        in float64."""
        if wp.static(lanes):
            k, lane = wp.tid()
        else:
            k = wp.tid()
            lane = 0
        i = first + k
        s = row_product(row_length, columns, values, x, shift, i, lane, wp.static(lane_stride(lanes)))
        if wp.static(lanes):
            s = lanes_total(s)
        if lane == 0:
            y[i] = free_part(s, fixed[i])

    return overload_block_types(bsr_mv_free, "values")


bsr_mv_free, bsr_mv_free_lanes = row_kernels(_bsr_mv_free)


@wp.kernel(enable_backward=False)
def block_jacobi_inverse(
    # In:
    values: wp.array(dtype=Any),
    diag_index: wp.array(dtype=wp.int32),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    # Out:
    inverse: wp.array(dtype=wp.mat33d),
):
    """Inverse of the free part of each diagonal block (identity on constrained components).

    If the block is not positive definite (the Hessian can be indefinite under strong
    activation) fall back to 1/|D_ii| so the preconditioner stays SPD and PCG stays valid.
    """
    i = wp.tid()
    D = wp.mat33d(values[diag_index[i]]) + shift[0] * wp.identity(n=3, dtype=wp.float64)
    m = fixed[i]
    Pm = wp.mat33d(ONE - m[0], ZERO, ZERO, ZERO, ONE - m[1], ZERO, ZERO, ZERO, ONE - m[2])
    Mm = wp.mat33d(m[0], ZERO, ZERO, ZERO, m[1], ZERO, ZERO, ZERO, m[2])
    Dp = Pm @ D @ Pm + Mm
    d0 = Dp[0, 0]
    d1 = d0 * Dp[1, 1] - Dp[0, 1] * Dp[1, 0]
    d2 = wp.determinant(Dp)
    if d0 > ZERO and d1 > ZERO and d2 > ZERO:
        inverse[i] = Pm @ wp.inverse(Dp) @ Pm
    else:
        inv = wp.mat33d()
        for k in range(3):
            dk = wp.abs(D[k, k])
            if dk > ZERO:
                inv[k, k] = (ONE - m[k]) / dk
        inverse[i] = inv


overload_block_types(block_jacobi_inverse, "values")


@wp.kernel(enable_backward=False)
def apply_block_diagonal(
    # In:
    inverse: wp.array(dtype=wp.mat33d),
    r: wp.array(dtype=wp.vec3d),
    # Out:
    z: wp.array(dtype=wp.vec3d),
):
    """z = D^-1 r with the block-Jacobi inverse."""
    i = wp.tid()
    z[i] = inverse[i] @ r[i]


@wp.kernel(enable_backward=False)
def pcg_set_tolerance(
    # In:
    rz: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
    rel_tol: wp.array(dtype=wp.float64),
    max_iter: int,
    # Out:
    tol2: wp.array(dtype=wp.float64),
    counters: wp.array(dtype=wp.int32),
    pq: wp.array(dtype=wp.float64),
    rz_new: wp.array(dtype=wp.float64),
):
    """tol2 = (rel_tol[0] |r0|)^2 (a device scalar, so a captured graph can be replayed with new
    tolerances); counters = [continue, iterations, negative curvature, max_iter]. Zeroes the sums
    the first iteration accumulates into (pq, rz_new, rr)."""
    tol2[0] = rel_tol[0] * rel_tol[0] * rr[0]
    pq[0] = ZERO
    rz_new[0] = ZERO
    counters[1] = 0
    counters[2] = 0
    counters[3] = max_iter
    if rr[0] > tol2[0] and max_iter > 0:
        counters[0] = 1
    else:
        counters[0] = 0
    rr[0] = ZERO


@wp.kernel(enable_backward=False)
def pcg_update_p(
    # In:
    rz: wp.array(dtype=wp.float64),
    rz_new: wp.array(dtype=wp.float64),
    pq: wp.array(dtype=wp.float64),
    z: wp.array(dtype=wp.vec3d),
    first: int,
    # Out:
    p: wp.array(dtype=wp.vec3d),
):
    """p = z + (rz_new / rz) p."""
    i = first + wp.tid()
    if pq[0] <= ZERO:
        return
    p[i] = z[i] + (rz_new[0] / rz[0]) * p[i]


@wp.kernel(enable_backward=False)
def pcg_advance(
    # In:
    rz: wp.array(dtype=wp.float64),
    rz_new: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
    pq: wp.array(dtype=wp.float64),
    tol2: wp.array(dtype=wp.float64),
    # Out:
    counters: wp.array(dtype=wp.int32),
):
    """Single-thread bookkeeping after an iteration: convergence, cap, breakdown; then zeroes the
    sums the next iteration accumulates into (pq, rz_new, rr).

    counters[2]: 1 for non-positive curvature p.Hp (an indefinite Hessian), 2 for r.M^-1 r <= 0 (the
    preconditioner is not positive definite)."""
    if pq[0] <= ZERO:
        counters[2] = 1
        counters[0] = 0
        return
    if rz_new[0] <= ZERO:
        counters[2] = 2
        counters[0] = 0
        return
    rz[0] = rz_new[0]
    counters[1] = counters[1] + 1
    if rr[0] <= tol2[0] or counters[1] >= counters[3]:
        counters[0] = 0
    pq[0] = ZERO
    rz_new[0] = ZERO
    rr[0] = ZERO


@wp.kernel(enable_backward=False)
def pcg_init(
    # In:
    rhs: wp.array(dtype=wp.vec3d),
    # Out:
    x: wp.array(dtype=wp.vec3d),
    r: wp.array(dtype=wp.vec3d),
):
    """x = 0, r = rhs (the preconditioner then gives z, and p = z)."""
    i = wp.tid()
    x[i] = wp.vec3d()
    r[i] = rhs[i]


@wp.kernel(enable_backward=False)
def pcg_update_xr(
    # In:
    rz: wp.array(dtype=wp.float64),
    pq: wp.array(dtype=wp.float64),
    p: wp.array(dtype=wp.vec3d),
    q: wp.array(dtype=wp.vec3d),
    first: int,
    # Out:
    x: wp.array(dtype=wp.vec3d),
    r: wp.array(dtype=wp.vec3d),
):
    """alpha = rz / pAp; x += alpha p; r -= alpha Ap. Skipped on non-positive curvature."""
    i = first + wp.tid()
    if pq[0] <= ZERO or rz[0] <= ZERO:
        return
    alpha = rz[0] / pq[0]
    x[i] = x[i] + alpha * p[i]
    r[i] = r[i] - alpha * q[i]


@wp.kernel(enable_backward=False)
def axpy_to(
    # In:
    x: wp.array(dtype=wp.vec3d),
    alpha: wp.float64,
    d: wp.array(dtype=wp.vec3d),
    # Out:
    out: wp.array(dtype=wp.vec3d),
):
    """out = x + alpha d."""
    i = wp.tid()
    out[i] = x[i] + alpha * d[i]


@wp.kernel(enable_backward=False)
def negate_to(
    # In:
    src: wp.array(dtype=wp.vec3d),
    # Out:
    out: wp.array(dtype=wp.vec3d),
):
    """out = -src."""
    i = wp.tid()
    out[i] = -src[i]


@wp.kernel(enable_backward=False)
def copy_vec3(
    # In:
    src: wp.array(dtype=wp.vec3d),
    # Out:
    dst: wp.array(dtype=wp.vec3d),
):
    """dst = src (a kernel, so that it can be recorded in a graph)."""
    i = wp.tid()
    dst[i] = src[i]


# Dot products that allocate nothing, so they can sit inside a captured conditional graph body
# (wp.utils.array_inner allocates a scratch buffer per call, which CUDA forbids there).
DOT_BLOCK = 256


@wp.kernel(enable_backward=False)
def zero_scalar(
    # Out:
    out: wp.array(dtype=wp.float64),
):
    out[0] = ZERO


@wp.kernel(enable_backward=False)
def dot_tiled(
    # In:
    a: wp.array(dtype=wp.vec3d),
    b: wp.array(dtype=wp.vec3d),
    # Out:
    out: wp.array(dtype=wp.float64),
):
    """out[0] += sum_i a_i . b_i, one block-wide reduction and one atomic per block (CUDA)."""
    i = wp.tid()
    v = ZERO
    if i < a.shape[0]:
        v = wp.dot(a[i], b[i])
    wp.tile_atomic_add(out, wp.tile_sum(wp.tile(v)))


@wp.kernel(enable_backward=False)
def residual_dots_tiled(
    # In:
    r: wp.array(dtype=wp.vec3d),
    z: wp.array(dtype=wp.vec3d),
    # Out:
    rz: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
):
    """rz[0] += r.z and rr[0] += r.r in one pass (CUDA, as dot_tiled)."""
    i = wp.tid()
    vz = ZERO
    vr = ZERO
    if i < r.shape[0]:
        vz = wp.dot(r[i], z[i])
        vr = wp.dot(r[i], r[i])
    wp.tile_atomic_add(rz, wp.tile_sum(wp.tile(vz)))
    wp.tile_atomic_add(rr, wp.tile_sum(wp.tile(vr)))


@wp.kernel(enable_backward=False)
def residual_dots_serial(
    # In:
    r: wp.array(dtype=wp.vec3d),
    z: wp.array(dtype=wp.vec3d),
    # Out:
    rz: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
):
    """rz[0] += r.z and rr[0] += r.r in one pass (CPU, as dot_serial)."""
    i = wp.tid()
    wp.atomic_add(rz, 0, wp.dot(r[i], z[i]))
    wp.atomic_add(rr, 0, wp.dot(r[i], r[i]))


@wp.kernel(enable_backward=False)
def normalize(
    # In:
    v: wp.array(dtype=wp.vec3d),
    norm_sq: wp.array(dtype=wp.float64),
    # Out:
    out: wp.array(dtype=wp.vec3d),
):
    """out = v / |v| with |v|^2 = norm_sq[0] (out = 0 where v = 0)."""
    i = wp.tid()
    scale = ZERO
    if norm_sq[0] > ZERO:
        scale = ONE / wp.sqrt(norm_sq[0])
    out[i] = v[i] * scale


@wp.kernel(enable_backward=False)
def dot_serial(
    # In:
    a: wp.array(dtype=wp.vec3d),
    b: wp.array(dtype=wp.vec3d),
    # Out:
    out: wp.array(dtype=wp.float64),
):
    """out[0] += sum_i a_i . b_i; CPU launches run serially, so the sum is deterministic."""
    i = wp.tid()
    wp.atomic_add(out, 0, wp.dot(a[i], b[i]))
