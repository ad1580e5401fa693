"""Light-transport benchmark: node rays per second, light time per step, BVH refit.

    python benchmarks/bench_light.py --device cuda --posts 1 400

Posts of 30x30x150 um at 3 um voxels on a square grid (75 um spacing, 6,171 nodes each), lit by
the two-source lamp pair along the row axis (+-1 deg). The light time per step covers what a
step needs: attenuation from the trans fraction, BVH refit, one ray march per node per source,
and the intensity sum.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from common import device_line, post_array_mesh, print_table, setup, timed  # noqa: E402

from lcewarp.light import LightTransport, lamp_pair  # noqa: E402
from lcewarp.model import Model  # noqa: E402
from lcewarp.state import State  # noqa: E402


def run_case(device: str, posts: int):
    mesh = post_array_mesh(posts, spacing=75.0)
    model = Model(mesh, device=device)
    lights = lamp_pair((1.0, 0.0, -0.1), 42.0)
    light = LightTransport(model, lights)
    rng = np.random.default_rng(0)
    state = State(model, trans_fraction=rng.uniform(0.3, 1.0, model.node_count))

    def step():
        light.invalidate()
        light.update(state, 0.0)

    step_s = timed(step, device, repeats=10)
    refit_s = timed(light.bvh.refit, device, repeats=20)
    steps = light.path_steps.numpy()
    rays = model.node_count * len(lights)
    return {
        "posts": posts,
        "nodes": model.node_count,
        "boundary tris": len(mesh.boundary_quads) * 2,
        "light ms/step (2 src)": f"{1e3 * step_s:.2f}",
        "node rays/s": f"{rays / step_s:.3g}",
        "refit ms": f"{1e3 * refit_s:.3f}",
        "hexes per ray (mean/max)": f"{steps.mean():.1f}/{steps.max()}",
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, nargs="+", default=[1])
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    print_table("light transport (ray march + BVH, float64 march, float32 BVH)", [run_case(device, n) for n in a.posts])


if __name__ == "__main__":
    main()
