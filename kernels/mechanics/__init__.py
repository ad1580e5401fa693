"""Kernels of the quasi-static mechanics, launched by lcewarp/mechanics.py (EquilibriumSolver) and
lcewarp/multigrid.py (MultigridPreconditioner):

- ``hyperelastic``: the LCE free-energy density (bulk ln^2 J, Gent, nematic coupling) and its
  invariant derivatives, as pure ``@wp.func``; MaterialParams (lcewarp/material.py builds it).
- ``hex8``: element loops: energy, forces (gradient), stiffness (Hessian) assembly, validity.
- ``stiffness_cpu``: the element stiffness one element per thread (the CPU's layout).
- ``linalg``: the block-sparse (3x3 blocks, slot-major) matrix-vector product, the block-Jacobi
  preconditioner and the device-side pieces of the preconditioned conjugate-gradient solve.
- ``multigrid``: the V-cycle's transfers, smoother, coarsest solve and Galerkin coarse operators.
- ``coarsening``: the multigrid's first coarse operator assembled from the fine elements.

Units: micrometres, seconds, MPa (forces in uN, energies in pJ).
"""
