"""Light-transport benchmark: node rays per second, light time per step, BVH refit.

    python benchmarks/bench_light.py --device cuda --posts 1 400

Posts of 30x30x150 um at 3 um voxels on a square grid (75 um spacing, 6,171 nodes each), lit by
the two-source lamp pair along the row axis (+-1 deg), random trans fractions. Both transports:
the hex-by-hex march (the default) and SPEC's upstream recursion, with the recursion's largest
intensity error against the march (exact for element-wise attenuation). The light time per step covers what a
step needs: attenuation from the trans fraction, BVH refit, one ray march per node per source,
and the intensity sum.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from common import device_line, post_array_mesh, print_table, setup, timed  # noqa: E402

from lcewarp.light import LightTransport, lamp_pair  # noqa: E402
from lcewarp.model import Model  # noqa: E402
from lcewarp.state import State  # noqa: E402


def run_case(
    device: str,
    posts: int,
    transport: str = "march",
    direction=(1.0, 0.0, -0.1),
    fresh: bool = False,
    shape: str = "square",
    bvh: str | None = None,
    self_shadowing: bool = True,
    light_cutoff: float = 1e-11,
):
    mesh = post_array_mesh(posts, spacing=75.0, shape=shape)
    model = Model(mesh, device=device)
    lights = lamp_pair(direction, 42.0)
    rng = np.random.default_rng(0)
    trans = np.ones(model.node_count) if fresh else rng.uniform(0.3, 1.0, model.node_count)
    state = State(model, trans_fraction=trans)
    # The march: exact path lengths (checked against trimesh).
    options = {"self_shadowing": self_shadowing, **({"bvh_constructor": bvh} if bvh else {})}
    exact = LightTransport(model, lights, **options)
    exact.update(state, 0.0)
    reference = state.intensity.numpy().copy()
    # The reference stops rays at depth 25; a row's light cutoff stops them at ln(1/cutoff).
    depth = math.log(1.0 / light_cutoff)
    light = (
        exact
        if transport == "march" and light_cutoff <= 1e-11
        else LightTransport(model, lights, transport=transport, max_optical_depth=depth, **options)
    )

    def step():
        light.invalidate()
        light.update(state, 0.0)

    step_s = timed(step, device, repeats=10)
    error = np.abs(state.intensity.numpy() - reference).max() / sum(l.intensity for l in lights)
    refit_s = timed(light.bvh.refit, device, repeats=20)
    marched = transport != "recursion"
    steps = light.path_steps.numpy() + light.bvh_queries.numpy() if marched else np.array([light.recursion_sweeps])
    casts = light.bvh_queries.numpy().mean() if marched else float("nan")
    rays = model.node_count * len(lights)
    return {
        "posts": posts,
        "transport": transport,
        "light cutoff": f"{light_cutoff:.0e}",
        "max |dI|/I0 vs march": f"{error:.1e}",
        "nodes": model.node_count,
        "boundary tris": len(mesh.boundary_quads) * 2,
        "light ms/step (2 src)": f"{1e3 * step_s:.2f}",
        "node rays/s": f"{rays / step_s:.3g}",
        "refit ms": f"{1e3 * refit_s:.3f}",
        "hexes + casts per ray (mean/max) or sweeps": f"{steps.mean():.1f}/{steps.max()}"
        if marched
        else f"{steps[0]} sweeps",
        "casts per ray": f"{casts:.2f}",
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, nargs="+", default=[1])
    p.add_argument("--transports", default="march,surface_march,recursion")
    p.add_argument(
        "--direction",
        type=float,
        nargs=3,
        default=[1.0, 0.0, -0.1],
        help="lamp propagation direction (default: along +x, 5.7 deg down; 1 0 0 is horizontal, in the node layers)",
    )
    p.add_argument(
        "--fresh", action="store_true", help="trans fraction 1 everywhere (the first step) instead of random 0.3-1"
    )
    p.add_argument("--shape", default="square", choices=["square", "circle"])
    p.add_argument(
        "--no-self-shadowing",
        action="store_true",
        help="pass hits on a ray's own post through, as runs of straight posts do (auto effects)",
    )
    p.add_argument(
        "--light-cutoffs",
        default="1e-11",
        help="comma list of simulation.light_cutoff values (rays stop below this fraction of I0)",
    )
    p.add_argument(
        "--bvh", default=None, help="BVH constructor (sah, median, lbvh, cubql; default: LightTransport's, sah)"
    )
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    rows = [
        run_case(device, n, t, tuple(a.direction), a.fresh, a.shape, a.bvh, not a.no_self_shadowing, float(c))
        for n in a.posts
        for t in a.transports.split(",")
        for c in a.light_cutoffs.split(",")
    ]
    print_table(
        f"light transport, {a.shape} posts, lamp pair along {tuple(a.direction)}, "
        f"{'fresh material' if a.fresh else 'random trans 0.3-1'}, BVH {a.bvh or 'sah (default)'}, "
        f"self-shadowing {'off' if a.no_self_shadowing else 'on'} (float32 geometry, float64 depths); "
        "recursion: warm-started Jacobi sweeps (the step's own time, after a first solve)",
        rows,
    )


if __name__ == "__main__":
    main()
