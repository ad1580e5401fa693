"""Block-sparse linear algebra for the Newton steps: 3x3-block matrix stored slot-major (block s
of row i at s * N + i, lcewarp/topology.py block_sparsity), masks for
constrained degrees of freedom, the block-Jacobi preconditioner and the device-side updates of
a preconditioned conjugate-gradient (PCG) solve whose scalars never leave the device (so the loop
can run under ``wp.capture_while`` in a CUDA graph).

``fixed`` (N,) vec3d holds 1 on constrained components and 0 on free ones; all vectors of the
solve live in the free subspace (constrained components are zero).

Kernels of independent rows take ``first`` as their last input: thread k handles row first + k,
so that the CPU can split the rows between threads (lcewarp.device.launch_rows).
"""

from typing import Any

import warp as wp

from ..common import HALF, ONE, ZERO, overload_block_types


@wp.func
def free_part(v: wp.vec3d, fixed: wp.vec3d) -> wp.vec3d:
    return wp.cw_mul(wp.vec3d(ONE, ONE, ONE) - fixed, v)


@wp.kernel(enable_backward=False)
def project_free(v: wp.array(dtype=wp.vec3d), fixed: wp.array(dtype=wp.vec3d)):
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
) -> wp.vec3d:
    """Block row i of (A + shift[0] I) x, summed in float64 (values mat33d or mat33f)."""
    n = row_length.shape[0]
    s = shift[0] * x[i]
    for slot in range(row_length[i]):
        k = slot * n + i
        s += wp.mat33d(values[k]) @ x[columns[k]]
    return s


# CUDA kernels of small meshes run a block row on ROW_LANES threads (one warp, launched with
# block_dim = ROW_LANES and a (rows, ROW_LANES) grid; lcewarp.device.launch_rows picks them): one
# post's 6,171 rows fill too few threads for a thread per row, and each thread's chain of 27
# dependent block loads then sets the kernel's time. The lanes split a row's blocks (a voxel
# mesh's row has at most 27) and sum them with a tile reduction. The "_lanes" twins below take the
# same inputs as their thread-per-row kernels; CPU launches never use them (a CPU block has one
# thread).
ROW_LANES = wp.constant(32)


@wp.func
def row_product_lanes(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    x: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    i: int,
    lane: int,
) -> wp.vec3d:
    """row_product on the ROW_LANES threads of a block: lane l sums slots l, l + ROW_LANES, ...; every
    lane returns the whole row's sum. All lanes of the block must call it."""
    n = row_length.shape[0]
    s = wp.vec3d()
    if lane == 0:
        s = shift[0] * x[i]
    for slot in range(lane, row_length[i], ROW_LANES):
        k = slot * n + i
        s += wp.mat33d(values[k]) @ x[columns[k]]
    return wp.tile_sum(wp.tile(s, preserve_type=True))[0]


@wp.kernel(enable_backward=False)
def bsr_mv_free(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    x: wp.array(dtype=wp.vec3d),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    first: int,
    y: wp.array(dtype=wp.vec3d),
):
    """y = P (A + shift[0] I) x, P the projection on free components (one thread per block row);
    values mat33d or mat33f (float32 storage), the products summed in float64."""
    i = first + wp.tid()
    y[i] = free_part(row_product(row_length, columns, values, x, shift, i), fixed[i])


overload_block_types(bsr_mv_free, "values")


@wp.kernel(enable_backward=False)
def bsr_mv_free_lanes(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    x: wp.array(dtype=wp.vec3d),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    first: int,
    y: wp.array(dtype=wp.vec3d),
):
    """bsr_mv_free, a block row on ROW_LANES threads (CUDA)."""
    k, lane = wp.tid()
    i = first + k
    yi = free_part(row_product_lanes(row_length, columns, values, x, shift, i, lane), fixed[i])
    if lane == 0:
        y[i] = yi


overload_block_types(bsr_mv_free_lanes, "values")


@wp.kernel(enable_backward=False)
def residual_free(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    rhs: wp.array(dtype=wp.vec3d),
    e: wp.array(dtype=wp.vec3d),
    first: int,
    r: wp.array(dtype=wp.vec3d),
):
    """r = rhs - P (A + shift[0] I) e: the matrix product and the subtraction in one pass."""
    i = first + wp.tid()
    r[i] = rhs[i] - free_part(row_product(row_length, columns, values, e, shift, i), fixed[i])


