"""Element loops on trilinear hexahedra: energy, forces and stiffness of the LCE model
(lcewarp/mechanics.py, EquilibriumSolver, launches them).

Total potential of one element e (pJ)::

    Pi_e = sum_g w_g detJ0_g [ psi(I1_g, J_g) + c_nem n_c,g (Q : C_g)/2 ]  +  volumetric part

The volumetric part is locking-free by default (``mean_dilatation = 1``): U is evaluated on the
element's mean dilatation Jbar = v_e / V_e (current over reference volume, both integrated
exactly by the 2x2x2 rule), the Q1/P0 mixed element with the pressure condensed out. With
``mean_dilatation = 0`` U is integrated at every Gauss point (plain full integration, which locks
for kappa/mu ~ 49; kept for cross-checks against other FE codes).

Derivatives are assembled from invariant derivatives: with G_a = grad_X N_a at a Gauss point,
d I1/d x_a = 2 F G_a, d J/d x_a = cof(F) G_a, d^2 I1 = 2 (G_a . G_b) I,
d^2 J / d x_a d x_b = -skew(F (G_a x G_b)), d^2 (Q:C)/2 = (G_a . Q G_b) I.

Arrays: ``rest``/``pos`` (N,) vec3d um, ``hexes`` (E, 8) int32, ``director`` (E,) unit vec3d,
``trans`` (N,) trans fraction n_t (the cis fraction n_c = 1 - n_t drives the coupling), ``fixed``
(N,) vec3d with 1 on constrained components.
"""

from typing import Any

import warp as wp

from ..common import (
    HALF,
    ONE,
    TWO,
    ZERO,
    cofactor,
    gauss_point,
    hex_corner_sign,
    mat83d,
    overload_block_types,
    shape_grad_ref,
    shape_value,
    vec8d,
)
from .hyperelastic import MaterialParams, isochoric_derivatives, isochoric_energy, nematic_tensor, volumetric_energy


@wp.func
def reference_jacobian(X: mat83d, xi: wp.vec3d) -> wp.mat33d:
    """dX/dxi of the reference (or, given current positions, the current) trilinear map."""
    Jm = wp.mat33d()
    for a in range(8):
        Jm += wp.outer(X[a], shape_grad_ref(a, xi))
    return Jm


@wp.func
def gauss_kinematics(X: mat83d, x: mat83d, xi: wp.vec3d):
    """At reference point xi of an element with rest corners X and current corners x: det J0
    (rest volume per reference volume), J0^-T (maps reference shape gradients to rest ones) and
    the deformation gradient F = (dx/dxi) J0^-1."""
    J0 = reference_jacobian(X, xi)
    J0inv = wp.inverse(J0)
    return wp.determinant(J0), wp.transpose(J0inv), reference_jacobian(x, xi) @ J0inv


@wp.func
def load_nodes(field: wp.array(dtype=wp.vec3d), hexes: wp.array2d(dtype=wp.int32), e: int) -> mat83d:
    out = mat83d()
    for a in range(8):
        out[a] = field[hexes[e, a]]
    return out


@wp.func
def load_scalars(field: wp.array(dtype=wp.float64), hexes: wp.array2d(dtype=wp.int32), e: int) -> vec8d:
    out = vec8d()
    for a in range(8):
        out[a] = field[hexes[e, a]]
    return out


@wp.func
def interpolate(values: vec8d, xi: wp.vec3d) -> wp.float64:
    s = ZERO
    for a in range(8):
        s += shape_value(a, xi) * values[a]
    return s


