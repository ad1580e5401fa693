"""Quasi-static mechanical equilibrium: minimize the total energy of the LCE body.

Light and chemistry change over seconds while elastic waves cross a post in nanoseconds, so every
time step solves for the minimum of the total potential with the constrained components held.

The method is a truncated Newton-Krylov minimizer:

- gradient and stiffness from the element kernels (``kernels/mechanics/hex8.py``), stiffness assembled into
  3x3 blocks on a fixed pattern (stored slot-major, lcewarp/topology.py);
- the Newton system solved by block-Jacobi PCG (``kernels/mechanics/linalg.py``) with an inexact-Newton
  forcing term; a direction of non-positive curvature (the Hessian can be indefinite under strong
  activation) stops PCG and the iterate so far, or the preconditioned gradient, is used;
- a backtracking line search on the energy that rejects any trial with an inverted element
  (J <= 0 at a Gauss point or a corner) or beyond the Gent limit (Armijo condition), with a
  watchdog (Chamberlain et al. 1982): a full step that raises the energy is taken tentatively
  and kept only if the next full step(s) end with sufficient decrease over the point it left,
  else the solve goes back there and backtracks. Large rotations make the linearized step
  stretch the material (on the peers' post the first full step raises the energy from 0 to
  +313 pJ, the next one lands near the minimum): the watchdog keeps Newton's fast convergence
  there, and the committed iterates still descend monotonically;
- if no step length is accepted, a Levenberg shift is added to the Hessian and the step retried;
- convergence when |P g| <= rtol |P g_load|, with g_load the gradient at the rest shape under the
  same activation and loads (the load that drives the deformation), so warm starts are judged by
  the same yardstick as cold ones.

A solve that does not converge raises :class:`EquilibriumError` and leaves the state as it was.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from lcewarp.device import HostGraph, launch, launch_element_groups, launch_rows
from lcewarp.kernels.mechanics import hex8, linalg, stiffness_cpu
from lcewarp.newton import NewtonSolve
from lcewarp.solver_options import EquilibriumError, SolveReport, SolverOptions

__all__ = ["EquilibriumError", "EquilibriumSolver", "SolveReport", "SolverOptions"]


# Elements from which the CPU's energy gradient runs by element groups from threads: below, the
# 16 launches and 8 thread hand-offs cost more than they save (one post, 5,000 hexes: 4.8 ms on
# one launch, 8.6 ms by groups; 400 posts at 6 um, 250,000 hexes: 210 -> 131 ms on 2 cores).
THREADED_GRADIENT_ELEMENTS = 50_000
GRADIENT_CHUNK = 2048  # elements of a group per thread, at least


class EquilibriumSolver:
    """Owns the scratch arrays of the mechanics solve for one model."""

    def __init__(self, model, options: SolverOptions | None = None):
        self.model = model
        self.options = options or SolverOptions()
        n, e = model.node_count, model.element_count
        with wp.ScopedDevice(model.device):
            vec = lambda: wp.zeros(n, dtype=wp.vec3d)  # noqa: E731
            self.gradient, self.trial_gradient, self.trial = vec(), vec(), vec()
            self._saved_positions, self._saved_gradient = vec(), vec()
            self.rhs, self.direction = vec(), vec()
            self.cg_r, self.cg_z, self.cg_p, self.cg_q = vec(), vec(), vec(), vec()
            self.element_energy = wp.zeros(e, dtype=wp.float64)
            self.node_energy = wp.zeros(n, dtype=wp.float64)
            self.invalid = wp.zeros(1, dtype=wp.int32)
            self.values = wp.zeros(model.block_count, dtype=self.options.block_dtype)
            self.block_inverse = wp.zeros(n, dtype=wp.mat33d)
            self.shift = wp.zeros(1, dtype=wp.float64)
            self.min_jacobian_per_element = wp.zeros(e, dtype=wp.float64)
            scalar = lambda: wp.zeros(1, dtype=wp.float64)  # noqa: E731
            self.rz, self.rz_new, self.rr, self.pq, self.tol2 = scalar(), scalar(), scalar(), scalar(), scalar()
            self.counters = wp.zeros(4, dtype=wp.int32)
            self.cg_rel_tol = scalar()
            self.dot_result = scalar()
            self.energy_sum = scalar()
        # Per-solver copy of the kernel constants: the thermal order scale changes with temperature.
        self.material_params = model.material.kernel_params()
        # Kinematics and energy derivatives per Gauss point, computed once per assembly for the
        # stiffness kernel's 36 node-pair threads per element.
        self.gauss_terms = wp.zeros((e, 8), dtype=hex8.GaussPointTerms, device=model.device)
        self._use_graph = wp.get_device(model.device).is_cuda
        self._pcg_graphs = {}
        self._host_graphs = {}  # the CPU's recorded PCG iteration, by preconditioner (see _pcg_loop)
        self._multigrid = None
        self._jacobi_only = False
        # The assembled stiffness may direct the next Newton step (tangent = "reuse"): assembled
        # without a Levenberg shift and not yet found wanting.
        self.tangent_kept = False
        self.preconditioner_fallbacks = 0
        voxel = float(np.max(model.mesh.voxel_sizes))
        # Round-off noise of the total energy (pJ): deformation gradients come from absolute
        # coordinates, so each carries ~eps * extent / voxel of error, times the stiffest modulus
        # that multiplies it (mu, the nematic coupling) and the volume.
        extent = max(float(np.abs(model.mesh.rest_positions).max()), voxel)
        volume = float(np.sum(model.mesh.voxel_sizes[model.mesh.structure_of_element] ** 3))
        modulus = model.material.mu + model.material.alpha * model.material.beta
        self.energy_noise = 100 * np.finfo(np.float64).eps * modulus * volume * extent / voxel
        force_unit = model.material.mu * voxel**2
        # Below this |g| (uN) the configuration is an equilibrium whatever the load (round-off floor).
        self.absolute_tolerance = 1e-11 * force_unit * math.sqrt(max(model.free_dof_count, 1))

    @property
    def order_scale(self) -> float:
        """Thermal order S(T)/S(T0) of trans material used by the nematic coupling (1: none)."""
        return float(self.material_params.order_scale)

    @order_scale.setter
    def order_scale(self, value: float) -> None:
        self.material_params.order_scale = wp.float64(value)

    # ---- energy, gradient, Hessian -------------------------------------------------------
    def energy_gradient(self, positions, trans_fraction, gradient=None) -> tuple[float, bool]:
        """Total energy (pJ) at ``positions``; fills ``gradient`` (projected on free components)
        if given. Returns (energy, valid); valid is False for an inverted or over-stretched element."""
        m = self.model
        with_grad = 1 if gradient is not None else 0
        grad = gradient if gradient is not None else self.trial_gradient
        if with_grad:
            grad.zero_()
        self.invalid.zero_()
        args = [m.rest_positions, m.hexes, m.director, positions, trans_fraction, self.material_params, with_grad]
        outputs = [self.element_energy, grad, self.invalid]

        if wp.get_device(m.device).is_cuda or m.element_count < THREADED_GRADIENT_ELEMENTS:
            wp.launch(
                hex8.element_energy_gradient,
                dim=m.element_count,
                inputs=[m.elements] + args,
                outputs=outputs,
                device=m.device,
            )
        else:
            launch_element_groups(
                hex8.element_energy_gradient, m.element_groups, args, outputs, m.device, GRADIENT_CHUNK
            )
        energy = wp.utils.array_sum(self.element_energy)
        if m.external_force is not None:
            wp.launch(
                hex8.external_load,
                dim=m.node_count,
                inputs=[m.rest_positions, m.external_force, positions, with_grad],
                outputs=[self.node_energy, grad],
                device=m.device,
            )
            energy += wp.utils.array_sum(self.node_energy)
        if with_grad:
            wp.launch(linalg.project_free, dim=m.node_count, inputs=[m.fixed], outputs=[grad], device=m.device)
        valid = int(self.invalid.numpy()[0]) == 0 and math.isfinite(energy)
        return energy, valid

    def _assemble_values(self, positions, trans_fraction) -> None:
        """Stiffness blocks at ``positions`` into ``self.values`` (nothing else)."""
        m = self.model
        self.values.zero_()
        # The Gauss point terms are independent: one launch on CUDA, one per core on the CPU.
        launch_rows(
            hex8.gauss_point_terms,
            m.element_count * 8,
            [m.rest_positions, m.hexes, positions, trans_fraction, self.material_params],
            [self.gauss_terms],
            m.device,
            min_rows=2048,
        )
        if wp.get_device(m.device).is_cuda:
            # 36 threads per element (one per block pair).
            wp.launch(
                hex8.element_stiffness,
                dim=m.element_count * 36,
                inputs=[m.director, m.element_blocks, self.material_params, self.gauss_terms],
                outputs=[self.values],
                device=m.device,
            )
            return
        # On the CPU one thread per element, which computes each Gauss point's shape gradients once
        # instead of once per block (1.6x faster on one post), and one launch per core from threads
        # by groups of elements that share no node, whose blocks are distinct, so that the threads'
        # adds never meet.
        launch_element_groups(
            stiffness_cpu.element_stiffness_per_element,
            m.element_groups,
            [m.director, m.element_blocks, self.material_params, self.gauss_terms],
            [self.values],
            m.device,
            64,
        )

    def assemble_hessian(self, positions, trans_fraction) -> None:
        """Stiffness blocks at ``positions`` into ``self.values``, the multigrid's coarse operators
        (if built) and the block-Jacobi inverse."""
        self._assemble_values(positions, trans_fraction)
        if self._multigrid is not None:
            self._multigrid.refresh()
        self._update_preconditioner()
        self.tangent_kept = self.options.tangent == "reuse"

    def forget_tangent(self) -> None:
        """The next Newton step assembles the stiffness afresh (tangent = "reuse")."""
        self.tangent_kept = False

    def _update_preconditioner(self) -> None:
        m = self.model
        wp.launch(
            linalg.block_jacobi_inverse,
            dim=m.node_count,
            inputs=[self.values, m.diag_index, m.fixed, self.shift],
            outputs=[self.block_inverse],
            device=m.device,
        )

    def hessian_product(self, x, y) -> None:
        """y = P (H + shift) x with the last assembled Hessian."""
        m = self.model
        launch_rows(
            linalg.bsr_mv_free,
            m.node_count,
            [m.row_length, m.columns, self.values, x, m.fixed, self.shift],
            [y],
            m.device,
            lanes=linalg.bsr_mv_free_lanes,
        )

    def min_jacobian(self, positions) -> float:
        """Smallest det F over every element's Gauss points and corners."""
        m = self.model
        wp.launch(
            hex8.element_min_jacobian,
            dim=m.element_count,
            inputs=[m.rest_positions, m.hexes, positions],
            outputs=[self.min_jacobian_per_element],
            device=m.device,
        )
        return float(self.min_jacobian_per_element.numpy().min())

    # ---- linear solve ----------------------------------------------------------------------
    def _dot(self, a, b, out) -> None:
        """out[0] = a . b on the device, without allocating (safe inside a captured graph)."""
        wp.launch(linalg.zero_scalar, dim=1, outputs=[out], device=self.model.device)
        self._dot_add(a, b, out)

    def _dot_add(self, a, b, out) -> None:
        """out[0] += a . b (the PCG loop's sums, zeroed by its bookkeeping kernels)."""
        self._reduce(linalg.dot_tiled, linalg.dot_serial, [a, b], [out])

    def _reduce(self, tiled, serial, inputs, outputs) -> None:
        """A sum over the nodes: block-wide tile reductions on CUDA (one atomic per block), a serial
        launch on the CPU (deterministic order)."""
        m = self.model
        count = inputs[0].shape[0]  # the fine level's nodes, or a coarse level's (the smoother bounds)
        if self._use_graph:
            blocks = (count + linalg.DOT_BLOCK - 1) // linalg.DOT_BLOCK
            wp.launch(
                tiled,
                dim=blocks * linalg.DOT_BLOCK,
                inputs=inputs,
                outputs=outputs,
                block_dim=linalg.DOT_BLOCK,
                device=m.device,
            )
        else:
            launch(serial, count, inputs, outputs, m.device)

    def dot(self, a, b) -> float:
        """a . b as a Python float (synchronizes)."""
        self._dot(a, b, self.dot_result)
        return float(self.dot_result.numpy()[0])

    @property
    def multigrid(self):
        """The V-cycle preconditioner, or None for block Jacobi.

        Built on first use from the stiffness of the dark body at rest, whatever the state then:
        the parts of the hierarchy that are not refreshed per assembly (coarsest inverses, smoother
        bounds) must not depend on the run's history, so that a resumed run repeats an
        uninterrupted one exactly.
        """
        if self._multigrid is None and self.options.preconditioner == "multigrid":
            from lcewarp.multigrid import MultigridPreconditioner

            m = self.model
            current, shift = wp.clone(self.values), wp.clone(self.shift)
            self.shift.zero_()
            self._assemble_values(m.rest_positions, wp.full(m.node_count, 1.0, dtype=wp.float64, device=m.device))
            self._update_preconditioner()
            try:
                self._multigrid = MultigridPreconditioner(self)
            except ValueError:  # not a voxel mesh: block Jacobi it is
                self.options.preconditioner = "jacobi"
            wp.copy(self.values, current)
            wp.copy(self.shift, shift)
            if self._multigrid is not None:
                self._multigrid.refresh()
            self._update_preconditioner()
        return self._multigrid

    def _precondition(self, r, z) -> None:
        mg = None if self._jacobi_only else self.multigrid
        if mg is not None:
            mg.apply(r, z)
        else:
            launch(linalg.apply_block_diagonal, self.model.node_count, [self.block_inverse, r], [z], self.model.device)

    def _pcg_iteration(self):
        self.hessian_product(self.cg_p, self.cg_q)
        self._dot_add(self.cg_p, self.cg_q, self.pq)
        n, dev = self.model.node_count, self.model.device
        launch_rows(linalg.pcg_update_xr, n, [self.rz, self.pq, self.cg_p, self.cg_q], [self.direction, self.cg_r], dev)
        self._precondition(self.cg_r, self.cg_z)
        self._reduce(
            linalg.residual_dots_tiled, linalg.residual_dots_serial, [self.cg_r, self.cg_z], [self.rz_new, self.rr]
        )
        launch_rows(linalg.pcg_update_p, n, [self.rz, self.rz_new, self.pq, self.cg_z], [self.cg_p], dev)
        launch(linalg.pcg_advance, 1, [self.rz, self.rz_new, self.rr, self.pq, self.tol2], [self.counters], dev)

    def solve_linear(self, rhs, rel_tol: float) -> tuple[int, bool]:
        """Approximately solve P (H + shift) d = rhs into ``self.direction`` by block-Jacobi PCG.

        ``rhs`` must be ``self.rhs`` (the captured graph reads that buffer). Returns
        (iterations, negative_curvature). On non-positive curvature at the first iteration the
        direction is the preconditioned right-hand side M^-1 rhs. On CUDA the whole PCG loop is one
        CUDA graph with a device-side while node: no host round trip per iteration.
        """
        assert rhs is self.rhs
        iterations, breakdown = self._run_pcg(rel_tol)
        if breakdown == 2 and self.multigrid is not None and not self._jacobi_only:
            # r.M^-1 r <= 0: the V-cycle lost definiteness (a coarsest-level inverse or a smoother
            # bound that no longer fits the stiffness): redo this solve with block Jacobi.
            self.preconditioner_fallbacks += 1
            self._jacobi_only = True
            try:
                extra, breakdown = self._run_pcg(rel_tol)
            finally:
                self._jacobi_only = False
            iterations += extra
        negative = breakdown != 0
        if negative and iterations == 0:
            wp.copy(self.direction, self.cg_p)  # p = z0 = M^-1 rhs
        return iterations, bool(negative)

    def _run_pcg(self, rel_tol: float) -> tuple[int, int]:
        """(iterations, breakdown): breakdown 0 none, 1 non-positive curvature, 2 indefinite preconditioner."""
        self.cg_rel_tol.fill_(float(rel_tol))
        key = "jacobi" if self._jacobi_only or self.multigrid is None else "multigrid"
        if self._use_graph:
            if key not in self._pcg_graphs:
                with wp.ScopedCapture(device=self.model.device, force_module_load=False) as capture:
                    self._pcg_loop()
                self._pcg_graphs[key] = capture.graph
            wp.capture_launch(self._pcg_graphs[key])
        else:
            self._pcg_loop(key)
        iterations, breakdown = (int(v) for v in self.counters.numpy()[1:3])
        return iterations, breakdown

    def _pcg_loop(self, host_key: str | None = None) -> None:
        """The PCG loop; the iterations run as a CUDA while node when captured, and on the CPU
        (host_key given) as a HostGraph of the iteration, recorded on the first solve."""
        m = self.model
        rhs = self.rhs
        wp.launch(linalg.pcg_init, dim=m.node_count, inputs=[rhs], outputs=[self.direction, self.cg_r], device=m.device)
        self._precondition(self.cg_r, self.cg_z)
        wp.launch(linalg.copy_vec3, dim=m.node_count, inputs=[self.cg_z], outputs=[self.cg_p], device=m.device)
        self._dot(self.cg_r, self.cg_z, self.rz)
        self._dot(self.cg_r, self.cg_r, self.rr)
        wp.launch(
            linalg.pcg_set_tolerance,
            dim=1,
            inputs=[self.rz, self.rr, self.cg_rel_tol, int(self.options.cg_max_iter)],
            outputs=[self.tol2, self.counters, self.pq, self.rz_new],
            device=m.device,
        )
        if host_key is None:
            wp.capture_while(self.counters, self._pcg_iteration)
            return
        running = self.counters.numpy()  # a view of the device array on the CPU
        graph = self._host_graphs.get(host_key)
        while running[0]:
            if graph is None:
                graph = self._host_graphs[host_key] = HostGraph.capture(self._pcg_iteration)
            else:
                graph.replay()

    # ---- Newton ---------------------------------------------------------------------------
    def load_norm(self, trans_fraction) -> float:
        """|P g| at the rest shape: the force that activation and loads exert before any motion, uN."""
        self.energy_gradient(self.model.rest_positions, trans_fraction, self.trial_gradient)
        return math.sqrt(self.dot(self.trial_gradient, self.trial_gradient))

    def solve(self, state, guess=None) -> SolveReport:
        """Move ``state.positions`` to the equilibrium for ``state.trans_fraction`` (warm start).

        guess: optional other start (vec3d array, e.g. the shape extrapolated from earlier steps);
        Newton starts from it instead of the state's positions if it is admissible and its energy
        is lower. Raises EquilibriumError (state unchanged) if it does not converge.
        """
        return NewtonSolve(self, state).run(guess)

    def _mean_diagonal(self) -> float:
        d = self.values.numpy()[self.model.diag_index.numpy()]
        return float(np.mean(np.abs(np.trace(d, axis1=1, axis2=2))) / 3.0)

    def _trial(self, x, tf, alpha: float) -> tuple[float, bool]:
        """self.trial = x + alpha direction; its (energy, valid), its gradient in self.trial_gradient."""
        m = self.model
        wp.launch(
            linalg.axpy_to, dim=m.node_count, inputs=[x, alpha, self.direction], outputs=[self.trial], device=m.device
        )
        return self.energy_gradient(self.trial, tf, self.trial_gradient)

    def _line_search(self, x, tf, energy: float, gnorm: float, slope: float, tentative: bool = False):
        """Backtracking on the energy from step 1; returns (alpha, energy, tentative) or None.

        Accepts Armijo decrease, or, when the predicted decrease is below the energy's round-off
        noise (near the solution), a trial that lowers the force residual without raising the
        energy beyond that noise. With ``tentative``, an admissible full step without sufficient
        decrease is returned as tentative (the caller's watchdog decides) instead of halved.
        """
        opt = self.options
        alpha = 1.0
        roundoff = max(1e-13 * abs(energy), self.energy_noise)
        for _ in range(opt.max_halvings):
            trial_energy, valid = self._trial(x, tf, alpha)
            if valid:
                if trial_energy <= energy + opt.armijo * alpha * slope:
                    return alpha, trial_energy, False
                if trial_energy <= energy + roundoff and abs(alpha * slope) <= roundoff:
                    trial_g = math.sqrt(self.dot(self.trial_gradient, self.trial_gradient))
                    if trial_g < gnorm:
                        return alpha, trial_energy, False
                if tentative and alpha == 1.0:
                    return alpha, trial_energy, True
            alpha *= 0.5
        return None
