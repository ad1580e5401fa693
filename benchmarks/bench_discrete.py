"""Discrete array model benchmark (SPEC Model 3): posts x steps per second.

    python benchmarks/bench_discrete.py --device cuda --posts 10000 --steps 1000
    python benchmarks/bench_discrete.py --device cpu --posts 100 10000 --steps 20

Square arrays of z-aligned circular posts (30 um diameter, 150 um tall, 75 um pitch) lit at
115 mW/cm^2 along the rows and along the diagonal (slightly downwards, so every post shadows the
ones behind it), N = 10 disks, classic RK4 at dt = 0.1 s (four force evaluations per step), with
photostationary activation and with the first-order kinetics (Strang-split around each step).
Times exclude the first steps (kernel compilation, CUDA graph capture) and include everything a
step does on the device; on CUDA the steps replay one captured graph each.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402
from common import device_line, print_table, setup  # noqa: E402

from lcewarp.light import DirectionalLight  # noqa: E402
from lcewarp.reduced import PostArray  # noqa: E402
from lcewarp.reduced.discrete import DiscreteModel  # noqa: E402

LIGHTS = {"row": (1.0, 0.0, -0.05), "diagonal": (1.0, 1.0, -0.05)}


def square_array(count: int, pitch: float = 75.0) -> PostArray:
    side = int(math.ceil(math.sqrt(count)))
    k = np.arange(count)
    centers = np.stack([(k % side) * pitch, (k // side) * pitch], axis=1).astype(np.float64)
    return PostArray.from_arrays(centers, size=30.0, height=150.0)


def run_case(device: str, posts: int, steps: int, light: str, kinetics: bool, dt: float = 0.1) -> dict:
    m = DiscreteModel(
        square_array(posts),
        [DirectionalLight(LIGHTS[light], 115.0)],
        kinetics=kinetics,
        response_time=10.0,
        dt_max=dt,
        device=device,
    )
    m.advance(3 * dt)  # compile, capture
    wp.synchronize_device(device)
    t0, start = m.time, time.perf_counter()
    m.advance(t0 + steps * dt)
    wp.synchronize_device(device)
    wall = time.perf_counter() - start
    tips = np.linalg.norm(m.tip_xy(), axis=1)
    return {
        "posts": posts,
        "light": light,
        "activation": "kinetics" if kinetics else "photostationary",
        "steps": steps,
        "wall s": f"{wall:.3f}",
        "posts x steps / s": f"{posts * steps / wall:.3g}",
        "shadow pairs": m.candidate_count,
        "tip um (mean/max)": f"{tips.mean():.2f}/{tips.max():.2f}",
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, nargs="+", default=[10000])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--lights", nargs="+", default=["row", "diagonal"], choices=sorted(LIGHTS))
    p.add_argument(
        "--activation", nargs="+", default=["photostationary", "kinetics"], choices=["photostationary", "kinetics"]
    )
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    rows = [
        run_case(device, n, a.steps, light, act == "kinetics")
        for n in a.posts
        for light in a.lights
        for act in a.activation
    ]
    print_table(f"discrete model, RK4, dt = 0.1 s, {a.steps} steps", rows)


if __name__ == "__main__":
    main()
