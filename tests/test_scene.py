"""Scene files: every shipped scene validates; bad input fails early with a message naming the field."""

from pathlib import Path

import pytest

from lcewarp.scene import SceneError, load_scene, scene_to_toml

# Every scene file (sweep tables under scenes/sweeps are not scenes: tests/test_sweep.py checks them).
SCENES = sorted(
    p
    for p in (Path(__file__).resolve().parents[1] / "scenes").rglob("*.toml")
    if "sweeps" not in p.parts and "invalid" not in p.parts
)


def minimal(**sections):
    data = {"structures": [{"type": "post", "size": 12.0, "height": 30.0}], "lights": [{"direction": [-1.0, 0.0, 0.0]}]}
    data.update(sections)
    return data


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_shipped_scenes_validate_and_round_trip(path):
    scene = load_scene(path)
    import tomllib

    assert load_scene(tomllib.loads(scene_to_toml(scene))) == scene


def test_defaults_come_from_the_spec():
    s = load_scene(minimal())
    assert (s.material.kappa, s.material.mu, s.material.Im, s.material.alpha_ratio) == (28.0, 0.57, 30.0, 0.175)
    assert (s.material.beer_length, s.material.tau, s.simulation.voxel) == (5.0, 120.0, 3.0)


BAD = [
    ({"simulation": {"dt": -1.0}}, "simulation.dt"),
    ({"simulation": {"dt": float("nan")}}, "finite"),
    ({"simulation": {"duration": float("inf")}}, "simulation.duration"),
    ({"simulation": {"bogus": 1}}, "simulation.bogus"),
    ({"simulation": {"device": "gpu7"}}, "simulation.device"),
    ({"simulation": {"model": "magic"}}, "simulation.model"),
    ({"simulation": {"dt": 10.0, "duration": 5.0}}, "must not exceed duration"),
    ({"simulation": {"voxel": 50.0}}, "larger than the post size"),
    ({"simulation": {"preconditioner": "amg"}}, "simulation.preconditioner"),
    ({"simulation": {"light_transport": "monte-carlo"}}, "simulation.light_transport"),
    ({"simulation": {"light_cutoff": 0.5}}, "simulation.light_cutoff"),
    ({"simulation": {"stiffness_precision": "float16"}}, "simulation.stiffness_precision"),
    ({"material": {"mu": 0.0}}, "material.mu"),
    ({"material": {"Im": 2.0}}, "material.Im"),
    ({"material": {"tau": "forever"}}, "material.tau"),
    ({"material": {"beta": "three"}}, "material.beta"),
    ({"effects": {"shadowing": "sometimes"}}, "effects.shadowing"),
    ({"structures": []}, "structures"),
    ({"structures": [{"type": "post", "size": -3.0}]}, "structures[0].size"),
    ({"structures": [{"type": "tower"}]}, "structures[0]"),
    ({"structures": [{"type": "post", "shape": "polygon"}]}, "sides >= 3"),
    ({"structures": [{"type": "post", "director": [0.0, 0.0, 0.0]}]}, "non-zero length"),
    ({"structures": [{"type": "post", "director": {"theta": 200.0}}]}, "theta"),
    ({"structures": [{"type": "post", "center": [0.0, 0.0]}, {"type": "post", "center": [10.0, 0.0]}]}, "overlap"),
    ({"lights": [{"direction": [0.0, 0.0, 0.0]}]}, "non-zero vector"),
    ({"lights": [{"direction": [0.0, 0.0, 1.0]}]}, "below the substrate"),
    ({"lights": [{"intensity": -5.0}]}, "lights[0].intensity"),
    ({"lights": [{"on": [[10.0, 5.0]]}]}, "start < end"),
    ({"lights": [{"on": [[0.0, 10.0], [5.0, 20.0]]}]}, "must not overlap"),
    ({"output": {"fields": ["stress"]}}, "output.fields"),
    ({"output": {"frame_every": 0.1}}, "shorter than simulation.dt"),
]


@pytest.mark.parametrize("sections,needle", BAD, ids=[n for _, n in BAD])
def test_bad_scenes_fail_with_a_named_field(sections, needle):
    with pytest.raises(SceneError) as err:
        load_scene(minimal(**sections))
    assert needle in str(err.value)


