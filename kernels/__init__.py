"""Warp kernels of lcewarp (installed as ``lcewarp.kernels``).

One physics term per module, module-level ``@wp.kernel`` / ``@wp.func`` only, so that Warp's
kernel cache (under the home directory) is reused across runs and CI clones:

- ``common``: scalar/vector types, hex8 shape functions and Gauss points.
- ``hyperelastic``: the LCE free-energy density (bulk ln^2 J, Gent, nematic coupling) and its
  invariant derivatives, as pure ``@wp.func``.
- ``hex8``: element loops: energy, forces (gradient), stiffness (Hessian) assembly, validity.
- ``linalg``: block-sparse (3x3 blocks, stored slot-major) matrix-vector product, block-Jacobi preconditioner and the
  device-side pieces of the preconditioned conjugate-gradient solve.
- ``coarsening``: the multigrid's first coarse operator assembled from the fine elements.
- ``stiffness_cpu``: the element stiffness one element per thread (the CPU's layout).

Units: micrometres, seconds, MPa (forces in uN, energies in pJ).
"""