@wp.kernel(enable_backward=False)
def element_energy_gradient(
    # Model:
    elements: wp.array(dtype=wp.int32),
    rest: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    director: wp.array(dtype=wp.vec3d),
    # State in:
    pos: wp.array(dtype=wp.vec3d),
    trans: wp.array(dtype=wp.float64),
    # In:
    mat: MaterialParams,
    with_gradient: int,
    # Out:
    energy: wp.array(dtype=wp.float64),
    gradient: wp.array(dtype=wp.vec3d),
    invalid: wp.array(dtype=wp.int32),
):
    """Element energy (pJ) into energy[e] for e = elements[tid]; if with_gradient, add dPi_e/dx
    (uN) into gradient (CPU threads may share a launch's gradient when `elements` is one of
    Model.element_groups, whose elements share no node).

    An element that is inverted (J <= 0 at a Gauss point or corner), or beyond the Gent limit,
    gets energy 0 and increments invalid[0]: the caller must reject that configuration.
    """
    e = elements[wp.tid()]
    X = load_nodes(rest, hexes, e)
    x = load_nodes(pos, hexes, e)
    nt = load_scalars(trans, hexes, e)
    Q = nematic_tensor(director[e])

    bad = int(0)
    # Corner Jacobians catch tangled elements that the Gauss points can miss.
    for c in range(8):
        if wp.determinant(reference_jacobian(x, hex_corner_sign(c))) <= ZERO:
            bad = 1

    V0 = ZERO
    v = ZERO
    for g in range(8):
        xi = gauss_point(g)
        J0 = reference_jacobian(X, xi)
        detJ0 = wp.determinant(J0)
        J = wp.determinant(reference_jacobian(x, xi)) / detJ0
        if J <= ZERO:
            bad = 1
        V0 += detJ0
        v += detJ0 * J

    if bad != 0:
        energy[e] = ZERO
        wp.atomic_add(invalid, 0, 1)
        return

    U1 = ZERO
    Pi = ZERO
    if mat.mean_dilatation != 0:
        vol = volumetric_energy(v / V0, mat)
        Pi = V0 * vol[0]
        U1 = vol[1]

    f = mat83d()
    for g in range(8):
        xi = gauss_point(g)
        detJ0, Jt, F = gauss_kinematics(X, x, xi)
        J = wp.determinant(F)
        I1 = wp.ddot(F, F)
        a_nem = mat.nematic * (ONE - mat.order_scale * interpolate(nt, xi))
        FQ = F @ Q
        W = isochoric_energy(I1, J, mat) + HALF * a_nem * wp.ddot(FQ, F)
        psiJ_vol = U1
        if mat.mean_dilatation == 0:
            vol_g = volumetric_energy(J, mat)
            W += vol_g[0]
            psiJ_vol = vol_g[1]
        Pi += detJ0 * W
        if with_gradient != 0:
            d = isochoric_derivatives(I1, J, mat)
            # First Piola-Kirchhoff stress, MPa.
            P = TWO * d[0] * F + (d[1] + psiJ_vol) * cofactor(F) + a_nem * FQ
            for a in range(8):
                f[a] = f[a] + detJ0 * (P @ (Jt @ shape_grad_ref(a, xi)))

    if wp.isinf(Pi) or wp.isnan(Pi):
        energy[e] = ZERO
        wp.atomic_add(invalid, 0, 1)
        return
    energy[e] = Pi
    if with_gradient != 0:
        for a in range(8):
            wp.atomic_add(gradient, hexes[e, a], f[a])


@wp.struct
class GaussPointTerms:
    """Stiffness factors at one Gauss point of one element, from gauss_point_terms for element_stiffness."""

    shape_map: wp.mat33d  # J0^-T (1/um per unit reference coordinate): reference -> rest shape gradients
    F: wp.mat33d  # deformation gradient
    cof: wp.mat33d  # cof F = J F^-T
    # det J0 * (psi_11, psi_1J, psi_JJ, 2 psi_1, a_nem, psi_J) in MPa um^3, det J0 (um^3), J. With mean
    # dilatation psi_J and psi_JJ are the isochoric parts (U acts on the element's mean dilatation).
    weights: vec8d


@wp.func
def upper_pair(pair: int) -> wp.vec2i:
    """Node pair (a, b), a <= b, number `pair` (0..35) of a hex's 8 x 8 upper triangle, row by row.
    (Counted out rather than read from a table: a table indexed at run time would live in local
    memory on the GPU.)"""
    a = int(0)
    r = pair
    while r >= 8 - a:
        r -= 8 - a
        a += 1
    return wp.vec2i(a, a + r)


