"""The element stiffness one element per thread, for the CPU (EquilibriumSolver on device "cpu").

element_stiffness (hex8.py) runs 36 threads per element, the layout a GPU wants. On the
CPU they run one after another and each recomputes, per Gauss point, its two shape gradients and
their images under F and cof F; here they are computed once per element (8 per Gauss point
instead of 72), with the factors of the block that depend on one node only, and the Gauss point
terms are read once. The same blocks to round-off (tested).
No loop is unrolled (module option), which keeps the compilation short.
"""

from typing import Any

import warp as wp

from ..common import HALF, ZERO, gauss_point, mat83d, overload_block_types, shape_grad_ref
from .hex8 import GaussPointTerms, add_block_pair, mean_dilatation_moduli, upper_pair
from .hyperelastic import MaterialParams

wp.set_module_options({"max_unroll": 1})

mat643d = wp.types.matrix(shape=(64, 3), dtype=wp.float64)  # row 8 g + a: a vector of node a at Gauss point g
mat243d = wp.types.matrix(shape=(24, 3), dtype=wp.float64)  # rows 3 g .. 3 g + 2: F at Gauss point g
mat88d = wp.types.matrix(shape=(8, 8), dtype=wp.float64)  # row g: a Gauss point's scalars


@wp.kernel(enable_backward=False)
def element_stiffness_per_element(
    # Model:
    elements: wp.array(dtype=wp.int32),
    director: wp.array(dtype=wp.vec3d),
    element_blocks: wp.array2d(dtype=wp.int32),
    # In:
    mat: MaterialParams,
    terms: wp.array2d(dtype=GaussPointTerms),
    # Out:
    values: wp.array(dtype=Any),
):
    """Add all 64 stiffness blocks of element e = elements[tid] (uN/um) to the block values, as
    element_stiffness does (threads share no node when `elements` is one of Model.element_groups).

    The sum over the Gauss points of hex8.gauss_point_block_images, reordered: what depends on
    one node only is formed once per (Gauss point, node) instead of once per pair: the left factors
    u = 4 psi_11 p + 2 psi_1J q, v = 2 psi_1J p + psi_JJ q of its two outer products, n.G, and
    the Gauss point's weights; the identity and skew terms are summed over the Gauss points as a
    scalar and an axial vector and formed once per pair, and the mean dilatation's rank-one
    factor sum_g w6 cof F G once per node."""
    e = elements[wp.tid()]
    n = director[e]
    moduli = mean_dilatation_moduli(terms, e, mat)
    G = mat643d()
    FG = mat643d()
    QG = mat643d()
    UG = mat643d()
    VG = mat643d()
    Fs = mat243d()
    NG = mat88d()  # n . G, row g
    C = mat88d()  # row g: (w3, w4, psi_J + U'(Jbar), w6)
    for g in range(8):
        t = terms[e, g]
        w = t.weights
        xi = gauss_point(g)
        C[g, 0] = w[3]
        C[g, 1] = w[4]
        C[g, 2] = w[5] + w[6] * moduli[0]
        C[g, 3] = w[6]
        for r in range(3):
            Fs[3 * g + r] = wp.vec3d(t.F[r, 0], t.F[r, 1], t.F[r, 2])
        for a in range(8):
            ga = t.shape_map @ shape_grad_ref(a, xi)
            fa = t.F @ ga
            qa = t.cof @ ga
            G[8 * g + a] = ga
            FG[8 * g + a] = fa
            QG[8 * g + a] = qa
            UG[8 * g + a] = wp.float64(4.0) * w[0] * fa + wp.float64(2.0) * w[1] * qa
            VG[8 * g + a] = wp.float64(2.0) * w[1] * fa + w[2] * qa
            NG[g, a] = wp.dot(n, ga)
    # sum_g w6 cof F G of each node: the mean dilatation's rank-one term is its outer product.
    QV = mat83d()
    for a in range(8):
        q = wp.vec3d()
        for g in range(8):
            q += C[g, 3] * QG[8 * g + a]
        QV[a] = q
    for pair in range(36):
        ab = upper_pair(pair)
        a = ab[0]
        b = ab[1]
        blk = moduli[1] * wp.outer(QV[a], QV[b])
        identity_part = ZERO  # the I and skew terms summed over the Gauss points, applied once
        axial = wp.vec3d()
        for g in range(8):
            ia = 8 * g + a
            ib = 8 * g + b
            gA = G[ia]
            gB = G[ib]
            gAgB = wp.dot(gA, gB)
            identity_part += C[g, 0] * gAgB + C[g, 1] * (wp.float64(1.5) * NG[g, a] * NG[g, b] - HALF * gAgB)
            F = wp.matrix_from_rows(Fs[3 * g], Fs[3 * g + 1], Fs[3 * g + 2])
            axial += C[g, 2] * (F @ wp.cross(gA, gB))
            blk += wp.outer(UG[ia], FG[ib]) + wp.outer(VG[ia], QG[ib])
        blk += identity_part * wp.identity(n=3, dtype=wp.float64) - wp.skew(axial)
        add_block_pair(values, element_blocks, e, a, b, blk)


overload_block_types(element_stiffness_per_element, "values")