overload_block_types(residual_free, "values")


@wp.kernel(enable_backward=False)
def residual_free_lanes(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    rhs: wp.array(dtype=wp.vec3d),
    e: wp.array(dtype=wp.vec3d),
    first: int,
    r: wp.array(dtype=wp.vec3d),
):
    """residual_free, a block row on ROW_LANES threads (CUDA)."""
    k, lane = wp.tid()
    i = first + k
    ri = rhs[i] - free_part(row_product_lanes(row_length, columns, values, e, shift, i, lane), fixed[i])
    if lane == 0:
        r[i] = ri


overload_block_types(residual_free_lanes, "values")


@wp.kernel(enable_backward=False)
def block_jacobi_inverse(
    values: wp.array(dtype=Any),
    diag_index: wp.array(dtype=wp.int32),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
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
def apply_block_diagonal(inverse: wp.array(dtype=wp.mat33d), r: wp.array(dtype=wp.vec3d), z: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    z[i] = inverse[i] @ r[i]


@wp.kernel(enable_backward=False)
def pcg_set_tolerance(
    rz: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
    rel_tol: wp.array(dtype=wp.float64),
    max_iter: int,
    tol2: wp.array(dtype=wp.float64),
    counters: wp.array(dtype=wp.int32),
    pq: wp.array(dtype=wp.float64),
    rz_new: wp.array(dtype=wp.float64),
):
    """tol2 = (rel_tol[0] |r0|)^2 (a device scalar, so a captured graph can be replayed with new tolerances); counters = [continue, iterations, negative curvature, max_iter].
    Zeroes the sums the first iteration accumulates into (pq, rz_new, rr)."""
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
    rz: wp.array(dtype=wp.float64),
    rz_new: wp.array(dtype=wp.float64),
    pq: wp.array(dtype=wp.float64),
    z: wp.array(dtype=wp.vec3d),
    first: int,
    p: wp.array(dtype=wp.vec3d),
):
    """p = z + (rz_new / rz) p."""
    i = first + wp.tid()
    if pq[0] <= ZERO:
        return
    p[i] = z[i] + (rz_new[0] / rz[0]) * p[i]


@wp.kernel(enable_backward=False)
def pcg_advance(
    rz: wp.array(dtype=wp.float64),
    rz_new: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
    pq: wp.array(dtype=wp.float64),
    tol2: wp.array(dtype=wp.float64),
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
def axpy_to(x: wp.array(dtype=wp.vec3d), alpha: wp.float64, d: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.vec3d)):
    """out = x + alpha d."""
    i = wp.tid()
    out[i] = x[i] + alpha * d[i]


@wp.kernel(enable_backward=False)
def extrapolate_to(
    older: wp.array(dtype=wp.vec3d), newer: wp.array(dtype=wp.vec3d), ratio: wp.float64, out: wp.array(dtype=wp.vec3d)
):
    """out = newer + ratio (newer - older)."""
    i = wp.tid()
    out[i] = newer[i] + ratio * (newer[i] - older[i])


@wp.kernel(enable_backward=False)
def negate_to(src: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    out[i] = -src[i]


# Dot products that allocate nothing, so they can sit inside a captured conditional graph body
# (wp.utils.array_inner allocates a scratch buffer per call, which CUDA forbids there).
DOT_BLOCK = 256


@wp.kernel(enable_backward=False)
def zero_scalar(out: wp.array(dtype=wp.float64)):
    out[0] = ZERO


@wp.kernel(enable_backward=False)
def dot_tiled(a: wp.array(dtype=wp.vec3d), b: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.float64)):
    """out[0] += sum_i a_i . b_i, one block-wide reduction and one atomic per block (CUDA)."""
    i = wp.tid()
    v = ZERO
    if i < a.shape[0]:
        v = wp.dot(a[i], b[i])
    wp.tile_atomic_add(out, wp.tile_sum(wp.tile(v)))


@wp.kernel(enable_backward=False)
def residual_dots_tiled(
    r: wp.array(dtype=wp.vec3d),
    z: wp.array(dtype=wp.vec3d),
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
    r: wp.array(dtype=wp.vec3d),
    z: wp.array(dtype=wp.vec3d),
    rz: wp.array(dtype=wp.float64),
    rr: wp.array(dtype=wp.float64),
):
    """rz[0] += r.z and rr[0] += r.r in one pass (CPU, as dot_serial)."""
    i = wp.tid()
    wp.atomic_add(rz, 0, wp.dot(r[i], z[i]))
    wp.atomic_add(rr, 0, wp.dot(r[i], r[i]))


@wp.kernel(enable_backward=False)
def dot_serial(a: wp.array(dtype=wp.vec3d), b: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.float64)):
    """out[0] += sum_i a_i . b_i; CPU launches run serially, so the sum is deterministic."""
    i = wp.tid()
    wp.atomic_add(out, 0, wp.dot(a[i], b[i]))


