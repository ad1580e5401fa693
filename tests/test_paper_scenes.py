"""The paper's panels (scenes/paper/): every panel has its files, every file loads as a scene or a
sweep, names its panel, cites the paper and states its resolution, and the parameters the paper
states hold in every run, read through lcewarp.load_scene and lcewarp.sweep.load_sweep."""

import math
from pathlib import Path

import pytest

from lcewarp.effects import T_NEMATIC_ISOTROPIC
from lcewarp.scene import is_sweep, load_scene, read_toml
from lcewarp.sweep import load_sweep

PAPER = Path(__file__).resolve().parents[1] / "scenes" / "paper"
DOI = "10.1038/s41586-022-04561-z"

# Panel id -> (the figure its files name first, its files); `lcewarp reproduce` uses these names.
PANELS = {
    "fig2": ("Fig. 2", ["fig2-facets.toml", "fig2-base.toml"]),
    "fig3ab": ("Fig. 3a-b", ["fig3ab-dancing.toml"]),
    "fig3c": ("Fig. 3c", ["fig3c-mirrored.toml", "fig3c-base.toml"]),
    "fig3d": ("Fig. 3d", ["fig3d-intensities.toml", "fig3d-base.toml"]),
    "fig3e": ("Fig. 3e", ["fig3e-tilts.toml", "fig3e-base.toml"]),
    "fig3f": ("Fig. 3f", ["fig3f-edges.toml", "fig3f-base.toml"]),
    "fig3g": ("Fig. 3g", ["fig3g-temperature.toml", "fig3g-base.toml"]),
    "fig3h": ("Fig. 3h", ["fig3h-onoff.toml", "fig3h-base.toml", "fig3h-cycling-100x.toml"]),
    "fig4a": ("Fig. 4a", ["fig4a-pairs.toml", "fig4a-base.toml"]),
    "fig4b": ("Fig. 4b", ["fig4b-string.toml"]),
    "fig4b-seeded": ("Fig. 4b", ["fig4b-string-seeded.toml"]),
    "supp29": ("Supp. Fig. 29", ["supp29-delta.toml", "supp29-base.toml"]),
    "fig4c": ("Fig. 4c", ["fig4c-square-nearest.toml", "fig4c-square-diagonal.toml"]),
    "fig4d": ("Fig. 4d", ["fig4d-radial.toml"]),
    "fig4e": ("Fig. 4e", ["fig4e-defects.toml"]),
    "supp30": ("Supp. Fig. 30", ["supp30-oblique-strings.toml", "supp30-base.toml"]),
    "fig5": (
        "Fig. 5",
        [
            "fig5-v-x.toml",
            "fig5-v-y.toml",
            "fig5-x-centre.toml",
            "fig5-x-arm-end.toml",
            "fig5-t.toml",
            "fig5-l.toml",
            "fig5-palm.toml",
        ],
    ),
    "heating": ("Heating (Supp. Fig.", ["heating-post.toml", "heating-x.toml"]),
}
FILES = [(panel, name) for panel, (_, names) in PANELS.items() for name in names]


def runs(name: str) -> list:
    """The validated scene of every run of a file: the scene itself, or each run of a sweep."""
    path = PAPER / name
    if not is_sweep(read_toml(path)):
        return [load_scene(path)]
    sweep = load_sweep(path)
    return [load_scene(sweep.scene_path, list(run.overrides)) for run in sweep.runs]


def first_comment(name: str) -> str:
    lines = (PAPER / name).read_text().splitlines()
    block = []
    for line in lines:
        if not line.startswith("#"):
            break
        block.append(line[1:].strip())
    return " ".join(block)


def light_from(direction) -> str:
    """The side a horizontal light comes from: '+x' for a light travelling along -x."""
    x, y, _ = direction
    axis, value = ("x", x) if abs(x) > abs(y) else ("y", y)
    return ("-" if value > 0 else "+") + axis


def azimuth(direction) -> float:
    """deg: the propagation direction's angle about +z from +x."""
    return math.degrees(math.atan2(direction[1], direction[0]))


def lit_time(light, duration: float) -> float:
    """s the light is on within the run."""
    if light.on is None:
        return duration
    return sum(min(b, duration) - min(a, duration) for a, b in light.on)


