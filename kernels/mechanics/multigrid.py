"""The geometric multigrid's V-cycle on the block-sparse operators (lcewarp/multigrid.py launches
them): grid transfers, the coarsest level's dense solve, Chebyshev smoothing with its matrix
product, and the Galerkin product P^T A P of a coarse level from the stored blocks of the level
above (the first coarse level can also come from the fine elements: coarsening.py).

P is trilinear interpolation from the coarse voxel mesh's nodes, restricted to the components
free at both levels. Parameters and the thread-per-row / "_lanes" twins follow linalg.py.
"""

from typing import Any

import warp as wp

from ..common import HALF, ONE, ZERO, overload_block_types
from .linalg import free_part, lane_stride, lanes_total, row_kernel_name, row_kernels, row_product


def _residual_free(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("residual_free", lanes))
    def residual_free(
        # In:
        row_length: wp.array(dtype=wp.int32),
        columns: wp.array(dtype=wp.int32),
        values: wp.array(dtype=Any),
        fixed: wp.array(dtype=wp.vec3d),
        shift: wp.array(dtype=wp.float64),
        rhs: wp.array(dtype=wp.vec3d),
        e: wp.array(dtype=wp.vec3d),
        first: int,
        # Out:
        r: wp.array(dtype=wp.vec3d),
    ):
        """r = rhs - P (A + shift[0] I) e: the matrix product and the subtraction in one pass."""
        if wp.static(lanes):
            k, lane = wp.tid()
        else:
            k = wp.tid()
            lane = 0
        i = first + k
        s = row_product(row_length, columns, values, e, shift, i, lane, wp.static(lane_stride(lanes)))
        if wp.static(lanes):
            s = lanes_total(s)
        if lane == 0:
            r[i] = rhs[i] - free_part(s, fixed[i])

    return overload_block_types(residual_free, "values")


residual_free, residual_free_lanes = row_kernels(_residual_free)


def _restrict(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("restrict", lanes))
    def restrict(
        # In:
        offsets: wp.array(dtype=wp.int32),
        fine_index: wp.array(dtype=wp.int32),
        weights: wp.array(dtype=wp.float64),
        fine: wp.array(dtype=wp.vec3d),
        coarse_fixed: wp.array(dtype=wp.vec3d),
        first: int,
        # Out:
        coarse: wp.array(dtype=wp.vec3d),
    ):
        """coarse = P^T fine (P trilinear interpolation from the coarse nodes), one thread (or
        ROW_LANES threads) per coarse node gathering its fine nodes, up to 27 (column c of P, rows
        offsets[c]..offsets[c + 1]): no atomics, so the thread-per-row sum and its rounding are the
        same on every run."""
        if wp.static(lanes):
            t, lane = wp.tid()
        else:
            t = wp.tid()
            lane = 0
        c = first + t
        s = wp.vec3d()
        for k in range(offsets[c] + lane, offsets[c + 1], wp.static(lane_stride(lanes))):
            s += weights[k] * fine[fine_index[k]]
        if wp.static(lanes):
            s = lanes_total(s)
        if lane == 0:
            coarse[c] = free_part(s, coarse_fixed[c])

    return restrict


restrict, restrict_lanes = row_kernels(_restrict)


