"""Element loops on trilinear hexahedra: energy, forces and stiffness of the LCE model.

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
``trans`` (N,) trans fraction n_t (the cis fraction n_c = 1 - n_t drives the coupling), ``fixed`` (N,) vec3d with 1 on constrained components.
"""

from typing import Any

import warp as wp

from .common import (
    HALF,
    ONE,
    TWO,
    ZERO,
    cofactor,
    gauss_point,
    hex_corner_sign,
    mat83d,
    mat243d,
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
    rest: wp.array(dtype=wp.vec3d),
    pos: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    director: wp.array(dtype=wp.vec3d),
    trans: wp.array(dtype=wp.float64),
    mat: MaterialParams,
    with_gradient: int,
    energy: wp.array(dtype=wp.float64),
    gradient: wp.array(dtype=wp.vec3d),
    invalid: wp.array(dtype=wp.int32),
):
    """Element energy (pJ) into energy[e]; if with_gradient, add dPi_e/dx (uN) into gradient.

    An element that is inverted (J <= 0 at a Gauss point or corner), or beyond the Gent limit,
    gets energy 0 and increments invalid[0]: the caller must reject that configuration.
    """
    e = wp.tid()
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


@wp.kernel(enable_backward=False)
def element_dilatation(
    rest: wp.array(dtype=wp.vec3d),
    pos: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    mat: MaterialParams,
    volume_gradient: wp.array2d(dtype=wp.vec3d),
    volumetric: wp.array(dtype=wp.vec2d),
):
    """Mean-dilatation terms of element e, once per element for the 8 row threads of
    element_hessian: volume_gradient[e, b] = d v_e / d x_b (um^2) and volumetric[e] =
    (U'(v/V0), U''(v/V0) / V0) (MPa, MPa/um^3)."""
    e = wp.tid()
    X = load_nodes(rest, hexes, e)
    x = load_nodes(pos, hexes, e)
    Gv = mat83d()
    V0 = ZERO
    v = ZERO
    for g in range(8):
        xi = gauss_point(g)
        detJ0, Jt, F = gauss_kinematics(X, x, xi)
        cofF = cofactor(F)
        V0 += detJ0
        v += detJ0 * wp.determinant(F)
        for b in range(8):
            Gv[b] = Gv[b] + detJ0 * (cofF @ (Jt @ shape_grad_ref(b, xi)))
    for b in range(8):
        volume_gradient[e, b] = Gv[b]
    vol = volumetric_energy(v / V0, mat)
    volumetric[e] = wp.vec2d(vol[1], vol[2] / V0)


@wp.kernel(enable_backward=False)
def element_hessian(
    rest: wp.array(dtype=wp.vec3d),
    pos: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
    director: wp.array(dtype=wp.vec3d),
    trans: wp.array(dtype=wp.float64),
    mat: MaterialParams,
    element_blocks: wp.array2d(dtype=wp.int32),
    volume_gradient: wp.array2d(dtype=wp.vec3d),
    volumetric: wp.array(dtype=wp.vec2d),
    values: wp.array(dtype=Any),
):
    """Add the stiffness blocks d^2 Pi_e / dx_a dx_b (uN/um) of row a of element e to the block
    values (mat33d, or mat33f for float32 storage: computed in float64, rounded once per element).

    One thread per (element, local row a); it computes blocks b >= a and also writes their
    transposes, so each element's 8x8 block matrix is written exactly once and stays symmetric.
    With mean dilatation, volume_gradient and volumetric come from element_dilatation (else unused).
    element_blocks[e, 8 a + b] is the block index of (node a, node b) of element e.
    """
    tid = wp.tid()
    e = tid // 8
    a = tid - 8 * e
    X = load_nodes(rest, hexes, e)
    x = load_nodes(pos, hexes, e)
    nt = load_scalars(trans, hexes, e)
    Q = nematic_tensor(director[e])

    U1 = ZERO
    U2V0 = ZERO
    if mat.mean_dilatation != 0:
        u = volumetric[e]
        U1 = u[0]
        U2V0 = u[1]

    acc = mat243d()
    for g in range(8):
        xi = gauss_point(g)
        detJ0, Jt, F = gauss_kinematics(X, x, xi)
        J = wp.determinant(F)
        cofF = cofactor(F)
        I1 = wp.ddot(F, F)
        d = isochoric_derivatives(I1, J, mat)
        psi_J = d[1]
        psi_JJ = d[4]
        if mat.mean_dilatation != 0:
            psi_J += U1
        else:
            vol_g = volumetric_energy(J, mat)
            psi_J += vol_g[1]
            psi_JJ += vol_g[2]
        a_nem = mat.nematic * (ONE - mat.order_scale * interpolate(nt, xi))
        gA = Jt @ shape_grad_ref(a, xi)
        pA = TWO * (F @ gA)
        qA = cofF @ gA
        # Block (a, b) = d2 pA(x)pB + d3 (pA(x)qB + qA(x)pB) + psi_JJ qA(x)qB + identity and skew
        # parts (p = 2 F g, q = cof F g); the row-a factors are gathered (and scaled by det J0) once
        # so each block b costs two outer products, one dot and one cross.
        uA = (TWO * detJ0) * (d[2] * pA + d[3] * qA)  # times F gB = pB / 2
        vA = detJ0 * (d[3] * pA + psi_JJ * qA)
        hA = detJ0 * (TWO * d[0] * gA + a_nem * (Q @ gA))
        Fs = (detJ0 * psi_J) * F
        for b in range(8):
            if b >= a:
                gB = Jt @ shape_grad_ref(b, xi)
                qB = cofF @ gB
                blk = (
                    wp.outer(uA, F @ gB)
                    + wp.outer(vA, qB)
                    + wp.dot(hA, gB) * wp.identity(n=3, dtype=wp.float64)
                    - wp.skew(Fs @ wp.cross(gA, gB))
                )
                for i in range(3):
                    for j in range(3):
                        acc[3 * b + i, j] += blk[i, j]

    for b in range(8):
        if b >= a:
            blk = wp.mat33d()
            for i in range(3):
                for j in range(3):
                    blk[i, j] = acc[3 * b + i, j]
            if mat.mean_dilatation != 0:
                blk += U2V0 * wp.outer(volume_gradient[e, a], volume_gradient[e, b])
            stored = type(values[0])(blk)
            wp.atomic_add(values, element_blocks[e, 8 * a + b], stored)
            if b > a:
                wp.atomic_add(values, element_blocks[e, 8 * b + a], wp.transpose(stored))


@wp.kernel(enable_backward=False)
def element_min_jacobian(
    rest: wp.array(dtype=wp.vec3d),
    pos: wp.array(dtype=wp.vec3d),
    hexes: wp.array2d(dtype=wp.int32),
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
    rest: wp.array(dtype=wp.vec3d),
    pos: wp.array(dtype=wp.vec3d),
    force: wp.array(dtype=wp.vec3d),
    energy: wp.array(dtype=wp.float64),
    gradient: wp.array(dtype=wp.vec3d),
    with_gradient: int,
):
    """Potential of dead nodal loads, -f . (x - X) (pJ), and its gradient -f (uN)."""
    i = wp.tid()
    f = force[i]
    energy[i] = -wp.dot(f, pos[i] - rest[i])
    if with_gradient != 0:
        gradient[i] = gradient[i] - f