def test_every_panel_has_its_files_and_no_file_is_left_over():
    shipped = {p.name for p in PAPER.glob("*.toml")}
    wanted = {name for _, name in FILES}
    assert wanted <= shipped, f"missing: {sorted(wanted - shipped)}"
    assert shipped <= wanted, f"files of no panel: {sorted(shipped - wanted)}"


@pytest.mark.parametrize("panel, name", FILES, ids=[name for _, name in FILES])
def test_every_file_loads_names_its_panel_cites_the_paper_and_states_its_resolution(panel, name):
    assert runs(name)
    comment = first_comment(name)
    assert comment.startswith(PANELS[panel][0]), comment[:80]
    assert DOI in comment
    assert "Resolution: voxel" in comment
    assert "session" not in (PAPER / name).read_text().lower()


def test_sweeps_run_the_scene_beside_them():
    for _, name in FILES:
        path = PAPER / name
        if is_sweep(read_toml(path)):
            sweep = load_sweep(path)
            assert sweep.scene_path.parent == PAPER
            assert sweep.scene_path.name in {n for _, n in FILES}
            assert sweep.name == path.stem
            assert len({r.name for r in sweep.runs}) == len(sweep.runs)


def test_resolution_is_the_studys():
    coarse = {"fig5-v-x.toml", "fig5-v-y.toml", "fig5-palm.toml"}
    for _, name in FILES:
        for scene in runs(name):
            voxel = scene.simulation.voxel
            if name in coarse:
                assert voxel == 6.0, name
            elif name == "fig3f-edges.toml":
                assert 2.9 <= voxel <= 3.2  # fitted to each edge, see below
            else:
                assert voxel == 3.0, name


def test_fig2_four_facets_of_the_oblique_post_at_15_mw():
    scenes = runs("fig2-facets.toml")
    assert sorted(light_from(s.lights[0].direction) for s in scenes) == ["+x", "+y", "-x", "-y"]
    for s in scenes:
        post, light = s.structures[0], s.lights[0]
        assert (post.shape, post.size, post.height) == ("square", 30.0, 150.0)
        assert (post.director.theta, post.director.phi) == (55.0, 90.0)
        assert light.intensity == 15.0 and lit_time(light, s.simulation.duration) == 120.0
        side = light_from(light.direction)
        assert light.name == f"from-{'plus' if side[0] == '+' else 'minus'}-{side[1]}"


def test_fig3ab_dance_at_52_deg_and_115_mw_then_the_light_goes_off():
    (s,) = runs("fig3ab-dancing.toml")
    post, light = s.structures[0], s.lights[0]
    assert (post.shape, post.size, post.height, post.director.theta, post.director.phi) == (
        "square",
        30.0,
        150.0,
        52.0,
        90.0,
    )
    assert light.intensity == 115.0 and light_from(light.direction) == "+x"
    assert light.on == [(0.0, 150.0)] and s.simulation.duration == 300.0  # dark for the second half


def test_fig3c_the_mirrored_light_is_the_dance_mirrored_in_the_tilt_plane():
    a, b = runs("fig3c-mirrored.toml")
    da, db = a.lights[0].direction, b.lights[0].direction
    assert (db[0], db[1], db[2]) == (-da[0], da[1], da[2])  # x -> -x
    (dance,) = runs("fig3ab-dancing.toml")
    for s in (a, b):
        assert s.structures[0] == dance.structures[0]
        assert (s.lights[0].intensity, s.lights[0].on, s.simulation.duration) == (115.0, [(0.0, 150.0)], 300.0)


def test_fig3d_the_twelve_intensities_of_the_dancing_post():
    scenes = runs("fig3d-intensities.toml")
    assert [s.lights[0].intensity for s in scenes] == [
        1.0,
        2.5,
        4.8,
        9.0,
        12.6,
        15.8,
        24.8,
        42.1,
        66.2,
        90.0,
        103.8,
        115.0,
    ]
    for s in scenes:
        assert s.structures[0].director.theta == 52.0 and light_from(s.lights[0].direction) == "+x"


