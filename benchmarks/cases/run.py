"""Whole-step cases: scenes built the way ``lcewarp run`` builds them (lcewarp.engine.build: one
mesh, one BVH, one equilibrium solve per step for all posts), timed one Simulation.step at a time.

- ``run/default``: scenes/default.toml (the dancing post at 6 um, dt = 2 s);
- ``run/<N>posts``: the array benchmark's scene (benchmarks.common.array_scene: circular posts
  30 x 150 um, 75 um apart, 3 um voxels, lamp pair 42 mW/cm^2 along the rows, dt = 1 s, split
  coupling); ``-f32``: float32 stiffness, ``-march``: the exact march for the light,
  ``-rtol1e-4``: the showcase scene's equilibrium tolerance; ``-reuse``: the stiffness kept across
  Newton iterations and steps (simulation.tangent = "reuse");
- ``run/showcase-400posts``: the whole showcase run (scenes/arrays/showcase-20x20-lamp-pair.toml,
  120 s lit + 120 s dark, no files written), with the library's defaults (tangent newton, float64);
  ``-reuse``: the same with the stiffness kept; ``-reuse-f32``: kept and stored in float32 (these
  three with a checkpoint every frame, as the library does by default); ``-scene``: the scene file's
  own settings (kept, float32, a checkpoint every 40 s);
- ``effects/...``: a step with the effects the scene picks (auto) against every effect forced on.

Figures: the wall time per simulated second, Newton/PCG iterations and stiffness assemblies per
step, and the split of
one more step (each stage synchronized) into light, isomerization and mechanics ms.
"""

from __future__ import annotations

import functools

import numpy as np

from benchmarks.cases import Case, Timed
from benchmarks.common import ROOT, State, array_scene, build, instrument_stages, load_scene

FORCED = ["effects.shadowing=true", "effects.self_shadowing=true", "effects.skip_steady=false"]


def step_case(device: str, scene, dt: float, overrides=(), split: bool = True) -> Timed:
    """One Simulation.step of dt s per call; split: the figure adds one more step's stage times,
    else it names the shadowing effects that ran."""
    setup = build(load_scene(scene, list(overrides)), device)
    sim, state = setup.simulation, State(setup.model)
    iterations = []  # (Newton, PCG, assemblies) of each call

    def counts():
        log = sim.log
        return np.array([log.newton_iterations, log.cg_iterations, log.stiffness_assemblies])

    def step():
        before = counts()
        sim.step(state, dt)
        iterations.append(counts() - before)

    def figure(seconds):
        text = f"{np.median(seconds) / dt:.3g} s per simulated s"
        if sim.solver is not None:
            newton, cg, assemblies = np.mean(iterations[-len(seconds) :], axis=0)  # the timed (last) calls
            text += f", newton/cg/assemblies per step {newton:.1f}/{cg:.0f}/{assemblies:.1f}"
        if split:
            timer = instrument_stages(sim)
            sim.step(state, dt)
            text += ", light/chem/mech ms " + "/".join(
                f"{1e3 * timer.seconds(k):.1f}" for k in ("light", "chemistry", "mechanics")
            )
        else:
            ran = [k for k, v in setup.effects.items() if v["ran"] and "shadow" in k]
            text += f", shadowing: {', '.join(ran) or 'none (no BVH)'}"
        return text

    m = setup.model
    return Timed(step, figure, f"{m.element_count:,} hexes, {m.node_count:,} nodes")


def array_case(device: str, posts: int, **options) -> Timed:
    return step_case(device, array_scene(posts, **options), 1.0)


def default_case(device: str) -> Timed:
    path = ROOT / "scenes" / "default.toml"
    return step_case(device, path, load_scene(path).simulation.dt)


