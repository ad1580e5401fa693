"""Discrete array model cases (Supplementary Model 3): posts x steps per second.

Square arrays of z-aligned circular posts (30 um diameter, 150 um tall, 75 um pitch) lit at
115 mW/cm^2 along the rows (``-row``, the default) or along the diagonal (``-diagonal``), slightly
downwards so that every post shadows the ones behind it; N = 10 disks, classic RK4 at dt = 0.1 s
(four force evaluations per step), photostationary activation or (``-kinetics``) the first-order
kinetics Strang-split around each step. One timed call advances 100 steps (on CUDA each step
replays one captured graph); the setup runs the first steps (compilation, graph capture).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from benchmarks.cases import Case, Timed
from benchmarks.common import DirectionalLight, DiscreteModel, PostArray

LIGHTS = {"row": (1.0, 0.0, -0.05), "diagonal": (1.0, 1.0, -0.05)}
STEPS = 100
DT = 0.1  # s


def square_array(count: int, pitch: float = 75.0) -> PostArray:
    side = int(math.ceil(math.sqrt(count)))
    k = np.arange(count)
    centers = np.stack([(k % side) * pitch, (k // side) * pitch], axis=1).astype(np.float64)
    return PostArray.from_arrays(centers, size=30.0, height=150.0)


def discrete_case(device: str, posts: int, light: str, kinetics: bool) -> Timed:
    m = DiscreteModel(
        square_array(posts),
        [DirectionalLight(LIGHTS[light], 115.0)],
        kinetics=kinetics,
        response_time=10.0,
        dt_max=DT,
        device=device,
    )
    m.advance(3 * DT)

    def call():
        m.advance(m.time + STEPS * DT)

    def figure(seconds):
        tips = np.linalg.norm(m.tip_xy(), axis=1)
        return (
            f"{posts * STEPS / np.median(seconds):.3g} posts x steps/s, {m.candidate_count} shadow pairs, "
            f"tip mean/max {tips.mean():.2f}/{tips.max():.2f} um"
        )

    return Timed(call, figure, f"{posts:,} posts, {STEPS} steps a call")


def _case(posts: int, light: str = "row", kinetics: bool = False, sized_for: str = "cpu") -> Case:
    name = f"discrete/{posts}posts" + ("" if light == "row" else f"-{light}") + ("-kinetics" if kinetics else "")
    return Case(
        name,
        f"{STEPS} RK4 steps of the discrete model, {posts} posts, light along the {light}, "
        f"{'kinetics' if kinetics else 'photostationary'}; figure: posts x steps per second",
        functools.partial(discrete_case, posts=posts, light=light, kinetics=kinetics),
        sized_for,
    )


CASES = [
    _case(100),
    _case(100, "diagonal", True),
    _case(10000, sized_for="gpu"),
    _case(10000, "diagonal", sized_for="gpu"),
    _case(10000, kinetics=True, sized_for="gpu"),
    _case(10000, "diagonal", True, sized_for="gpu"),
]
