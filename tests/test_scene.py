"""Scene files: every shipped scene validates; bad input fails early with a message naming the field."""

from pathlib import Path

import pytest

from lcewarp.scene import SceneError, is_design, is_sweep, load_scene, read_toml, scene_to_toml

# Every scene file (sweep files, with a [sweep] table, and design files, with a [design] table, are
# not scenes: tests/test_sweep.py and tests/test_design.py check them).
SCENES = sorted(
    p
    for p in (Path(__file__).resolve().parents[1] / "scenes").rglob("*.toml")
    if "invalid" not in p.parts and not is_sweep(read_toml(p)) and not is_design(read_toml(p))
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
    ({"output": {"frame_every": 2.0, "checkpoint_every": 3.0}}, "output.checkpoint_every = 3.0 s is not a whole"),
    ({"output": {"frame_every": 2.0, "checkpoint_every": 1.0}}, "output.checkpoint_every = 1.0 s is not a whole"),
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
    from lcewarp.engine import build
    from lcewarp.preflight import estimated_hexes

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
