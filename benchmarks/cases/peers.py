"""lcewarp on the peers' problem: the same post, load and energy as the peer codes' benchmark
(README.md, "The peers' problem", for their published times and how to run their scripts).

The post of n x n x 5n voxels of 3 um, base clamped, a uniform body force along x
(3.4e7 * 10 / n N/m^3), Newton from rest to a relative residual of 1e-6. Two elements on the
peers' decoupled neo-Hookean energy: ``-plain``, their plain 2x2x2 integration (must give their
tip, 15.2246 um at n = 10: they all lock), and ``-locking-free``, lcewarp's default element (the
accurate answer at this resolution; the beam estimate is about 17.7 um). One timed call is one
solve from rest. Figure: the tip's mean x displacement and the Newton / PCG iterations.
"""

from __future__ import annotations

import functools

import warp as wp

from benchmarks.cases import Case, Timed
from benchmarks.common import EquilibriumSolver, SolverOptions, State, peer_post


def peer_case(device: str, n: int, locking_free: bool, preconditioner: str) -> Timed:
    model, top = peer_post(device, n, locking_free)
    solver = EquilibriumSolver(model, SolverOptions(preconditioner=preconditioner))
    state = State(model)
    last = {}

    def call():
        wp.copy(state.positions, model.rest_positions)
        last["report"] = solver.solve(state)

    def figure(seconds):
        r = last["report"]
        tip = state.displacement(model)[top].mean(axis=0)
        return f"tip ux {tip[0]:.4f} um, newton/cg {r.newton_iterations}/{r.cg_iterations}"

    return Timed(call, figure, f"{3 * model.node_count:,} DOFs, {preconditioner}")


def _case(n: int, locking_free: bool, preconditioner: str, sized_for: str = "cpu", repeat: int = 3) -> Case:
    element = "locking-free" if locking_free else "plain"
    return Case(
        f"peers/n{n}-{element}-{preconditioner}",
        f"one Newton solve from rest of the peers' post at n = {n}, {element} element, {preconditioner} PCG; "
        "figure: tip ux, iterations",
        functools.partial(peer_case, n=n, locking_free=locking_free, preconditioner=preconditioner),
        sized_for,
        repeat,
    )


CASES = [
    _case(10, False, "multigrid"),
    _case(10, False, "jacobi", "gpu"),
    _case(10, True, "multigrid"),
    _case(10, True, "jacobi", "gpu"),
    _case(40, False, "multigrid", "gpu", 1),
    _case(40, True, "multigrid", "gpu", 1),
]
