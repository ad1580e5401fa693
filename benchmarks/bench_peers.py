"""lcewarp on the peers' problem (../shared/peers/README.md), beside their published CPU times.

    python benchmarks/bench_peers.py --device cuda --n 10 --repeats 3

The post of n x n x 5n voxels of 3 um, base clamped, uniform body force along x
(3.4e7 * 10 / n N/m^3), Newton from rest to a relative residual of 1e-6. Two materials:
the peers' decoupled neo-Hookean with plain 2x2x2 integration (must give their tip, 15.2246 um
at n = 10: they all lock), and lcewarp's default locking-free element on the same neo-Hookean
energy (the accurate answer at this resolution; the beam estimate is ~17.7 um).
Prints one table and a RESULT line per case (the warm-up solve is excluded from the timing).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402
from common import device_line, print_table, setup  # noqa: E402

from lcewarp.geometry import build_hex_mesh, post_structure  # noqa: E402
from lcewarp.material import Material  # noqa: E402
from lcewarp.mechanics import EquilibriumSolver, SolverOptions  # noqa: E402
from lcewarp.model import Model  # noqa: E402
from lcewarp.state import State  # noqa: E402

PEER_CPU_SECONDS = {
    "torch-fem (CG+AMG)": 3.87,
    "jax-fem (PETSc LU)": 18.2,
    "warp.fem+scipy direct": 20.5,
    "scikit-fem (AMG-CG)": 22.3,
    "torch-fem (direct)": 20.9,
    "warp.fem (warp CG)": 272.0,
}


def case(device, n, locking_free, preconditioner, repeats):
    voxel = 3.0
    b = 3.4e7 * 10 / n * 1e-12  # N/m^3 -> uN/um^3
    mesh = build_hex_mesh([post_structure("square", n * voxel, 5 * n * voxel, voxel)])
    force = np.zeros((mesh.node_count, 3))
    np.add.at(force[:, 0], mesh.hexes.ravel(), b * voxel**3 / 8)
    material = Material(Im=math.inf, volumetric="quadratic", alpha_ratio=0.0, locking_free=locking_free)
    model = Model(mesh, material, device=device, external_force=force)
    solver = EquilibriumSolver(model, SolverOptions(preconditioner=preconditioner))
    times, report, tip = [], None, None
    top = np.isclose(mesh.rest_positions[:, 2], mesh.rest_positions[:, 2].max())
    for k in range(repeats + 1):
        state = State(model)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        report = solver.solve(state)
        wp.synchronize_device(device)
        if k > 0:
            times.append(time.perf_counter() - t0)
        tip = state.displacement(model)[top].mean(axis=0)
    return {
        "n": n,
        "element": "locking-free" if locking_free else "plain (as peers)",
        "preconditioner": preconditioner,
        "dofs": 3 * mesh.node_count,
        "newton/cg": f"{report.newton_iterations}/{report.cg_iterations}",
        "solve s": f"{statistics.median(times):.3f}",
        "tip ux um": f"{tip[0]:.4f}",
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--n", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--preconditioners", default="jacobi,multigrid")
    a = p.parse_args()
    device = setup(a.device)
    rows = [case(device, a.n, lf, pc, a.repeats) for lf in (False, True) for pc in a.preconditioners.split(",")]
    print(device_line(device))
    print_table(f"peer problem n = {a.n} (Newton from rest to 1e-6)", rows)
    print("\npeers' CPU times on the 2-core machine (../shared/peers/README.md), s per solve at n = 10:")
    for k, v in PEER_CPU_SECONDS.items():
        print(f"  {k}: {v}")
    for r in rows:
        print("RESULT " + json.dumps(r))


if __name__ == "__main__":
    main()