def test_fig3e_tilts_either_side_of_the_magic_angle_from_four_sides():
    magic = math.degrees(math.acos(1 / math.sqrt(3)))
    scenes = runs("fig3e-tilts.toml")
    cases = sorted((s.structures[0].director.theta, light_from(s.lights[0].direction)) for s in scenes)
    assert cases == sorted((t, side) for t in (45.0, 60.0) for side in ("+x", "-x", "+y", "-y"))
    assert min(t for t, _ in cases) < magic < max(t for t, _ in cases)
    for s in scenes:
        assert s.lights[0].intensity == 115.0 and lit_time(s.lights[0], s.simulation.duration) == 120.0


def test_fig3f_edges_at_theta_60_and_42_mw_each_a_whole_number_of_voxels():
    scenes = runs("fig3f-edges.toml")
    assert [s.structures[0].size for s in scenes] == [21.0, 25.0, 28.0, 32.0]
    for s in scenes:
        post, light = s.structures[0], s.lights[0]
        assert post.director.theta >= 60.0 and post.director.phi == 90.0
        assert light.intensity == 42.0 and light_from(light.direction) == "+x"
        cells = post.size / s.simulation.voxel
        assert abs(cells - round(cells)) < 1e-9
        assert abs(round(post.height / s.simulation.voxel) * s.simulation.voxel - 150.0) < 1.5  # um


def test_fig3g_temperatures_at_two_tilts_with_the_arrhenius_lifetime():
    scenes = runs("fig3g-temperature.toml")
    cases = sorted((s.simulation.temperature, s.structures[0].director.theta) for s in scenes)
    assert cases == sorted((t, theta) for t in (65.0, 85.0, 105.0) for theta in (60.0, 45.0))
    for s in scenes:
        assert s.material.tau == "arrhenius"
        assert s.lights[0].intensity == 115.0 and s.lights[0].on == [(0.0, 60.0)]
        assert s.simulation.duration == 180.0 and s.simulation.temperature_schedule is None


def test_fig3h_three_40_s_pulses_with_dark_periods_of_5_to_60_s():
    scenes = runs("fig3h-onoff.toml")
    dark = []
    for s in scenes:
        on = s.lights[0].on
        assert len(on) == 3 and all(b - a == 40.0 for a, b in on)
        gaps = {on[k + 1][0] - on[k][1] for k in range(2)}
        assert len(gaps) == 1
        dark.append(gaps.pop())
        assert s.simulation.duration == on[-1][1] + dark[-1]  # the run ends after its third dark period
        assert s.structures[0].director.theta == 55.0 and s.lights[0].intensity == 115.0
    assert dark == [5.0, 15.0, 30.0, 60.0]
    (cycling,) = runs("fig3h-cycling-100x.toml")
    on = cycling.lights[0].on
    assert len(on) == 100 and all((a, b) == (100.0 * k, 100.0 * k + 40.0) for k, (a, b) in enumerate(on))
    assert cycling.simulation.duration == 10000.0 and cycling.lights[0].intensity == 115.0


def _z_posts(array):
    post = array.post
    return (post.shape, post.size, post.height, post.director.theta) == ("circle", 30.0, 150.0, 0.0)


def _lamp_pair(light):
    return light.lamp_pair and light.half_angle == 1.0 and light.intensity == 42.0 and light.direction[2] == 0.0


def test_fig4a_pairs_lit_at_a_small_angle():
    scenes = runs("fig4a-pairs.toml")
    assert [s.structures[0].spacing for s in scenes] == [45.0, 55.0, 65.0, 130.0]
    for s in scenes:
        pair, light = s.structures[0], s.lights[0]
        assert (pair.layout, pair.count, pair.angle) == ("string", 2, 0.0) and _z_posts(pair)
        assert _lamp_pair(light)
        delta = azimuth(light.direction)
        assert delta != 0.0 and abs(delta) <= 5.0
        assert delta == pytest.approx(3.0, abs=1e-9)


def test_fig4b_ten_posts_at_78_um_lit_along_the_string():
    (s,) = runs("fig4b-string.toml")
    string, light = s.structures[0], s.lights[0]
    assert (string.layout, string.count, string.spacing, string.angle) == ("string", 10, 78.0, 0.0)
    assert _z_posts(string) and _lamp_pair(light)
    assert azimuth(light.direction) == 0.0 and s.simulation.duration == 240.0