@wp.kernel(enable_backward=False)
def gauss_point_terms(
    # Model:
    rest: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    # State in:
    pos: wp.array(dtype=wp.vec3d),
    trans: wp.array(dtype=wp.float64),
    # In:
    mat: MaterialParams,
    first: int,
    # Out:
    terms: wp.array2d(dtype=GaussPointTerms),
):
    """terms[e, g]: the kinematics and energy derivatives at Gauss point g of element e, computed
    once here so that the 36 block threads of element_stiffness only read them. Thread k computes
    Gauss point first + k of the element-major list (the CPU splits it between threads)."""
    tid = first + wp.tid()
    e = tid // 8
    g = tid - 8 * e
    X = load_nodes(rest, hexes, e)
    x = load_nodes(pos, hexes, e)
    xi = gauss_point(g)
    detJ0, Jt, F = gauss_kinematics(X, x, xi)
    J = wp.determinant(F)
    d = isochoric_derivatives(wp.ddot(F, F), J, mat)
    psi_J = d[1]
    psi_JJ = d[4]
    if mat.mean_dilatation == 0:
        vol_g = volumetric_energy(J, mat)
        psi_J += vol_g[1]
        psi_JJ += vol_g[2]
    a_nem = mat.nematic * (ONE - mat.order_scale * interpolate(load_scalars(trans, hexes, e), xi))
    t = GaussPointTerms()
    t.shape_map = Jt
    t.F = F
    t.cof = cofactor(F)
    t.weights = vec8d(
        detJ0 * d[2], detJ0 * d[3], detJ0 * psi_JJ, detJ0 * TWO * d[0], detJ0 * a_nem, detJ0 * psi_J, detJ0, J
    )
    terms[e, g] = t


@wp.func
def mean_dilatation_moduli(terms: wp.array2d(dtype=GaussPointTerms), e: int, mat: MaterialParams) -> wp.vec2d:
    """(U'(Jbar), U''(Jbar) / V0) of element e with mean dilatation (MPa, MPa/um^3), else zeros."""
    if mat.mean_dilatation == 0:
        return wp.vec2d(ZERO, ZERO)
    V0 = ZERO
    v = ZERO
    for g in range(8):
        w = terms[e, g].weights
        V0 += w[6]
        v += w[6] * w[7]
    vol = volumetric_energy(v / V0, mat)
    return wp.vec2d(vol[1], vol[2] / V0)


@wp.func
def gauss_point_block(t: GaussPointTerms, gA: wp.vec3d, gB: wp.vec3d, n: wp.vec3d, U1: wp.float64) -> wp.mat33d:
    """One Gauss point's share of the stiffness block between two shape functions with rest
    gradients gA, gB (1/um), all but the mean dilatation's rank-one term (uN/um).

    With p = 2 F G, q = cof F G (the derivatives of I1 and J):
    psi_11 pA(x)pB + psi_1J (pA(x)qB + qA(x)pB) + psi_JJ qA(x)qB + (2 psi_1 GA.GB + a_nem GA.Q GB) I
    - psi_J skew(F (GA x GB)), with U'(Jbar) joining psi_J under mean dilatation;
    Q = 3/2 n(x)n - I/2: GA.Q GB = 3/2 (n.GA)(n.GB) - GA.GB/2.
    """
    return gauss_point_block_images(t.weights, t.F, gA, t.F @ gA, t.cof @ gA, gB, t.F @ gB, t.cof @ gB, n, U1)


@wp.func
def gauss_point_block_images(
    w: vec8d,
    F: wp.mat33d,
    gA: wp.vec3d,
    fA: wp.vec3d,
    qA: wp.vec3d,
    gB: wp.vec3d,
    fB: wp.vec3d,
    qB: wp.vec3d,
    n: wp.vec3d,
    U1: wp.float64,
) -> wp.mat33d:
    """gauss_point_block from the Gauss point's weights w and F, the gradients gA, gB and their
    images fA = F gA, qA = cof F gA (and fB, qB), for callers that reuse the images."""
    gAgB = wp.dot(gA, gB)
    identity_part = w[3] * gAgB + w[4] * (wp.float64(1.5) * wp.dot(n, gA) * wp.dot(n, gB) - HALF * gAgB)
    return (
        wp.outer(wp.float64(4.0) * w[0] * fA + TWO * w[1] * qA, fB)
        + wp.outer(TWO * w[1] * fA + w[2] * qA, qB)
        + identity_part * wp.identity(n=3, dtype=wp.float64)
        - (w[5] + w[6] * U1) * wp.skew(F @ wp.cross(gA, gB))
    )