def test_overrides_set_nested_values_and_list_items():
    s = load_scene(
        minimal(),
        ["simulation.dt=0.5", "lights.0.intensity=42.1", "structures.0.director.theta=45", 'simulation.name="renamed"'],
    )
    assert s.simulation.dt == 0.5 and s.lights[0].intensity == 42.1
    assert s.structures[0].director.theta == 45 and s.simulation.name == "renamed"
    with pytest.raises(SceneError, match="KEY=VALUE"):
        load_scene(minimal(), ["simulation.dt"])
    with pytest.raises(SceneError, match="out of range"):
        load_scene(minimal(), ["lights.3.intensity=1"])


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation\nname = 1")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(bad)


def test_more_malformed_scenes_fail_early():
    """Together with BAD above: over 30 distinct malformed scenes, each a SceneError naming its field."""
    cases = [
        ({"structures": 3}, "structures"),
        ({"structures": [{"type": "post", "center": [float("nan"), 0.0]}]}, "structures[0].center"),
        ({"lights": [{"intensity": "bright"}]}, "lights[0].intensity"),
        ({"output": {"dir": 5}}, "output.dir"),
        ({"simulation": {"name": "has spaces"}}, "simulation.name"),
        ({"material": {"tau": -3.0}}, "material.tau"),
        ({"effects": {"mechanics": "maybe"}}, "effects.mechanics"),
        ({"simulation": {"temperature_schedule": [[0.0, 60.0], [0.0, 80.0]]}}, "increase"),
        ({"simulation": {"temperature_schedule": [[0.0, 95.0]]}}, "T_NI"),
        ({"bogus_section": {}}, "bogus_section"),
    ]
    for sections, needle in cases:
        with pytest.raises(SceneError) as err:
            load_scene(minimal(**sections))
        assert needle in str(err.value), (sections, str(err.value))
    assert len(BAD) + len(cases) >= 30


def test_a_mesh_beyond_device_memory_is_refused_before_voxelizing():
    from lcewarp.preflight import estimated_hexes
    from lcewarp.runner import build

    scene = load_scene(
        minimal(
            simulation={"voxel": 0.01, "device": "cpu"}, structures=[{"type": "post", "size": 30.0, "height": 150.0}]
        )
    )
    assert estimated_hexes(scene) > 1e11
    with pytest.raises(SceneError, match="GiB"):
        build(scene, "cpu")


def test_files_named_by_a_scene_are_relative_to_it(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "centres.csv").write_text("x,y\n0,0\n100,0\n")
    scene = tmp_path / "sub" / "custom.toml"
    scene.write_text(
        '[[structures]]\ntype = "array"\nlayout = "custom"\nfile = "centres.csv"\n'
        "post = { size = 12.0, height = 30.0 }\n"
    )
    s = load_scene(scene)
    assert Path(s.structures[0].file) == (tmp_path / "sub" / "centres.csv").resolve()
    assert len(s.structure_names()) == 2


@pytest.mark.parametrize(
    "sections,needle",
    [
        ({"simulation": {"voxel": True}}, "simulation.voxel = true: must be a number, not true"),
        ({"lights": [{"intensity": True}]}, "lights[0].intensity = true: must be a number, not true"),
        ({"simulation": {"dt": "0.5"}}, 'simulation.dt = "0.5": must be a number (without quotes)'),
        ({"output": {"usd": 1}}, "output.usd = 1: must be true or false"),
        ({"structures": [{"type": "post", "sides": 4.0, "shape": "polygon"}]}, "sides = 4.0: must be a whole number"),
        ({"lights": [{"on": [[0.0, False]]}]}, "lights[0].on[0][1] = false: must be a number, not false"),
    ],
)
def test_numbers_and_flags_are_strict(sections, needle):
    with pytest.raises(SceneError) as err:
        load_scene(minimal(**sections))
    assert needle in str(err.value)


def test_integers_are_fine_numbers():
    s = load_scene(
        minimal(simulation={"duration": 90, "dt": 2, "voxel": 3}, lights=[{"intensity": 42}], output={"frame_every": 2})
    )
    assert (s.simulation.duration, s.simulation.dt, s.lights[0].intensity) == (90.0, 2.0, 42.0)
    assert isinstance(s.simulation.duration, float)


UNFRIENDLY = (
    "DirectorAngles",
    "constrained-float",
    "tuple[",
    "Input should",
    "Value error",
    "Extra inputs",
    "Field req",
)


