"""What the CPU threads buy: each threaded CPU part on one thread and on all cores, in one process.

    python -m benchmarks.profile.cpu_threads --posts 1 16 [--repeats 10]

Circular 30 x 150 um posts at 3 um, 75 um apart. Parts: the stiffness assembly (Gauss point terms
and blocks by parity groups), the multigrid refresh (Galerkin rows), one V-cycle, one matrix
product, one light march (lamp pair, both lights). Each is timed (median of the repeats) with
lcewarp.device.cpu_cores patched to 1 and to the machine's cores, twice in turn, since a shared
machine's speed drifts; the table keeps the best of each.
"""

from __future__ import annotations

import argparse

import numpy as np
import warp as wp

from benchmarks.common import (
    EquilibriumSolver,
    LightTransport,
    Model,
    State,
    device_line,
    lamp_pair,
    post_array_mesh,
    print_table,
    setup,
    timed,
)
from benchmarks.common import lcewarp_device as lcedevice


def threaded_parts(posts: int, device: str):
    """(model, {part name: call}) for `posts` circular posts."""
    model = Model(post_array_mesh(posts, spacing=75.0, shape="circle"), device=device)
    solver = EquilibriumSolver(model)
    state = State(model, trans_fraction=np.full(model.node_count, 0.9))
    solver.assemble_hessian(state.positions, state.trans_fraction)
    mg = solver.multigrid
    r = wp.array(np.random.default_rng(0).standard_normal((model.node_count, 3)), dtype=wp.vec3d, device=device)
    z = wp.zeros_like(r)
    light = LightTransport(model, lamp_pair((1.0, 0.0, 0.0), 42.0), self_shadowing=False)
    return model, {
        "assembly (terms + blocks)": lambda: solver._assemble_values(state.positions, state.trans_fraction),
        "multigrid refresh": mg.refresh,
        "V-cycle": lambda: mg.apply(r, z),
        "matrix product": lambda: solver.hessian_product(r, z),
        "light march (2 lights)": lambda: (light.invalidate(), light.update(state, 0.0)),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--posts", type=int, nargs="+", default=[1, 16])
    p.add_argument("--repeats", type=int, default=10)
    a = p.parse_args()
    device = setup("cpu")
    print(device_line(device))
    cores = lcedevice.cpu_cores()
    real_cores = lcedevice.cpu_cores
    rows = []
    for posts in a.posts:
        model, parts = threaded_parts(posts, device)
        for name, fn in parts.items():
            best = {}
            for threads in (1, cores, 1, cores):
                lcedevice.cpu_cores = lambda t=threads: t
                t = timed(fn, device, repeats=a.repeats)
                best[threads] = min(best.get(threads, 1e9), t)
            lcedevice.cpu_cores = real_cores
            rows.append(
                {
                    "posts": posts,
                    "nodes": model.node_count,
                    "part": name,
                    "1 thread ms": f"{1e3 * best[1]:.2f}",
                    f"{cores} threads ms": f"{1e3 * best[cores]:.2f}",
                    "speed-up": f"{best[1] / best[cores]:.2f}",
                }
            )
    print_table(f"CPU parts on 1 and {cores} threads (best of two medians of {a.repeats})", rows)


if __name__ == "__main__":
    main()