# ---- geometric multigrid pieces (lcewarp/multigrid.py) -------------------------------------


@wp.kernel(enable_backward=False)
def restrict(
    offsets: wp.array(dtype=wp.int32),
    fine_index: wp.array(dtype=wp.int32),
    weights: wp.array(dtype=wp.float64),
    fine: wp.array(dtype=wp.vec3d),
    coarse_fixed: wp.array(dtype=wp.vec3d),
    first: int,
    coarse: wp.array(dtype=wp.vec3d),
):
    """coarse = P^T fine (P trilinear interpolation from the coarse nodes), one thread per coarse
    node gathering its fine nodes (column c of P, rows offsets[c]..offsets[c + 1]): no atomics,
    so the sum and its rounding are the same on every run."""
    c = first + wp.tid()
    s = wp.vec3d()
    for k in range(offsets[c], offsets[c + 1]):
        s += weights[k] * fine[fine_index[k]]
    coarse[c] = free_part(s, coarse_fixed[c])


@wp.kernel(enable_backward=False)
def restrict_lanes(
    offsets: wp.array(dtype=wp.int32),
    fine_index: wp.array(dtype=wp.int32),
    weights: wp.array(dtype=wp.float64),
    fine: wp.array(dtype=wp.vec3d),
    coarse_fixed: wp.array(dtype=wp.vec3d),
    first: int,
    coarse: wp.array(dtype=wp.vec3d),
):
    """restrict, a coarse node's fine nodes (up to 27) on ROW_LANES threads (CUDA)."""
    t, lane = wp.tid()
    c = first + t
    s = wp.vec3d()
    for k in range(offsets[c] + lane, offsets[c + 1], ROW_LANES):
        s += weights[k] * fine[fine_index[k]]
    total = wp.tile_sum(wp.tile(s, preserve_type=True))[0]
    if lane == 0:
        coarse[c] = free_part(total, coarse_fixed[c])


@wp.kernel(enable_backward=False)
def prolong_add(
    coarse: wp.array(dtype=wp.vec3d),
    parents: wp.array2d(dtype=wp.int32),
    weights: wp.array2d(dtype=wp.float64),
    fine_fixed: wp.array(dtype=wp.vec3d),
    base: wp.array(dtype=wp.vec3d),
    first: int,
    fine: wp.array(dtype=wp.vec3d),
):
    """fine = base + P coarse (constrained fine components as in base; fine may be base)."""
    i = first + wp.tid()
    s = wp.vec3d()
    for k in range(8):
        c = parents[i, k]
        if c >= 0:
            s += weights[i, k] * coarse[c]
    fine[i] = base[i] + free_part(s, fine_fixed[i])


@wp.func
def dense_node_term(inverses: wp.array3d(dtype=wp.float64), s: int, row: int, k: int, rk: wp.vec3d) -> wp.vec3d:
    """Rows row..row + 2 of structure s's dense inverse times node k's 3 entries rk."""
    out = wp.vec3d()
    for c in range(3):
        j = 3 * k + c
        out += wp.vec3d(inverses[s, row, j], inverses[s, row + 1, j], inverses[s, row + 2, j]) * rk[c]
    return out


