"""Array benchmark: wall time per time step and per simulated second for arrays of posts, split
into light, chemistry and mechanics.

    python benchmarks/bench_arrays.py --device cuda --posts 1 16 100 400 1000

Each case is a scene run the way ``lcewarp run`` runs it (lcewarp.runner.build: one mesh, one
BVH, one equilibrium solve per step for all posts): a rows x cols square array (the most nearly
square factorization of the post count, row-major) of z-aligned circular posts, 30 um diameter,
150 um tall, 75 um apart, 3 um voxels (the study's resolution), lit along the rows (+x) by the
+-1 deg lamp pair at 42 mW/cm^2, dt = 1 s, split coupling. After ``--warmup`` untimed steps
(kernel loading, the cold first solve), ``--steps`` steps are timed: the whole step, and inside
it the light update (attenuation, BVH refit, ray march, intensity), the isomerization update and
the equilibrium solve, each wrapped in a device-synchronizing timer (wp.ScopedTimer with
synchronize=True), so "other" is what the step does besides them (sub-step bookkeeping, copies).
The synchronization adds a few launches' latency per stage; the step total is also timed without
the stage timers, to show that cost.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402
from common import device_line, print_table, setup  # noqa: E402

from lcewarp.runner import build  # noqa: E402
from lcewarp.scene import SimulationSection, load_scene  # noqa: E402
from lcewarp.state import State  # noqa: E402


def lattice(posts: int) -> tuple[int, int]:
    """(rows, cols) with rows * cols = posts and rows the largest divisor <= sqrt(posts)."""
    rows = max(d for d in range(1, int(np.sqrt(posts)) + 1) if posts % d == 0)
    return rows, posts // rows


def array_scene(posts: int, a) -> dict:
    rows, cols = lattice(posts)
    return {
        "simulation": {
            "name": f"bench-{posts}",
            "duration": (a.warmup + 2 * a.steps + 1) * a.dt,
            "dt": a.dt,
            "voxel": a.voxel,
            "coupling": a.coupling,
            "rtol": a.rtol,
            "stiffness_precision": a.stiffness_precision,
            "light_transport": a.light_transport,
        },
        "structures": [
            {
                "type": "array",
                "layout": "square",
                "rows": rows,
                "cols": cols,
                "spacing": a.spacing,
                "post": {"shape": "circle", "size": a.size, "height": a.height},
            }
        ],
        "lights": [{"direction": [1.0, 0.0, 0.0], "intensity": a.intensity, "lamp_pair": True, "half_angle": 1.0}],
        "output": {"frame_every": a.dt, "usd": False, "xdmf": False, "plots": False},
    }


def _instrument(obj, name: str, stage: str, totals: dict) -> None:
    """Replace obj.name by a wrapper adding its synchronized wall time (s) to totals[stage]."""
    inner = getattr(obj, name)

    def timed(*args, **kwargs):
        with wp.ScopedTimer(stage, print=False, synchronize=True) as timer:
            out = inner(*args, **kwargs)
        totals[stage] += timer.elapsed / 1e3  # ms -> s
        return out

    setattr(obj, name, timed)


def run_case(device: str, posts: int, a) -> dict:
    t0 = time.perf_counter()
    s = build(load_scene(array_scene(posts, a)), device)
    wp.synchronize_device(device)
    build_s = time.perf_counter() - t0
    sim, model = s.simulation, s.model
    state = State(model)
    for _ in range(a.warmup):
        sim.step(state, a.dt)
    wp.synchronize_device(device)

    # Plain steps: the wall time a run sees.
    plain = []
    for _ in range(a.steps):
        t0 = time.perf_counter()
        sim.step(state, a.dt)
        wp.synchronize_device(device)
        plain.append(time.perf_counter() - t0)

    # Instrumented steps: the same, with every stage synchronized and timed.
    totals = defaultdict(float)
    _instrument(sim.light, "update", "light", totals)
    _instrument(sim.chemistry, "advance", "chemistry", totals)
    if sim.solver is not None:
        _instrument(sim.solver, "solve", "mechanics", totals)
    newton0, cg0 = sim.log.newton_iterations, sim.log.cg_iterations
    timed_steps = []
    for _ in range(a.steps):
        t0 = time.perf_counter()
        sim.step(state, a.dt)
        wp.synchronize_device(device)
        timed_steps.append(time.perf_counter() - t0)
    total = sum(timed_steps)
    other = total - sum(totals.values())
    step_s = statistics.median(plain)
    per = {k: 1e3 * totals[k] / a.steps for k in ("light", "chemistry", "mechanics")}
    return {
        "posts": posts,
        "hexes": model.element_count,
        "nodes": model.node_count,
        "build s": f"{build_s:.2f}",
        "step s": f"{step_s:.3f}",
        "s per sim s": f"{step_s / a.dt:.3f}",
        "light ms": f"{per['light']:.1f}",
        "chem ms": f"{per['chemistry']:.2f}",
        "mech ms": f"{per['mechanics']:.1f}",
        "other ms": f"{1e3 * other / a.steps:.1f}",
        "light/chem/mech %": "/".join(f"{100 * totals[k] / total:.0f}" for k in ("light", "chemistry", "mechanics")),
        "newton/cg per step": f"{(sim.log.newton_iterations - newton0) / a.steps:.1f}/{(sim.log.cg_iterations - cg0) / a.steps:.0f}",
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, nargs="+", default=[1, 16, 100, 400, 1000])
    p.add_argument("--voxel", type=float, default=3.0, help="um")
    p.add_argument("--size", type=float, default=30.0, help="post diameter, um")
    p.add_argument("--height", type=float, default=150.0, help="um")
    p.add_argument("--spacing", type=float, default=75.0, help="um, centre to centre")
    p.add_argument("--intensity", type=float, default=42.0, help="mW/cm^2 (lamp total)")
    p.add_argument("--dt", type=float, default=1.0, help="s")
    p.add_argument("--coupling", default="split", choices=["split", "predictor-corrector"])
    p.add_argument("--rtol", type=float, default=1e-6, help="equilibrium residual (the showcase scene uses 1e-4)")
    p.add_argument(
        "--stiffness-precision",
        default="float64",
        choices=["float64", "float32"],
        help="storage of the stiffness blocks (half the traffic of every matrix product in float32)",
    )
    p.add_argument(
        "--light-transport",
        default=SimulationSection.model_fields["light_transport"].default,
        choices=["march", "surface_march", "recursion"],
        help="default: a scene's",
    )
    p.add_argument("--steps", type=int, default=5, help="timed steps (each of the two passes)")
    p.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    rows = [run_case(device, n, a) for n in a.posts]
    print_table(
        f"arrays of circular posts ({a.size:g} um x {a.height:g} um, {a.spacing:g} um apart), "
        f"{a.voxel:g} um voxels, lamp pair {a.intensity:g} mW/cm^2, dt = {a.dt:g} s, {a.coupling}, rtol {a.rtol:g}, "
        f"{a.stiffness_precision} stiffness, light {a.light_transport}",
        rows,
    )


if __name__ == "__main__":
    main()