@pytest.mark.parametrize(
    "sections,expected",
    [
        ({"simulaton": {}}, "simulaton: unknown key; did you mean 'simulation'? (allowed here: simulation, material"),
        ({"simulation": {"durration": 3.0}}, "simulation.durration: unknown key; did you mean 'duration'?"),
        ({"structures": [{"type": "post", "sizee": 3.0}]}, "structures[0].sizee: unknown key; did you mean 'size'?"),
        ({"structures": [{"type": "post", "director": "up"}]}, 'structures[0].director = "up": must be a table'),
        ({"structures": [{"type": "post", "director": [1.0, 0.0]}]}, "must be a list of 3 numbers"),
        ({"structures": [{"type": "post", "director": {"theta": 200.0}}]}, "director.theta = 200.0: must be less"),
        ({"material": {"tau": "soon"}}, "material.tau = \"soon\": must be a number or 'arrhenius'"),
        ({"structures": [{"type": "tower"}]}, "structures[0].type = \"tower\": must be 'post', 'array', 'jointed' or"),
        ({"structures": [{"size": 3.0}]}, "structures[0].type is required"),
        ({"structures": [{"type": "mesh"}]}, "structures[0].file is required"),
        ({"simulation": {"name": "a b"}}, 'simulation.name = "a b": may hold only letters, digits'),
        ({"simulation": {"model": "magic"}}, "simulation.model = \"magic\": must be 'fem', 'analytic' or 'discrete'"),
    ],
)
def test_messages_speak_the_scene_file(sections, expected):
    with pytest.raises(SceneError) as err:
        load_scene(minimal(**sections))
    text = str(err.value)
    assert expected in text
    assert not any(word in text for word in UNFRIENDLY), text
    assert text.count("\n") == 0  # one problem, one line


def test_unknown_keys_list_the_allowed_ones():
    with pytest.raises(SceneError) as err:
        load_scene(minimal(simulation={"zzz": 1}))
    allowed = str(err.value).split("allowed here: ")[1].rstrip(")").split(", ")
    assert allowed[:3] == ["name", "duration", "dt"] and "did you mean" not in str(err.value)


def test_bad_override_paths_are_scene_errors():
    with pytest.raises(SceneError, match=r"lights is a list \(use an index 0..0\), not a table: it has no key 'x'"):
        load_scene(minimal(), ["lights.x.intensity=3"])
    with pytest.raises(SceneError, match=r"simulation.duration is a value \(180.0\), not a table"):
        load_scene(minimal(simulation={"duration": 180.0}), ["simulation.duration.x=3"])
    with pytest.raises(SceneError, match="dotted key"):
        load_scene(minimal(), ["simulation..dt=3"])


def test_binary_files_and_sweep_files_are_refused(tmp_path):
    garbage = tmp_path / "g.toml"
    garbage.write_bytes(bytes(range(256)))
    with pytest.raises(SceneError, match="is not a text file"):
        load_scene(garbage)
    sweep = Path(__file__).resolve().parents[1] / "scenes" / "sweeps" / "temperature.toml"
    with pytest.raises(SceneError, match=r"is a sweep file \(it has a \[sweep\] table\): run it with lcewarp sweep"):
        load_scene(sweep)


def test_geometry_checks_can_come_after_the_size_estimate():
    from lcewarp.scene import check_geometry

    two = minimal(structures=[{"type": "post", "center": [0.0, 0.0]}, {"type": "post", "center": [10.0, 0.0]}])
    with pytest.raises(SceneError, match="overlap"):
        load_scene(two)
    scene = load_scene(two, geometry=False)  # fields only: nothing laid out
    with pytest.raises(SceneError, match=r"structures\[0\] and structures\[1\] overlap"):
        check_geometry(scene, "two.toml")
    missing = minimal(structures=[{"type": "array", "layout": "string", "count": 2, "spacing": 50.0, "missing": [7]}])
    with pytest.raises(SceneError, match="missing"):
        check_geometry(load_scene(missing, geometry=False))


def test_checking_a_scene_never_voxelizes_beyond_this_machine(monkeypatch):
    import lcewarp.geometry.jointed as jointed

    monkeypatch.setattr(jointed.JointedShape, "cells", lambda *a, **k: pytest.fail("voxelized"))
    with pytest.raises(SceneError) as err:
        load_scene(minimal(structures=[{"type": "jointed", "shape": "T", "voxel": 0.01}]))
    assert "voxels of 0.01 um over its" in str(err.value) and "use a larger voxel" in str(err.value)
    with pytest.raises(SceneError, match="10,000,000,000 posts"):
        load_scene(
            minimal(structures=[{"type": "array", "layout": "square", "rows": 100000, "cols": 100000, "spacing": 50.0}])
        )