@wp.kernel(enable_backward=False)
def dense_block_solve(
    r: wp.array(dtype=wp.vec3d),
    inverses: wp.array3d(dtype=wp.float64),
    node_start: wp.array(dtype=wp.int32),
    node_count: wp.array(dtype=wp.int32),
    structure_of_dof: wp.array(dtype=wp.int32),
    first: int,
    e: wp.array(dtype=wp.vec3d),
):
    """Coarsest level: e = A_s^-1 r per structure s (dense inverses, one thread per coarse node
    i = first + tid)."""
    i = first + wp.tid()
    s = structure_of_dof[i]
    n0 = node_start[s]
    row = 3 * (i - n0)
    out = wp.vec3d()
    for k in range(node_count[s]):
        out += dense_node_term(inverses, s, row, k, r[n0 + k])
    e[i] = out


@wp.kernel(enable_backward=False)
def dense_block_solve_lanes(
    r: wp.array(dtype=wp.vec3d),
    inverses: wp.array3d(dtype=wp.float64),
    node_start: wp.array(dtype=wp.int32),
    node_count: wp.array(dtype=wp.int32),
    structure_of_dof: wp.array(dtype=wp.int32),
    first: int,
    e: wp.array(dtype=wp.vec3d),
):
    """dense_block_solve, a coarse node's row on ROW_LANES threads (CUDA): lane l sums the
    structure's nodes l, l + ROW_LANES, ..."""
    t, lane = wp.tid()
    i = first + t
    s = structure_of_dof[i]
    n0 = node_start[s]
    row = 3 * (i - n0)
    out = wp.vec3d()
    for k in range(lane, node_count[s], ROW_LANES):
        out += dense_node_term(inverses, s, row, k, r[n0 + k])
    total = wp.tile_sum(wp.tile(out, preserve_type=True))[0]
    if lane == 0:
        e[i] = total


@wp.kernel(enable_backward=False)
def pcg_init(rhs: wp.array(dtype=wp.vec3d), x: wp.array(dtype=wp.vec3d), r: wp.array(dtype=wp.vec3d)):
    """x = 0, r = rhs (the preconditioner then gives z, and p = z)."""
    i = wp.tid()
    x[i] = wp.vec3d()
    r[i] = rhs[i]