def test_supp29_the_fig4b_string_with_the_lamp_rotated_by_delta():
    (string,) = runs("fig4b-string.toml")
    scenes = runs("supp29-delta.toml")
    deltas = [azimuth(s.lights[0].direction) for s in scenes]
    assert deltas == pytest.approx([0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0], abs=1e-9)
    for s, delta in zip(scenes, deltas):
        assert math.hypot(*s.lights[0].direction) == pytest.approx(1.0, abs=1e-12)
        assert s.lights[0].name == f"delta{delta:g}deg"
        assert s.structures == string.structures and _lamp_pair(s.lights[0])
        assert s.simulation.duration == string.simulation.duration


def test_fig4c_the_6_by_6_array_along_the_row_and_the_diagonal():
    nearest, diagonal = runs("fig4c-square-nearest.toml")[0], runs("fig4c-square-diagonal.toml")[0]
    for s in (nearest, diagonal):
        array = s.structures[0]
        assert (array.layout, array.rows, array.cols, array.spacing) == ("square", 6, 6, 75.0) and _z_posts(array)
        assert _lamp_pair(s.lights[0]) and s.simulation.duration == 240.0
    assert azimuth(nearest.lights[0].direction) == 0.0
    assert azimuth(diagonal.lights[0].direction) == pytest.approx(45.0)  # next-nearest: 75 sqrt 2 = 106 um


def test_fig4d_and_fig4e_radial_and_defective_arrays():
    (radial,) = runs("fig4d-radial.toml")
    assert radial.structures[0].layout == "radial" and radial.structures[0].center_post
    assert _z_posts(radial.structures[0]) and _lamp_pair(radial.lights[0])
    (defects,) = runs("fig4e-defects.toml")
    array = defects.structures[0]
    assert array.layout == "square" and len(array.missing) == 3
    assert all(0 <= r < array.rows and 0 <= c < array.cols for r, c in array.missing)
    assert _lamp_pair(defects.lights[0]) and azimuth(defects.lights[0].direction) == 0.0  # along a row


def test_supp30_strings_of_oblique_posts():
    scenes = runs("supp30-oblique-strings.toml")
    assert [s.structures[0].spacing for s in scenes] == [45.0, 50.0, 55.0]
    for s in scenes:
        post = s.structures[0].post
        assert (post.shape, post.size, post.director.theta, post.director.phi) == ("square", 30.0, 55.0, 90.0)
        assert azimuth(s.lights[0].direction) == 0.0  # along the string


def test_fig5_the_jointed_shapes():
    shapes = {name: runs(name)[0].structures[0] for name in PANELS["fig5"][1]}
    assert {s.type for s in shapes.values()} == {"jointed"}
    assert [shapes[n].shape for n in ("fig5-v-x.toml", "fig5-v-y.toml", "fig5-t.toml", "fig5-l.toml")] == [
        "V",
        "V",
        "T",
        "L",
    ]
    assert (shapes["fig5-v-x.toml"].director.phi, shapes["fig5-v-y.toml"].director.phi) == (0.0, 90.0)
    assert (shapes["fig5-x-centre.toml"].shape, shapes["fig5-x-centre.toml"].anchor) == ("X", "centre")
    assert (shapes["fig5-x-arm-end.toml"].shape, shapes["fig5-x-arm-end.toml"].anchor) == ("X", "arm_end")
    assert shapes["fig5-palm.toml"].shape == "palm"


def test_heating_above_the_nematic_isotropic_transition_without_light():
    for name in PANELS["heating"][1]:
        (s,) = runs(name)
        assert s.lights == []
        temperatures = [t for _, t in s.simulation.temperature_schedule]
        assert temperatures[0] == 60.0 and max(temperatures) > T_NEMATIC_ISOTROPIC
    assert runs("heating-post.toml")[0].structures[0].director.theta == 55.0
    x = runs("heating-x.toml")[0].structures[0]
    assert (x.shape, x.anchor) == ("X", "centre")
