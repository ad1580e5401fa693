"""Where a Newton solve's time goes: exclusive wall time of each phase of EquilibriumSolver
(synchronized around every phase, so the sum is a little above an unprofiled solve).

    python -m benchmarks.profile.newton --device cuda [--case peers|warm]

peers: the peers' post from rest (the peers/n10-plain cases); warm: one 30x30x150 um
post (or --posts of them) re-solved after a small change of its cis field (the run's typical solve). Prints, per phase,
calls and milliseconds per solve (median of the repeats), and what is left outside the phases
(Python, host arithmetic, launches of the Newton loop itself). On CUDA it then prints each kernel's
activity time in one assembly, one V-cycle and one Hessian product, launched one by one.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import numpy as np
import warp as wp

from benchmarks.common import (
    EquilibriumSolver,
    Model,
    PhaseTimer,
    SolverOptions,
    State,
    device_line,
    lcewarp_device,
    peer_post,
    post_array_mesh,
    print_table,
    setup,
)

PHASES = (
    "load_norm",
    "energy_gradient",
    "assemble_hessian",
    "solve_linear",
    "dot",
    "_precondition",
    "_trial",
    "_line_search",
    "min_jacobian",
)


def instrument(solver, device) -> PhaseTimer:
    """Time the solver's phases (see PHASES)."""
    timer = PhaseTimer(device)
    for name in PHASES:
        timer.wrap(solver, name, name)
    return timer


def peers_case(device):
    model, _ = peer_post(device, 10, locking_free=False)
    solver = EquilibriumSolver(model)
    return solver, lambda: State(model)


def warm_case(device, posts: int = 1):
    mesh = post_array_mesh(posts)
    model = Model(mesh, device=device)
    solver = EquilibriumSolver(model, SolverOptions(rtol=1e-6))
    x = mesh.rest_positions
    cis = np.clip((x[:, 0] + 15.0) / 30.0, 0, 1) * 0.05  # a lit side: the post bends
    state = State(model, trans_fraction=1.0 - cis)
    solver.solve(state)
    shifted = 1.0 - 1.1 * cis  # the next step's small change

    def fresh():
        s = State(model, trans_fraction=shifted)
        wp.copy(s.positions, state.positions)
        return s

    return solver, fresh


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--case", default="peers", choices=["peers", "warm"])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--posts", type=int, default=1, help="warm: that many posts in one mesh (3 um voxels)")
    p.add_argument(
        "--no-lanes",
        action="store_true",
        help="CUDA: a thread per row everywhere (lcewarp.device.LANES_MAX_ROWS = 0), for an A/B of the row lanes",
    )
    a = p.parse_args()
    if a.no_lanes:
        lcewarp_device.LANES_MAX_ROWS = 0
    device = setup(a.device)
    print(device_line(device))
    solver, make_state = peers_case(device) if a.case == "peers" else warm_case(device, a.posts)
    solver.solve(make_state())  # compile, capture the PCG graphs
    plain = []
    for _ in range(a.repeats):
        s = make_state()
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        report = solver.solve(s)
        wp.synchronize_device(device)
        plain.append(time.perf_counter() - t0)
    totals = instrument(solver, device).totals
    walls = []
    per_run = []
    for _ in range(a.repeats):
        s = make_state()
        before = {k: list(v) for k, v in totals.items()}
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        solver.solve(s)
        wp.synchronize_device(device)
        walls.append(time.perf_counter() - t0)
        per_run.append(
            {k: (v[0] - before.get(k, [0, 0.0])[0], v[1] - before.get(k, [0, 0.0])[1]) for k, v in totals.items()}
        )
    k = int(np.argsort(walls)[len(walls) // 2])
    run = per_run[k]
    rows = [
        {"phase": name, "calls": c, "ms": f"{1e3 * s:.2f}", "% of profiled": f"{100 * s / walls[k]:.0f}"}
        for name, (c, s) in sorted(run.items(), key=lambda kv: -kv[1][1])
    ]
    outside = walls[k] - sum(s for _, s in run.values())
    rows.append(
        {
            "phase": "outside the phases",
            "calls": "",
            "ms": f"{1e3 * outside:.2f}",
            "% of profiled": f"{100 * outside / walls[k]:.0f}",
        }
    )
    print_table(
        f"{a.case}: {report.newton_iterations} Newton / {report.cg_iterations} PCG; unprofiled solve "
        f"{1e3 * statistics.median(plain):.1f} ms, profiled {1e3 * walls[k]:.1f} ms ({model_line(solver)})",
        rows,
    )
    if wp.get_device(device).is_cuda:
        kernel_table(solver, make_state(), device, a.repeats)


def kernel_table(solver, state, device, repeats: int) -> None:
    """CUDA activity time of each kernel of one stiffness assembly (with the multigrid refresh) and
    of one preconditioner application, launched one by one (median over repeats)."""
    r = wp.clone(solver.gradient)
    z = wp.zeros_like(r)
    parts = {
        "assemble_hessian": lambda: solver.assemble_hessian(state.positions, state.trans_fraction),
        "preconditioner (one V-cycle)": lambda: solver._precondition(r, z),
        "hessian_product": lambda: solver.hessian_product(r, z),
    }
    for part, fn in parts.items():
        fn()
        per_kernel, walls = defaultdict(list), []
        for _ in range(repeats):
            with wp.ScopedTimer(part, cuda_filter=wp.TIMING_ALL, synchronize=True, print=False) as t:
                fn()
            walls.append(t.elapsed)
            totals = defaultdict(lambda: [0, 0.0])
            for res in t.timing_results:
                totals[res.name][0] += 1
                totals[res.name][1] += res.elapsed
            for name, v in totals.items():
                per_kernel[name].append(v)
        rows = [
            {"kernel": name[:60], "launches": v[0][0], "ms": f"{statistics.median(x[1] for x in v):.4f}"}
            for name, v in sorted(per_kernel.items(), key=lambda kv: -statistics.median(x[1] for x in kv[1]))
        ]
        busy = sum(float(r["ms"]) for r in rows)
        print_table(f"{part}: wall {statistics.median(walls):.3f} ms, GPU activity {busy:.3f} ms", rows)


def model_line(solver) -> str:
    m = solver.model
    return f"{m.node_count} nodes, {m.element_count} hexes"


if __name__ == "__main__":
    main()
