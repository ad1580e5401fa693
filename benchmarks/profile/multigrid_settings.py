"""The multigrid's settings on the peers' post (the peers/n10-plain cases): smoothing
degrees, coarsest size, stiffness storage and (CUDA) a block row per warp against PCG iterations
and solve time.

    python -m benchmarks.profile.multigrid_settings --device cuda

One post is small for a GPU: every kernel of a V-cycle is short, so the number of launches, not
the arithmetic, sets an iteration's time; this shows which settings trade iterations for launches
well there. Each row: median of --repeats solves from rest after a warm-up solve.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import warp as wp

from benchmarks.common import (
    EquilibriumSolver,
    SolverOptions,
    State,
    device_line,
    lcewarp_device,
    multigrid,
    print_table,
    setup,
)
from benchmarks.profile.newton import peers_case

SETTINGS = [  # (sweeps, coarse_sweeps, max_coarse_nodes, stiffness precision, CUDA row lanes)
    (3, 6, 120, "float64", False),
    (3, 6, 120, "float64", True),
    (3, 3, 120, "float64", True),
    (2, 4, 120, "float64", True),
    (2, 2, 120, "float64", True),
    (3, 6, 300, "float64", True),
    (3, 6, 120, "float32", True),
]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    base, _ = peers_case(device)
    model = base.model
    top = np.isclose(model.mesh.rest_positions[:, 2], model.mesh.rest_positions[:, 2].max())
    init = multigrid.MultigridPreconditioner.__init__
    rows = []
    default_lanes = lcewarp_device.LANES_MAX_ROWS
    for sweeps, coarse_sweeps, max_coarse, precision, lanes in SETTINGS:
        lcewarp_device.LANES_MAX_ROWS = default_lanes if lanes else 0

        def patched(self, solver, *args, _setting=(sweeps, coarse_sweeps, max_coarse), **kwargs):
            init(self, solver, sweeps=_setting[0], coarse_sweeps=_setting[1], max_coarse_nodes=_setting[2])

        multigrid.MultigridPreconditioner.__init__ = patched
        try:
            solver = EquilibriumSolver(model, SolverOptions(stiffness_precision=precision))
            times = []
            for k in range(a.repeats + 1):
                state = State(model)
                wp.synchronize_device(device)
                t0 = time.perf_counter()
                report = solver.solve(state)
                wp.synchronize_device(device)
                if k:
                    times.append(time.perf_counter() - t0)
            levels = solver.multigrid.level_sizes
        finally:
            multigrid.MultigridPreconditioner.__init__ = init
            lcewarp_device.LANES_MAX_ROWS = default_lanes
        rows.append(
            {
                "sweeps": f"{sweeps}/{coarse_sweeps}",
                "max coarse nodes": max_coarse,
                "stiffness": precision,
                "row lanes": "yes" if lanes else "no",
                "levels": "/".join(map(str, levels)),
                "newton/cg": f"{report.newton_iterations}/{report.cg_iterations}",
                "solve ms": f"{1e3 * statistics.median(times):.1f}",
                "tip ux um": f"{state.displacement(model)[top].mean(axis=0)[0]:.4f}",
            }
        )
    print_table("multigrid settings, the peers' post (n = 10, plain element), Newton from rest to 1e-6", rows)


if __name__ == "__main__":
    main()