@wp.func
def add_block_pair(
    values: wp.array(dtype=Any), element_blocks: wp.array2d(dtype=wp.int32), e: int, a: int, b: int, blk: wp.mat33d
):
    """Add block (a, b), a <= b, of element e to the block values and, for a < b, its transpose at
    (b, a): rounded once to the storage type (mat33d or mat33f), so the stored matrix is symmetric."""
    stored = type(values[0])(blk)
    wp.atomic_add(values, element_blocks[e, 8 * a + b], stored)
    if b > a:
        wp.atomic_add(values, element_blocks[e, 8 * b + a], wp.transpose(stored))


@wp.kernel(enable_backward=False)
def element_stiffness(
    # Model:
    director: wp.array(dtype=wp.vec3d),
    element_blocks: wp.array2d(dtype=wp.int32),
    # In:
    mat: MaterialParams,
    terms: wp.array2d(dtype=GaussPointTerms),
    # Out:
    values: wp.array(dtype=Any),
):
    """Add the stiffness block d^2 Pi_e / dx_a dx_b (uN/um) of node pair (a, b), a <= b, of element
    e, and its transpose, to the block values (mat33d, or mat33f for float32 storage: computed in
    float64, rounded once per block). One thread per (element, pair), from terms (gauss_point_terms).

    The block sums gauss_point_block over the Gauss points; with mean dilatation the element adds
    U''(Jbar) / V0 (dv/dx_a)(x)(dv/dx_b). element_blocks[e, 8 a + b] is the block index of (a, b).
    """
    tid = wp.tid()
    e = tid // 36
    pair = tid - 36 * e
    ab = upper_pair(pair)
    a = ab[0]
    b = ab[1]
    n = director[e]
    moduli = mean_dilatation_moduli(terms, e, mat)
    blk = wp.mat33d()
    GvA = wp.vec3d()
    GvB = wp.vec3d()
    for g in range(8):
        t = terms[e, g]
        xi = gauss_point(g)
        gA = t.shape_map @ shape_grad_ref(a, xi)
        gB = t.shape_map @ shape_grad_ref(b, xi)
        blk += gauss_point_block(t, gA, gB, n, moduli[0])
        GvA += t.weights[6] * (t.cof @ gA)
        GvB += t.weights[6] * (t.cof @ gB)
    blk += moduli[1] * wp.outer(GvA, GvB)
    add_block_pair(values, element_blocks, e, a, b, blk)


overload_block_types(element_stiffness, "values")


@wp.kernel(enable_backward=False)
def element_min_jacobian(
    # Model:
    rest: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    # State in:
    pos: wp.array(dtype=wp.vec3d),
    # Out:
    min_jacobian: wp.array(dtype=wp.float64),
):
    """Smallest J = det F over the Gauss points and corners of element e (dimensionless)."""
    e = wp.tid()
    X = load_nodes(rest, hexes, e)
    x = load_nodes(pos, hexes, e)
    jmin = wp.float64(1.0e300)
    for g in range(8):
        xi = gauss_point(g)
        jmin = wp.min(jmin, wp.determinant(reference_jacobian(x, xi)) / wp.determinant(reference_jacobian(X, xi)))
        c = hex_corner_sign(g)
        jmin = wp.min(jmin, wp.determinant(reference_jacobian(x, c)) / wp.determinant(reference_jacobian(X, c)))
    min_jacobian[e] = jmin


@wp.kernel(enable_backward=False)
def external_load(
    # Model:
    rest: wp.array(dtype=wp.vec3d),
    force: wp.array(dtype=wp.vec3d),
    # State in:
    pos: wp.array(dtype=wp.vec3d),
    # In:
    with_gradient: int,
    # Out:
    energy: wp.array(dtype=wp.float64),
    gradient: wp.array(dtype=wp.vec3d),
):
    """Potential of dead nodal loads, -f . (x - X) (pJ), and its gradient -f (uN), added to gradient."""
    i = wp.tid()
    f = force[i]
    energy[i] = -wp.dot(f, pos[i] - rest[i])
    if with_gradient != 0:
        gradient[i] = gradient[i] - f
