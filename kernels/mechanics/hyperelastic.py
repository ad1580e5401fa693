"""The LCE free-energy density (Model 1 of docs/physics.md) as pure Warp functions.

Per unit reference volume (MPa = pJ/um^3)::

    W = U(J) + W_iso(Ibar) + W_nem
    U(J)     = kappa/2 (ln J)^2          (volumetric = 0, the model)     or kappa/2 (J - 1)^2 (= 1)
    W_iso    = -mu (Im - 3)/2 ln((Im - Ibar)/(Im - 3))   (Gent; Im <= 0 selects neo-Hookean mu/2 (Ibar - 3))
    W_nem    = c_nem * m * (Q : E) = c_nem * m * (Q : C)/2          (Q traceless, so Q : I = 0)

with Ibar = J^(-2/3) I1, I1 = tr C, C = F^T F, c_nem = alpha * beta and m = 1 - s n_t the order
lost: n_c = 1 - n_t by isomerization and, with thermal actuation, s = S(T)/S(T0) < 1 by heating
(s = 1 at constant temperature, so m is the cis fraction n_c).
The sign makes loss of order contract the material along the director: a free cube relaxes to
E = -(c_nem n_c / (2 mu)) Q for small n_c.

The isochoric part is written as psi(I1, J) so that element code can assemble gradients and
Hessians from dI1/dF = 2F, dJ/dF = cof F and their second derivatives.
"""

import warp as wp

from ..common import HALF, INF, ONE, TEN_NINTHS, TWO_THIRDS, ZERO


@wp.struct
class MaterialParams:
    """Material constants as the kernels see them (MPa, dimensionless)."""

    kappa: wp.float64  # bulk modulus, MPa
    mu: wp.float64  # shear modulus, MPa
    Im: wp.float64  # Gent extensibility limit of Ibar; <= 0 means neo-Hookean (Im -> infinity)
    nematic: wp.float64  # alpha * beta, MPa: strain-order coupling per unit order lost
    order_scale: wp.float64  # thermal order S(T)/S(T0) of trans material (1 at the start temperature)
    volumetric: int  # 0: kappa/2 ln^2 J ; 1: kappa/2 (J - 1)^2
    mean_dilatation: int  # 1: U on the element's mean dilatation (locking-free); 0: U at each Gauss point


@wp.func
def volumetric_energy(J: wp.float64, mat: MaterialParams) -> wp.vec3d:
    """(U, dU/dJ, d2U/dJ2) of the volumetric energy, MPa. Requires J > 0."""
    if mat.volumetric == 0:
        lnJ = wp.log(J)
        return wp.vec3d(HALF * mat.kappa * lnJ * lnJ, mat.kappa * lnJ / J, mat.kappa * (ONE - lnJ) / (J * J))
    d = J - ONE
    return wp.vec3d(HALF * mat.kappa * d * d, mat.kappa * d, mat.kappa)


@wp.func
def isochoric_energy(I1: wp.float64, J: wp.float64, mat: MaterialParams) -> wp.float64:
    """W_iso(Ibar(I1, J)), MPa; +inf at or beyond the Gent limit."""
    ibar = wp.pow(J, -TWO_THIRDS) * I1
    if mat.Im <= ZERO:
        return HALF * mat.mu * (ibar - wp.float64(3.0))
    if ibar >= mat.Im:
        return INF
    im3 = mat.Im - wp.float64(3.0)
    return -HALF * mat.mu * im3 * wp.log((mat.Im - ibar) / im3)


@wp.func
def isochoric_derivatives(I1: wp.float64, J: wp.float64, mat: MaterialParams) -> wp.spatial_vectord:
    """(psi_1, psi_J, psi_11, psi_1J, psi_JJ, valid) of psi(I1, J) = W_iso(J^-2/3 I1).

    valid = 1 where Ibar < Im (Gent) else 0. Units MPa (per unit I1 / J powers).
    """
    t = wp.pow(J, -TWO_THIRDS)
    ibar = t * I1
    dW = HALF * mat.mu
    d2W = ZERO
    valid = ONE
    if mat.Im > ZERO:
        gap = mat.Im - ibar
        if gap <= ZERO:
            valid = ZERO
            gap = wp.float64(1.0e-300)
        c = HALF * mat.mu * (mat.Im - wp.float64(3.0))
        dW = c / gap
        d2W = c / (gap * gap)
    dIbar_dJ = -TWO_THIRDS * ibar / J
    psi_1 = dW * t
    psi_J = dW * dIbar_dJ
    psi_11 = d2W * t * t
    psi_1J = d2W * t * dIbar_dJ - dW * TWO_THIRDS * t / J
    psi_JJ = d2W * dIbar_dJ * dIbar_dJ + dW * TEN_NINTHS * ibar / (J * J)
    return wp.spatial_vectord(psi_1, psi_J, psi_11, psi_1J, psi_JJ, valid)


@wp.func
def nematic_tensor(director: wp.vec3d) -> wp.mat33d:
    """Q = 3/2 d (x) d - 1/2 I for a unit director d (traceless)."""
    return wp.float64(1.5) * wp.outer(director, director) - HALF * wp.identity(n=3, dtype=wp.float64)