@wp.kernel(enable_backward=False)
def prolong_add(
    # In:
    coarse: wp.array(dtype=wp.vec3d),
    parents: wp.array2d(dtype=wp.int32),
    weights: wp.array2d(dtype=wp.float64),
    fine_fixed: wp.array(dtype=wp.vec3d),
    base: wp.array(dtype=wp.vec3d),
    first: int,
    # Out:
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


def _dense_block_solve(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("dense_block_solve", lanes))
    def dense_block_solve(
        # In:
        r: wp.array(dtype=wp.vec3d),
        inverses: wp.array3d(dtype=wp.float64),
        node_start: wp.array(dtype=wp.int32),
        node_count: wp.array(dtype=wp.int32),
        structure_of_dof: wp.array(dtype=wp.int32),
        first: int,
        # Out:
        e: wp.array(dtype=wp.vec3d),
    ):
        """Coarsest level: e = A_s^-1 r per structure s (dense inverses, one thread per coarse node
        i = first + tid; with lanes, lane l sums the structure's nodes l, l + ROW_LANES, ...)."""
        if wp.static(lanes):
            t, lane = wp.tid()
        else:
            t = wp.tid()
            lane = 0
        i = first + t
        s = structure_of_dof[i]
        n0 = node_start[s]
        row = 3 * (i - n0)
        out = wp.vec3d()
        for k in range(lane, node_count[s], wp.static(lane_stride(lanes))):
            out += dense_node_term(inverses, s, row, k, r[n0 + k])
        if wp.static(lanes):
            out = lanes_total(out)
        if lane == 0:
            e[i] = out

    return dense_block_solve


dense_block_solve, dense_block_solve_lanes = row_kernels(_dense_block_solve)


@wp.kernel(enable_backward=False)
def chebyshev_first(
    # In:
    rhs: wp.array(dtype=wp.vec3d),
    inverse: wp.array(dtype=wp.mat33d),
    b: wp.float64,
    first: int,
    # Out:
    d: wp.array(dtype=wp.vec3d),
    e: wp.array(dtype=wp.vec3d),
):
    """First Chebyshev step from e = 0: d = e = b D^-1 rhs."""
    i = first + wp.tid()
    di = b * (inverse[i] @ rhs[i])
    d[i] = di
    e[i] = di


def _chebyshev_step(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("chebyshev_step", lanes))
    def chebyshev_step(
        # In:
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
        # Out:
        d: wp.array(dtype=wp.vec3d),
        e_out: wp.array(dtype=wp.vec3d),
    ):
        """One Chebyshev smoothing step on D^-1 A, its matrix product included:
        d = a d + b D^-1 (rhs - P (A + shift) e_in); e_out = e_in + d. e_out must not be e_in (the
        product reads the neighbours' e_in while other threads write e_out)."""
        if wp.static(lanes):
            k, lane = wp.tid()
        else:
            k = wp.tid()
            lane = 0
        i = first + k
        s = row_product(row_length, columns, values, e_in, shift, i, lane, wp.static(lane_stride(lanes)))
        if wp.static(lanes):
            s = lanes_total(s)
        if lane == 0:
            Ae = free_part(s, fixed[i])
            di = a * d[i] + b * (inverse[i] @ (rhs[i] - Ae))
            d[i] = di
            e_out[i] = e_in[i] + di

    return overload_block_types(chebyshev_step, "values")


chebyshev_step, chebyshev_step_lanes = row_kernels(_chebyshev_step)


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


def _galerkin_rows(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("galerkin_rows", lanes))
    def galerkin_rows(
        # In:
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
        # Out:
        coarse_values: wp.array(dtype=Any),
    ):
        """The upper triangle (J >= I) of row I = first + tid of coarse_values += P^T A P
        (coarse_values zeroed before): the thread gathers over the fine nodes i of column I of P
        (restrict_*, as restrict takes them) and their stored blocks (i, j), and adds
        w_iI A_ij w_jJ into (I, J) for every parent J >= I of j. Each thread writes only its own
        row, in a fixed order: the same sums on every run, and the CPU can split the rows between
        threads (galerkin_fine_node's atomic add meets no other thread there). The lanes split
        coarse row I's fine nodes (up to 27) and add into the row's blocks atomically (the sums'
        order, hence their last bits, vary). The product is symmetric: mirror_lower_blocks fills
        the lower triangle after it, for half the arithmetic (the peers' post, first coarse level,
        one CPU thread: 29 -> 21 ms).

        P_iI = w_iI diag(free_i * free_I): constrained components of either level are cut, as in
        the multigrid's prolongation. The coarse pattern (the coarse voxel mesh's node adjacency)
        holds every (I, J) met here; each contribution finds its block by binary search of the
        coarse row's ascending columns.
        """
        if wp.static(lanes):
            t, lane = wp.tid()
        else:
            t = wp.tid()
            lane = 0
        I = first + t
        for c in range(restrict_offsets[I] + lane, restrict_offsets[I + 1], wp.static(lane_stride(lanes))):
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

    return overload_block_types(galerkin_rows, "values", "coarse_values")


galerkin_rows, galerkin_rows_lanes = row_kernels(_galerkin_rows)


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


def _mirror_lower_blocks(lanes: bool):
    @wp.kernel(enable_backward=False, name=row_kernel_name("mirror_lower_blocks", lanes))
    def mirror_lower_blocks(
        # In:
        row_length: wp.array(dtype=wp.int32),
        columns: wp.array(dtype=wp.int32),
        transpose_index: wp.array(dtype=wp.int32),
        first: int,
        # Out:
        values: wp.array(dtype=Any),
    ):
        """Blocks (I, J), J < I, of row I = first + tid set to the transpose of (J, I) (block index
        transpose_index[k]), which lies in the upper triangle, and the diagonal block (I, I) to its
        symmetric part: a symmetric operator from its upper half, exactly symmetric. Rows write only
        their lower and diagonal blocks and read only upper ones and their own diagonal."""
        if wp.static(lanes):
            t, lane = wp.tid()
        else:
            t = wp.tid()
            lane = 0
        I = first + t
        for slot in range(lane, row_length[I], wp.static(lane_stride(lanes))):
            mirror_block(row_length, columns, transpose_index, I, slot, values)

    return overload_block_types(mirror_lower_blocks, "values")


mirror_lower_blocks, mirror_lower_blocks_lanes = row_kernels(_mirror_lower_blocks)
