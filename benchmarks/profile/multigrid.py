"""Where a multigrid PCG iteration spends its GPU time: per-kernel CUDA activity of V-cycles.

    python -m benchmarks.profile.multigrid --device cuda --posts 1 16

Builds the 30x30x150 um post model of the mechanics cases, assembles the stiffness of an
activated state, then times (a) one V-cycle, launched kernel by kernel, per kernel with Warp's
CUDA activity timing, (b) the block sparse matrix-vector product, and (c) a whole PCG solve
through the captured graph for both preconditioners (iterations, ms per iteration).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from benchmarks.common import (
    EquilibriumSolver,
    Model,
    SolverOptions,
    State,
    activation,
    device_line,
    post_array_mesh,
    setup,
)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, nargs="+", default=[1])
    p.add_argument("--cycles", type=int, default=20)
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    for posts in a.posts:
        mesh = post_array_mesh(posts)
        model = Model(mesh, device=device)
        state = State(model, trans_fraction=activation(mesh, 0.3))
        solvers = {pc: EquilibriumSolver(model, SolverOptions(preconditioner=pc)) for pc in ("jacobi", "multigrid")}
        for s in solvers.values():
            s.assemble_hessian(state.positions, state.trans_fraction)
        mg_solver = solvers["multigrid"]
        mg = mg_solver.multigrid
        rng = np.random.default_rng(0)
        r = wp.array(rng.standard_normal((model.node_count, 3)) * (1 - model.fixed_mask), dtype=wp.vec3d, device=device)
        z = wp.zeros_like(r)
        mg.apply(r, z)
        wp.synchronize_device(device)
        print(f"\n{posts} posts: levels {mg.level_sizes}, coarsest dense size {mg.dense_inverse.shape}")
        if wp.get_device(device).is_cuda:
            with wp.ScopedTimer("v-cycles", cuda_filter=wp.TIMING_KERNEL, synchronize=True, print=False) as t:
                for _ in range(a.cycles):
                    mg.apply(r, z)
            totals = {}
            for res in t.timing_results:
                totals[res.name] = totals.get(res.name, 0.0) + res.elapsed
            print(f"V-cycle wall {t.elapsed / a.cycles:.3f} ms, kernel time per V-cycle by kernel (ms):")
            for name, ms in sorted(totals.items(), key=lambda kv: -kv[1]):
                print(f"  {ms / a.cycles:9.4f}  {name}")
        for pc, s in solvers.items():
            s.rhs.assign(r)
            s.solve_linear(s.rhs, 1e-3)  # capture
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            its, _ = s.solve_linear(s.rhs, 1e-6)
            wp.synchronize_device(device)
            dt = time.perf_counter() - t0
            print(f"PCG {pc:9s}: {its} iterations, {1e3 * dt:.1f} ms, {1e3 * dt / max(its, 1):.3f} ms per iteration")


if __name__ == "__main__":
    main()
