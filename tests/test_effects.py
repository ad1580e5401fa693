"""Only the effects a scene calls for run: launch counts, auto rules, on/off equivalence."""

import collections
import math

import numpy as np
import pytest
import warp as wp

import lcewarp
from lcewarp.effects import Effects, order_parameter, structure_geometry
from lcewarp.geometry import build_hex_mesh, post_structure
from lcewarp.light import DirectionalLight
from lcewarp.material import Material
from lcewarp.model import Model
from lcewarp.observables import TopFaces
from lcewarp.scene import SimulationSection, load_scene
from lcewarp.simulation import Simulation
from lcewarp.state import State


@pytest.fixture
def launches(monkeypatch):
    """Counts wp.launch calls per kernel name."""
    counts = collections.Counter()
    original = wp.launch

    def counting(kernel, *args, **kwargs):
        counts[kernel.key] += 1
        return original(kernel, *args, **kwargs)

    monkeypatch.setattr(wp, "launch", counting)
    return counts


def small_post(device="cpu", centers=((0.0, 0.0),), material=None, theta=0.0, phi=0.0):
    mesh = build_hex_mesh(
        [
            post_structure("square", 6.0, 18.0, 3.0, center=c, theta=theta, phi=phi, name=f"p{k}")
            for k, c in enumerate(centers)
        ]
    )
    return Model(mesh, material, device=device)


def scene(**kw):
    data = {"structures": [{"type": "post", "size": 6.0, "height": 18.0}], "lights": [{"direction": [-1.0, 0.0, 0.0]}]}
    data.update(kw)
    return load_scene(data)


def plan_for(s):
    from lcewarp.engine import build

    return build(s, "cpu").effects


def test_lone_post_under_horizontal_light_needs_no_bvh():
    effects = plan_for(scene())
    assert not effects["inter_shadowing"]["ran"] and "single structure" in effects["inter_shadowing"]["why"]
    assert not effects["self_shadowing"]["ran"] and "overhang" in effects["self_shadowing"]["why"]
    # Light straight down the axis: any tilt exposes the upper part's shade: self-shadowing on.
    down = plan_for(scene(lights=[{"direction": [0.0, 0.0, -1.0]}]))
    assert down["self_shadowing"]["ran"]


def test_inter_shadowing_only_where_a_ray_can_meet_another_post():
    along = scene(
        structures=[
            {"type": "post", "size": 6.0, "height": 18.0, "center": [0.0, 0.0], "name": "a"},
            {"type": "post", "size": 6.0, "height": 18.0, "center": [40.0, 0.0], "name": "b"},
        ]
    )
    across = scene(
        structures=[
            {"type": "post", "size": 6.0, "height": 18.0, "center": [0.0, 0.0], "name": "a"},
            {"type": "post", "size": 6.0, "height": 18.0, "center": [0.0, 80.0], "name": "b"},
        ]
    )
    assert plan_for(along)["inter_shadowing"]["ran"]
    assert not plan_for(across)["inter_shadowing"]["ran"]
    dark = scene(lights=[{"direction": [-1.0, 0.0, 0.0], "intensity": 0.0}])
    assert not plan_for(dark)["light_transport"]["ran"]


def test_non_convex_and_convex_structures_are_told_apart():
    from lcewarp.geometry import StructureCells

    cells = np.zeros((4, 4, 2), dtype=bool)
    cells[:, 0, :] = True
    cells[0, :, :] = True  # an L
    shapes = [
        post_structure("circle", 30.0, 6.0, 3.0),
        post_structure("polygon", 30.0, 6.0, 3.0, sides=5, center=(60, 0)),
        StructureCells(cells, np.array([120.0, 0, 0]), 3.0, np.array([0, 0, 1.0])),
    ]
    convex, dims = structure_geometry(build_hex_mesh(shapes))
    assert convex == [True, True, False]
    assert dims[0] == pytest.approx((30.0, 6.0))


def test_disabled_effects_launch_none_of_their_kernels(launches):
    model = small_post()
    # Optics and chemistry only: no element kernel at all.
    sim = Simulation(
        model,
        [DirectionalLight((-1.0, 0.0, 0.0), 50.0)],
        effects=Effects(mechanics=False, inter_shadowing=False, self_shadowing=False),
    )
    state = State(model)
    sim.step(state, 2.0)
    assert launches["march_optical_depth"] == 1 and launches["advance_trans_fraction"] == 1
    assert not any(k.startswith("element_") and k != "element_attenuation" for k in launches)
    assert sim.light.bvh is None and sim.light.kernel_launches["refit"] == 0


def test_no_light_and_no_relaxation_means_no_work(launches):
    model = small_post()
    sim = Simulation(
        model, [DirectionalLight((-1.0, 0.0, 0.0), 50.0, on=[(100.0, 200.0)])], effects=Effects(relaxation=False)
    )
    state = State(model)
    sim.step(state, 1.0)  # the first step solves once (nothing to do: dark, fresh)
    launches.clear()
    for _ in range(5):
        sim.step(state, 1.0)
    assert sum(launches.values()) == 0


def test_relaxation_disabled_and_light_always_on_launches_no_dark_relaxation(launches):
    model = small_post()
    sim = Simulation(
        model, [DirectionalLight((-1.0, 0.0, 0.0), 50.0)], effects=Effects(relaxation=False, mechanics=False)
    )
    state = State(model)
    for _ in range(3):
        sim.step(state, 1.0)
    assert launches["advance_trans_fraction"] == 3  # photo-excitation only, once per step
    assert sim.chemistry.relaxation_rate == 0.0


