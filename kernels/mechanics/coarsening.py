"""The multigrid's first coarse operator from the fine elements (lcewarp/multigrid.py launches it
with galerkin = "elements").

Its own module, with no loop unrolled: Warp unrolls constant loops of up to max_unroll (16)
iterations, and unrolled here the 8 octants x 8 Gauss points x (1 + 9 masked entries) would
inline the stiffness block formula 640 times (CPU compilation did not end in 15 minutes).
"""

from typing import Any

import warp as wp

from ..common import HALF, ONE, ZERO, gauss_point, hex_corner_sign, overload_block_types, shape_grad_ref, shape_value
from .hex8 import GaussPointTerms, add_block_pair, gauss_point_block, mean_dilatation_moduli, upper_pair
from .hyperelastic import MaterialParams

wp.set_module_options({"max_unroll": 1})


@wp.kernel(enable_backward=False)
def coarse_cell_stiffness(
    # Model:
    director: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    fixed: wp.array(dtype=wp.vec3d),
    # In:
    mat: MaterialParams,
    terms: wp.array2d(dtype=GaussPointTerms),
    cell_children: wp.array2d(dtype=wp.int32),  # the coarse level: its cells' fine elements ...
    coarse_hexes: wp.array2d(dtype=wp.int32),  # ... and its Model's hexes, constraints and block indices
    coarse_fixed: wp.array(dtype=wp.vec3d),
    coarse_element_blocks: wp.array2d(dtype=wp.int32),
    # Out:
    coarse_values: wp.array(dtype=Any),
):
    """The Galerkin operator P^T K P of the fine stiffness on the voxel mesh coarsened 2x2x2,
    added block by block (uN/um): one thread per (coarse cell C, corner pair (A, B), A <= B).

    A coarse cell holds up to 8 fine elements (octant o: cell_children[C, o], -1 if absent), and the
    trilinear prolongation restricted to a fine element is the coarse shape function N_A itself.
    So the element's share of P^T K P is its stiffness evaluated with the gradients of N_A at its
    own Gauss points (the same terms element_stiffness reads), exactly, with no fine block stored.
    Constrained components are cut as the multigrid's prolongation does (P_iI = w_iI on components
    free at both i and I): an element with a constrained fine node builds each of the 9 block
    entries from the masked gradients sum_a w_aA free_a,c grad N_a of its own component.
    """
    tid = wp.tid()
    C = tid // 36
    ab = upper_pair(tid - 36 * C)
    A = ab[0]
    B = ab[1]
    blk = wp.mat33d()
    for o in range(8):
        e = cell_children[C, o]
        if e < 0:
            continue
        so = hex_corner_sign(o)
        n = director[e]
        moduli = mean_dilatation_moduli(terms, e, mat)
        constrained = int(0)
        for a in range(8):
            m = fixed[hexes[e, a]]
            if m[0] + m[1] + m[2] > ZERO:
                constrained = 1
        GvA = wp.vec3d()
        GvB = wp.vec3d()
        for g in range(8):
            t = terms[e, g]
            xi = gauss_point(g)
            zeta = HALF * (xi + so)  # the Gauss point in the coarse cell's reference coordinates
            if constrained == 0:
                gA = t.shape_map @ (HALF * shape_grad_ref(A, zeta))
                gB = t.shape_map @ (HALF * shape_grad_ref(B, zeta))
                blk += gauss_point_block(t, gA, gB, n, moduli[0])
                GvA += t.weights[6] * (t.cof @ gA)
                GvB += t.weights[6] * (t.cof @ gB)
            else:
                # Row c of rA: sum_a w_aA free_a,c dN_a/dxi, w_aA = N_A at fine corner a.
                rA = wp.mat33d()
                rB = wp.mat33d()
                for a in range(8):
                    free = wp.vec3d(ONE, ONE, ONE) - fixed[hexes[e, a]]
                    corner = HALF * (hex_corner_sign(a) + so)
                    ga = shape_grad_ref(a, xi)
                    wA = shape_value(A, corner)
                    wB = shape_value(B, corner)
                    for c in range(3):
                        rA[c] = rA[c] + (wA * free[c]) * ga
                        rB[c] = rB[c] + (wB * free[c]) * ga
                for c in range(3):
                    GvA[c] = GvA[c] + t.weights[6] * (t.cof @ (t.shape_map @ rA[c]))[c]
                    GvB[c] = GvB[c] + t.weights[6] * (t.cof @ (t.shape_map @ rB[c]))[c]
                for c1 in range(3):
                    gA = t.shape_map @ rA[c1]
                    for c2 in range(3):
                        gB = t.shape_map @ rB[c2]
                        blk[c1, c2] = blk[c1, c2] + gauss_point_block(t, gA, gB, n, moduli[0])[c1, c2]
        blk += moduli[1] * wp.outer(GvA, GvB)
    # Coarse constrained components are cut too (their rows and columns of the coarse operator are zero).
    freeA = wp.vec3d(ONE, ONE, ONE) - coarse_fixed[coarse_hexes[C, A]]
    freeB = wp.vec3d(ONE, ONE, ONE) - coarse_fixed[coarse_hexes[C, B]]
    for c1 in range(3):
        for c2 in range(3):
            blk[c1, c2] = blk[c1, c2] * freeA[c1] * freeB[c2]
    add_block_pair(coarse_values, coarse_element_blocks, C, A, B, blk)


overload_block_types(coarse_cell_stiffness, "coarse_values")