@wp.kernel(enable_backward=False)
def pcg_update_xr(
    rz: wp.array(dtype=wp.float64),
    pq: wp.array(dtype=wp.float64),
    p: wp.array(dtype=wp.vec3d),
    q: wp.array(dtype=wp.vec3d),
    first: int,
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
def copy_vec3(src: wp.array(dtype=wp.vec3d), dst: wp.array(dtype=wp.vec3d)):
    i = wp.tid()
    dst[i] = src[i]


@wp.kernel(enable_backward=False)
def chebyshev_first(
    rhs: wp.array(dtype=wp.vec3d),
    inverse: wp.array(dtype=wp.mat33d),
    b: wp.float64,
    first: int,
    d: wp.array(dtype=wp.vec3d),
    e: wp.array(dtype=wp.vec3d),
):
    """First Chebyshev step from e = 0: d = e = b D^-1 rhs."""
    i = first + wp.tid()
    di = b * (inverse[i] @ rhs[i])
    d[i] = di
    e[i] = di


@wp.kernel(enable_backward=False)
def chebyshev_step(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    rhs: wp.array(dtype=wp.vec3d),
    inverse: wp.array(dtype=wp.mat33d),
    a: wp.float64,
    b: wp.float64,
    e_in: wp.array(dtype=wp.vec3d),
    first: int,
    d: wp.array(dtype=wp.vec3d),
    e_out: wp.array(dtype=wp.vec3d),
):
    """One Chebyshev smoothing step on D^-1 A, its matrix product included:
    d = a d + b D^-1 (rhs - P (A + shift) e_in); e_out = e_in + d. e_out must not be e_in (the
    product reads the neighbours' e_in while other threads write e_out)."""
    i = first + wp.tid()
    Ae = free_part(row_product(row_length, columns, values, e_in, shift, i), fixed[i])
    di = a * d[i] + b * (inverse[i] @ (rhs[i] - Ae))
    d[i] = di
    e_out[i] = e_in[i] + di


overload_block_types(chebyshev_step, "values")


@wp.kernel(enable_backward=False)
def chebyshev_step_lanes(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    rhs: wp.array(dtype=wp.vec3d),
    inverse: wp.array(dtype=wp.mat33d),
    a: wp.float64,
    b: wp.float64,
    e_in: wp.array(dtype=wp.vec3d),
    first: int,
    d: wp.array(dtype=wp.vec3d),
    e_out: wp.array(dtype=wp.vec3d),
):
    """chebyshev_step, a block row on ROW_LANES threads (CUDA)."""
    k, lane = wp.tid()
    i = first + k
    Ae = free_part(row_product_lanes(row_length, columns, values, e_in, shift, i, lane), fixed[i])
    if lane == 0:
        di = a * d[i] + b * (inverse[i] @ (rhs[i] - Ae))
        d[i] = di
        e_out[i] = e_in[i] + di


overload_block_types(chebyshev_step_lanes, "values")


@wp.func
def galerkin_fine_node(
    c: int,
    I: int,
    restrict_fine: wp.array(dtype=wp.int32),
    restrict_weights: wp.array(dtype=wp.float64),
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    parents: wp.array2d(dtype=wp.int32),
    weights: wp.array2d(dtype=wp.float64),
    coarse_fixed: wp.array(dtype=wp.vec3d),
    coarse_row_length: wp.array(dtype=wp.int32),
    coarse_columns: wp.array(dtype=wp.int32),
    coarse_values: wp.array(dtype=Any),
):
    """galerkin_rows' terms of fine node i = restrict_fine[c] (entry c of column I of P) in coarse row I."""
    n = row_length.shape[0]
    nc = coarse_row_length.shape[0]
    one = wp.vec3d(ONE, ONE, ONE)
    free_I = one - coarse_fixed[I]
    i = restrict_fine[c]
    left = restrict_weights[c] * wp.cw_mul(one - fixed[i], free_I)
    for slot in range(row_length[i]):
        b = slot * n + i
        j = columns[b]
        A = wp.mat33d(values[b])
        free_j = one - fixed[j]
        for l in range(8):
            J = parents[j, l]
            wj = weights[j, l]
            if J >= I and wj != ZERO:  # the upper triangle; mirror_lower_blocks copies it below
                right = wj * wp.cw_mul(free_j, one - coarse_fixed[J])
                # Binary search of J over the slots of coarse row I.
                lo = int(0)
                hi = coarse_row_length[I] - 1
                while lo < hi:
                    mid = (lo + hi) // 2
                    if coarse_columns[mid * nc + I] < J:
                        lo = mid + 1
                    else:
                        hi = mid
                block = wp.mat33d(
                    left[0] * A[0, 0] * right[0],
                    left[0] * A[0, 1] * right[1],
                    left[0] * A[0, 2] * right[2],
                    left[1] * A[1, 0] * right[0],
                    left[1] * A[1, 1] * right[1],
                    left[1] * A[1, 2] * right[2],
                    left[2] * A[2, 0] * right[0],
                    left[2] * A[2, 1] * right[1],
                    left[2] * A[2, 2] * right[2],
                )
                k = lo * nc + I
                if coarse_columns[k] == J:
                    # A plain add on the CPU (each thread owns its rows); CUDA's lanes share a row.
                    wp.atomic_add(coarse_values, k, type(coarse_values[0])(block))


@wp.kernel(enable_backward=False)
def galerkin_rows(
    restrict_offsets: wp.array(dtype=wp.int32),
    restrict_fine: wp.array(dtype=wp.int32),
    restrict_weights: wp.array(dtype=wp.float64),
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    parents: wp.array2d(dtype=wp.int32),
    weights: wp.array2d(dtype=wp.float64),
    coarse_fixed: wp.array(dtype=wp.vec3d),
    coarse_row_length: wp.array(dtype=wp.int32),
    coarse_columns: wp.array(dtype=wp.int32),
    first: int,
    coarse_values: wp.array(dtype=Any),
):
    """The upper triangle (J >= I) of row I = first + tid of coarse_values += P^T A P
    (coarse_values zeroed before): the thread gathers over the fine nodes i of column I of P
    (restrict_*, as linalg.restrict takes them) and their stored blocks (i, j), and adds
    w_iI A_ij w_jJ into (I, J) for every parent J >= I of j. Each thread writes only its own row,
    in a fixed order: the same sums on every run, and the CPU can split the rows between threads
    (galerkin_fine_node's atomic add meets no other thread here; it serves the lanes twin). The
    product is symmetric: mirror_lower_blocks fills the lower triangle after it, for half the
    arithmetic (the peers' post, first coarse level, one CPU thread: 29 -> 21 ms).

    P_iI = w_iI diag(free_i * free_I): constrained components of either level are cut, as in the
    multigrid's prolongation. The coarse pattern (the coarse voxel mesh's node adjacency) holds
    every (I, J) met here; each contribution finds its block by binary search of the coarse row's
    ascending columns.
    """
    I = first + wp.tid()
    for c in range(restrict_offsets[I], restrict_offsets[I + 1]):
        galerkin_fine_node(
            c,
            I,
            restrict_fine,
            restrict_weights,
            row_length,
            columns,
            values,
            fixed,
            parents,
            weights,
            coarse_fixed,
            coarse_row_length,
            coarse_columns,
            coarse_values,
        )


overload_block_types(galerkin_rows, "values", "coarse_values")


@wp.kernel(enable_backward=False)
def galerkin_rows_lanes(
    restrict_offsets: wp.array(dtype=wp.int32),
    restrict_fine: wp.array(dtype=wp.int32),
    restrict_weights: wp.array(dtype=wp.float64),
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    fixed: wp.array(dtype=wp.vec3d),
    parents: wp.array2d(dtype=wp.int32),
    weights: wp.array2d(dtype=wp.float64),
    coarse_fixed: wp.array(dtype=wp.vec3d),
    coarse_row_length: wp.array(dtype=wp.int32),
    coarse_columns: wp.array(dtype=wp.int32),
    first: int,
    coarse_values: wp.array(dtype=Any),
):
    """galerkin_rows, coarse row I's fine nodes (up to 27) split between ROW_LANES threads (CUDA),
    which add into the row's blocks atomically (the sums' order, hence their last bits, vary)."""
    t, lane = wp.tid()
    I = first + t
    for c in range(restrict_offsets[I] + lane, restrict_offsets[I + 1], ROW_LANES):
        galerkin_fine_node(
            c,
            I,
            restrict_fine,
            restrict_weights,
            row_length,
            columns,
            values,
            fixed,
            parents,
            weights,
            coarse_fixed,
            coarse_row_length,
            coarse_columns,
            coarse_values,
        )


overload_block_types(galerkin_rows_lanes, "values", "coarse_values")


@wp.func
def mirror_block(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    transpose_index: wp.array(dtype=wp.int32),
    I: int,
    slot: int,
    values: wp.array(dtype=Any),
):
    """Slot `slot` of row I for mirror_lower_blocks."""
    k = slot * row_length.shape[0] + I
    J = columns[k]
    if J < I:
        values[k] = wp.transpose(values[transpose_index[k]])
    elif J == I:
        d = wp.mat33d(values[k])
        values[k] = type(values[0])(HALF * (d + wp.transpose(d)))


@wp.kernel(enable_backward=False)
def mirror_lower_blocks(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    transpose_index: wp.array(dtype=wp.int32),
    first: int,
    values: wp.array(dtype=Any),
):
    """Blocks (I, J), J < I, of row I = first + tid set to the transpose of (J, I) (block index
    transpose_index[k]), which lies in the upper triangle, and the diagonal block (I, I) to its
    symmetric part: a symmetric operator from its upper half, exactly symmetric. Rows write only
    their lower and diagonal blocks and read only upper ones and their own diagonal."""
    I = first + wp.tid()
    for slot in range(row_length[I]):
        mirror_block(row_length, columns, transpose_index, I, slot, values)


overload_block_types(mirror_lower_blocks, "values")


@wp.kernel(enable_backward=False)
def mirror_lower_blocks_lanes(
    row_length: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    transpose_index: wp.array(dtype=wp.int32),
    first: int,
    values: wp.array(dtype=Any),
):
    """mirror_lower_blocks, a row's slots on ROW_LANES threads (CUDA)."""
    t, lane = wp.tid()
    I = first + t
    for slot in range(lane, row_length[I], ROW_LANES):
        mirror_block(row_length, columns, transpose_index, I, slot, values)


overload_block_types(mirror_lower_blocks_lanes, "values")