def effects_case(device: str, kind: str, forced: bool) -> Timed:
    if kind == "lone-post":
        structures = [{"type": "post", "size": 30.0, "height": 150.0, "director": {"theta": 52.0, "phi": 90.0}}]
    else:
        structures = [
            {
                "type": "post",
                "size": 30.0,
                "height": 150.0,
                "center": [300.0 * (k % 4), 300.0 * (k // 4)],
                "name": f"p{k}",
            }
            for k in range(16)
        ]
    scene = {
        "simulation": {"duration": 1000.0, "dt": 1.0},
        "structures": structures,
        "lights": [{"direction": [0.0, -1.0, 0.0], "intensity": 115.0}],
        "output": {"usd": False, "xdmf": False, "plots": False},
    }
    return step_case(device, scene, 1.0, FORCED if forced else (), split=False)


# The tips of the showcase runs of this process, by (tangent, stiffness precision, checkpoint_every):
# a variant names its distance from the default run when both ran in one call of the runner.
_SHOWCASE_TIPS = {}
_DEFAULTS = ("newton", "float64", 4.0)  # 4.0: the scene's frame_every, a checkpoint every frame


def showcase_case(device: str, tangent: str = "newton", precision: str = "float64", checkpoint_every=4.0) -> Timed:
    import lcewarp

    scene = ROOT / "scenes" / "arrays" / "showcase-20x20-lamp-pair.toml"
    overrides = [
        "simulation.duration=240.0",
        "lights.0.on=[[0.0, 120.0]]",
        f'simulation.tangent="{tangent}"',
        f'simulation.stiffness_precision="{precision}"',
        f"output.checkpoint_every={checkpoint_every}",
    ]
    last = {}
    key = (tangent, precision, checkpoint_every)

    def call():
        last["result"] = lcewarp.run(scene, overrides=overrides, device=device, write_files=False)
        _SHOWCASE_TIPS[key] = last["result"].tip

    def figure(seconds):
        r = last["result"]
        log = r.log
        text = (
            f"{len(r.time)} frames of 240 s, complete {r.complete}, "
            f"{log.newton_iterations} Newton / {log.cg_iterations} PCG iterations / "
            f"{log.stiffness_assemblies} assemblies"
        )
        reference = _SHOWCASE_TIPS.get(_DEFAULTS)
        if key != _DEFAULTS and reference is not None and reference.shape == r.tip.shape:
            text += f", tips within {np.abs(r.tip - reference).max():.2g} um of the newton run"
        return text

    return Timed(call, figure, "400 posts, 3 um, 120 s lit + 120 s dark")


def _array(posts, variant="", sized_for="gpu", repeat=3, **options):
    name = f"run/{posts}post{'s' if posts > 1 else ''}" + (f"-{variant}" if variant else "")
    return Case(
        name,
        f"one 1 s step of {posts} circular post(s) at 3 um under the lamp pair"
        + (f" ({variant})" if variant else "")
        + "; figure: s per simulated s, iterations, light/chem/mech split",
        functools.partial(array_case, posts=posts, **options),
        sized_for,
        repeat,
        warmup=2,
    )


def _effects(kind, forced):
    what = "a lone dancing post" if kind == "lone-post" else "16 posts 300 um apart lit across a row"
    return Case(
        f"effects/{kind}-{'all-on' if forced else 'auto'}",
        f"one 1 s step of {what}, effects {'all forced on' if forced else 'as the scene picks them'}",
        functools.partial(effects_case, kind=kind, forced=forced),
        "cpu" if kind == "lone-post" else "gpu",
        repeat=5,
        warmup=2,
    )


CASES = [
    Case(
        "run/default",
        "one 2 s step of scenes/default.toml (the dancing post, 6 um); figure: s per simulated s, iterations, split",
        default_case,
        repeat=5,
        warmup=2,
    ),
    _array(1, sized_for="cpu", repeat=5),
    _array(16),
    _array(100),
    _array(400),
    _array(400, "rtol1e-4", rtol=1e-4),
    _array(400, "f32", rtol=1e-4, stiffness_precision="float32"),
    _array(400, "march", rtol=1e-4, light_transport="march"),
    _array(400, "rtol1e-4-reuse", rtol=1e-4, tangent="reuse"),
    _array(1, "reuse", sized_for="cpu", repeat=5, tangent="reuse"),
    _array(1000, "rtol1e-4", repeat=2, rtol=1e-4),
    Case(
        "run/showcase-400posts",
        "the showcase run, 400 posts at 3 um, 120 s lit + 120 s dark at dt = 1 s, no files; figure: frames, iterations",
        showcase_case,
        "gpu",
        repeat=1,
        warmup=0,
    ),
    Case(
        "run/showcase-400posts-reuse",
        "the showcase run with the stiffness kept across Newton iterations and steps; figure: frames, iterations, "
        "assemblies, the tips' distance from run/showcase-400posts run before it in the same call",
        functools.partial(showcase_case, tangent="reuse"),
        "gpu",
        repeat=1,
        warmup=0,
    ),
    Case(
        "run/showcase-400posts-reuse-f32",
        "the showcase run with the stiffness kept and stored in float32 (forces, energies and the convergence test "
        "stay float64); figure: as -reuse",
        functools.partial(showcase_case, tangent="reuse", precision="float32"),
        "gpu",
        repeat=1,
        warmup=0,
    ),
    Case(
        "run/showcase-400posts-scene",
        "the showcase run with the scene file's settings: as -reuse-f32, with a checkpoint every 40 s (the frames "
        "between keep the stiffness); figure: as -reuse",
        functools.partial(showcase_case, tangent="reuse", precision="float32", checkpoint_every=40.0),
        "gpu",
        repeat=1,
        warmup=0,
    ),
    _effects("lone-post", False),
    _effects("lone-post", True),
    _effects("16posts-300um", False),
    _effects("16posts-300um", True),
]
