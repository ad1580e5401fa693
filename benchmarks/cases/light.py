"""Light transport cases: one light update of post arrays lit by the lamp pair.

Posts 30 um across and 150 um tall at 3 um voxels (6,171 nodes each), 75 um apart on a square
grid. Two settings:

- the run's light (``light/<N>posts``): circular posts, fresh material, the lamp pair horizontal
  along the rows, self-shadowing off, the scene's default transport and light cutoff: what a run of
  the showcase array asks of the light in its first step;
- bleached (``light/<N>posts-bleached``): square posts, random trans fractions 0.3-1, the lamp
  pair 5.7 deg downwards, self-shadowing on, rays followed to exp(-25): every part of the march
  at work.

The timed call is one update (attenuation from the trans fraction, BVH refit, a ray per node and
source, the intensity sum). The figure: node rays per second, hexes + BVH casts per ray of the last
light (mean/max) and, for a transport or cutoff other than the exact march, the largest intensity
difference from the exact march (in units of the lamp's total intensity).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from benchmarks.cases import Case, Timed, posts_text
from benchmarks.common import LightTransport, Model, State, default_light_transport, lamp_pair, post_array_mesh

RUN = {"shape": "circle", "direction": (1.0, 0.0, 0.0), "fresh": True, "self_shadowing": False, "cutoff": 1e-5}
BLEACHED = {"shape": "square", "direction": (1.0, 0.0, -0.1), "fresh": False, "self_shadowing": True, "cutoff": 1e-11}


def light_case(device: str, posts: int, transport: str | None, setting: dict) -> Timed:
    transport = transport or default_light_transport()
    model = Model(post_array_mesh(posts, spacing=75.0, shape=setting["shape"]), device=device)
    lights = lamp_pair(setting["direction"], 42.0)
    rng = np.random.default_rng(0)
    trans = np.ones(model.node_count) if setting["fresh"] else rng.uniform(0.3, 1.0, model.node_count)
    state = State(model, trans_fraction=trans)
    options = {"self_shadowing": setting["self_shadowing"]}
    exact = transport == "march" and setting["cutoff"] <= 1e-11
    reference = None
    if not exact:
        march = LightTransport(model, lights, **options)
        march.update(state, 0.0)
        reference = state.intensity.numpy().copy()
        del march
    light = LightTransport(
        model, lights, transport=transport, max_optical_depth=math.log(1.0 / setting["cutoff"]), **options
    )

    def update():
        light.invalidate()
        light.update(state, 0.0)

    def figure(seconds):
        rays = model.node_count * len(lights)
        text = f"{rays / np.median(seconds):.3g} node rays/s"
        if transport != "recursion":
            steps = light.path_steps.numpy() + light.bvh_queries.numpy()
            text += f", hexes+casts per ray {steps.mean():.1f}/{steps.max()}"
        else:
            text += f", {light.recursion_sweeps} sweeps"
        if reference is not None:
            error = np.abs(state.intensity.numpy() - reference).max() / sum(l.intensity for l in lights)
            text += f", max |dI|/I0 vs march {error:.1e}"
        return text

    return Timed(update, figure, f"{model.node_count:,} nodes, {transport}")


def refit_case(device: str, posts: int) -> Timed:
    model = Model(post_array_mesh(posts, spacing=75.0, shape="circle"), device=device)
    light = LightTransport(model, lamp_pair((1.0, 0.0, 0.0), 42.0), self_shadowing=False)
    light.update(State(model), 0.0)
    triangles = model.boundary_triangles.shape[0] // 3

    def figure(seconds):
        return f"{triangles / np.median(seconds):.3g} triangles/s"

    return Timed(light.bvh.refit, figure, f"{triangles:,} boundary triangles")


def _case(posts: int, setting: str, transport: str | None = None, sized_for: str = "cpu", repeat: int = 10) -> Case:
    name = f"light/{posts}post{'s' if posts > 1 else ''}" + ("-bleached" if setting == "bleached" else "")
    name += f"-{transport.replace('_', '-')}" if transport else ""
    what = "the run's light (circular posts, fresh, horizontal lamp pair)" if setting == "run" else "bleached posts"
    return Case(
        name,
        f"one light update of {posts_text(posts)}, {what}, transport {transport or 'the default'}; "
        "figure: node rays/s, hexes+casts per ray, error vs the exact march",
        functools.partial(light_case, posts=posts, transport=transport, setting=RUN if setting == "run" else BLEACHED),
        sized_for,
        repeat,
    )


CASES = [
    _case(1, "run"),
    _case(16, "run"),
    _case(16, "run", "march"),
    _case(16, "bleached"),
    _case(16, "bleached", "march"),
    _case(16, "bleached", "recursion", repeat=3),
    _case(400, "run", sized_for="gpu"),
    _case(400, "run", "march", sized_for="gpu"),
    _case(400, "bleached", sized_for="gpu"),
    _case(400, "bleached", "march", sized_for="gpu"),
    Case(
        "light/refit/16posts",
        "refit of the BVH over the boundary triangles of 16 circular posts; figure: triangles/s",
        functools.partial(refit_case, posts=16),
        repeat=20,
    ),
    Case(
        "light/refit/400posts",
        "refit of the BVH over the boundary triangles of 400 circular posts; figure: triangles/s",
        functools.partial(refit_case, posts=400),
        "gpu",
        repeat=20,
    ),
]