def test_relaxed_dark_structure_skips_its_steps_and_relaxes_exactly(launches):
    material = Material(tau=4.0)
    model = small_post(material=material)
    sim = Simulation(model, [DirectionalLight((-1.0, 0.0, 0.0), 200.0, on=[(0.0, 4.0), (200.0, 204.0)])])
    state = State(model)
    sim.step(state, 4.0)
    cis_after_light = 1.0 - state.trans_fraction.numpy().copy()
    for _ in range(30):
        sim.step(state, 2.0)  # dark: relaxes; below 1e-6 cis after ~4 ln(1e6 cis0) ~ 45 s
    launches.clear()
    for _ in range(5):
        sim.step(state, 2.0)
    assert sum(launches.values()) == 0 and sim.log.steady_skips >= 5
    sim.update_light(state)  # applies the deferred relaxation exactly
    # cis ~ 1e-8 here: 1 - n_t keeps ~8 digits in float64.
    assert np.allclose(1.0 - state.trans_fraction.numpy(), cis_after_light * math.exp(-70.0 / 4.0), rtol=1e-6)
    top = TopFaces(model.mesh)
    tip, _ = top.measure(state.positions.numpy())
    assert np.abs(tip).max() < 1e-4


def _tips(model, light_transport="surface_march", **effects):
    lights = [DirectionalLight((-1.0, 0.0, 0.0), 300.0)]
    sim = Simulation(model, lights, SimulationSection(light_transport=light_transport), Effects(**effects))
    state = State(model)
    for _ in range(3):
        sim.step(state, 2.0)
    return TopFaces(model.mesh).measure(state.positions.numpy())[0]


@pytest.mark.parametrize("light_transport", ["march", "surface_march"])
def test_irrelevant_effects_do_not_change_the_result(light_transport):
    """Widely spaced posts across the light: shadowing on or off gives the same bits with the
    march; a lone straight post: self-shadowing on or off likewise. The surface march (the
    default) runs in two stages where a BVH exists, one without: the same tips to the solver's
    tolerance, not the same bits."""

    def same(a, b):
        if light_transport == "march":
            return np.array_equal(a, b)
        return np.allclose(a, b, rtol=1e-6, atol=1e-7 * np.abs(a).max())

    apart = small_post(centers=((0.0, 0.0), (0.0, 60.0)))
    assert same(
        _tips(apart, inter_shadowing=True, self_shadowing=False, light_transport=light_transport),
        _tips(apart, inter_shadowing=False, self_shadowing=False, light_transport=light_transport),
    )
    lone = small_post()
    assert same(
        _tips(lone, inter_shadowing=False, self_shadowing=True, light_transport=light_transport),
        _tips(lone, inter_shadowing=False, self_shadowing=False, light_transport=light_transport),
    )


def test_relevant_shadowing_changes_the_result():
    """Two posts along the light: the rear one is shaded only with shadowing on."""
    pair = small_post(centers=((0.0, 0.0), (-20.0, 0.0)))  # light from +x: post 1 is behind post 0
    on = _tips(pair, inter_shadowing=True, self_shadowing=False)
    off = _tips(pair, inter_shadowing=False, self_shadowing=False)
    assert np.allclose(on[0], off[0], rtol=1e-4)  # the front post sees the same light (one global solve: rtol-level)
    assert abs(on[1, 0]) < 0.5 * abs(off[1, 0])  # the rear post gets what crosses 6 um of the front one (exp(-6/5))


def test_heating_programme_tilts_an_oblique_post_without_light():
    """Bulk thermal order loss acts like uniform activation: the theta = 55 (yz) post shears towards -y."""
    s = scene(
        structures=[{"type": "post", "size": 6.0, "height": 18.0, "director": {"theta": 55.0, "phi": 90.0}}],
        lights=[],
        simulation={
            "duration": 20.0,
            "dt": 5.0,
            "voxel": 3.0,
            "temperature": 60.0,
            "temperature_schedule": [[0.0, 60.0], [20.0, 85.0]],
            "device": "cpu",
        },
        output={"frame_every": 5.0, "usd": False, "xdmf": False, "plots": False},
    )
    result = lcewarp.run(s, write_files=False)
    assert result.effects["thermal_actuation"]["ran"] and not result.effects["light_transport"]["ran"]
    tip = result.tip[-1, 0]
    order_lost = 1 - order_parameter(85.0) / order_parameter(60.0)
    m = Material()
    free_shear = -(m.alpha * order_lost / (2 * m.mu)) * 1.5 * math.sin(math.radians(55)) * math.cos(math.radians(55))
    assert tip[1] < 0 and 0.4 * abs(2 * free_shear * 18.0) < abs(tip[1]) < 1.05 * abs(2 * free_shear * 18.0)
    assert np.all(np.diff(result.tip[:, 0, 1]) < 0)  # the tilt follows the heating
    constant = scene()
    assert not plan_for(constant)["thermal_actuation"]["ran"]


def test_effects_are_recorded_in_the_result(tmp_path):
    from lcewarp.record.hdf5 import read_result

    s = scene(
        simulation={"duration": 2.0, "dt": 1.0, "device": "cpu", "name": "fx"},
        output={"frame_every": 1.0, "usd": False, "xdmf": False, "plots": False},
    )
    result = lcewarp.run(s, out_dir=tmp_path)
    stored = read_result(result.files["h5"])["effects"]
    expected = {
        "mechanics",
        "light_transport",
        "photobleaching",
        "inter_shadowing",
        "self_shadowing",
        "relaxation",
        "temperature_dependence",
        "thermal_actuation",
        "light_schedule",
        "skip_steady",
    }
    assert expected <= set(stored) and all({"ran", "why"} <= set(v) for v in stored.values())
