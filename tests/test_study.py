"""lcewarp study: error ladders, orders, Pareto front, outputs."""

import csv

import numpy as np

from lcewarp.study import pareto_front, run_study, trajectory_error


def test_trajectory_error_on_known_offsets():
    t = np.arange(5.0)
    ref = np.zeros((5, 2, 3))
    ref[:, 0, 0] = t  # post 0 moves along x; peak at the end
    a = ref.copy()
    a[:, 1, 1] = 0.5  # post 1 off by 0.5 um in y at every frame
    e = trajectory_error(t, a, np.zeros((5, 2)), t, ref, np.ones((5, 2)))
    assert e["tip_max_um"] == 0.5 and np.isclose(e["tip_rms_um"], 0.5 / np.sqrt(2))
    assert e["twist_max_deg"] == 1.0 and e["final_um"] == 0.5 and e["t_max_displacement_s"] == 0.0


def test_pareto_front():
    pts = [(1.0, 5.0), (2.0, 1.0), (3.0, 2.0), (0.5, 9.0), (4.0, 0.5)]
    assert sorted(pareto_front(pts)) == [0, 1, 3, 4]


def test_study_ladders_converge_and_write_their_table(tmp_path):
    scene = {
        "simulation": {"name": "tiny", "duration": 12.0, "dt": 2.0, "voxel": 6.0, "device": "cpu"},
        "structures": [{"type": "post", "size": 12.0, "height": 36.0, "director": {"theta": 55.0, "phi": 90.0}}],
        "lights": [{"direction": [-1.0, 0.0, -0.3], "intensity": 300.0}],
        "output": {"frame_every": 4.0},
    }
    path = tmp_path / "tiny.toml"
    from lcewarp.scene import load_scene, scene_to_toml

    path.write_text(scene_to_toml(load_scene(scene)))
    runs = run_study(path, ["dt", "coupling"], "cpu", tmp_path, progress=False)
    dt_err = [r.error["tip_max_um"] for r in runs if r.knob == "dt"]
    assert dt_err[-1] == 0.0 and all(a > b for a, b in zip(dt_err, dt_err[1:]))  # refining dt helps
    split, pc = [r.error["tip_max_um"] for r in runs if r.knob == "coupling"]
    assert split > 0.0 and pc == 0.0
    rows = list(csv.DictReader(open(tmp_path / "tiny_study.csv")))
    assert {row["knob"] for row in rows} == {"dt", "coupling"}  # "combined" needs two numeric knobs
    assert all(row["device"] == "CPU" for row in rows)
    assert (tmp_path / "tiny_study.png").stat().st_size > 10_000


def test_each_set_of_methods_is_warmed_up_once_before_it_is_timed(tmp_path, monkeypatch):
    """Compilation and module loading must not land on the first timed run: every set of methods
    runs two untimed steps first (on a coarser voxel), once, before its first timed run."""
    import lcewarp
    from lcewarp.scene import load_scene, scene_to_toml

    scene = {
        "simulation": {"name": "tiny", "duration": 8.0, "dt": 2.0, "voxel": 6.0, "device": "cpu"},
        "structures": [{"type": "post", "size": 12.0, "height": 36.0}],
        "lights": [{"direction": [-1.0, 0.0, -0.3], "intensity": 300.0}],
        "output": {"frame_every": 4.0},
    }
    path = tmp_path / "tiny.toml"
    path.write_text(scene_to_toml(load_scene(scene)))
    calls = []
    real_run = lcewarp.run

    def recording_run(s, **kwargs):
        calls.append((s.simulation.duration, s.simulation.voxel, s.simulation.stiffness_precision))
        return real_run(s, **kwargs)

    monkeypatch.setattr(lcewarp, "run", recording_run)
    run_study(path, ["dt", "precision"], "cpu", tmp_path, progress=False)
    warm = [k for k, c in enumerate(calls) if c[1] == 12.0]  # on the coarse voxel
    timed = [k for k, c in enumerate(calls) if c[1] == 6.0]
    assert len(warm) + len(timed) == len(calls) and len(timed) == 5 + 2
    # one warm-up per set of methods (float64: the dt ladder and precision float64; float32),
    # each before its first timed run
    assert sorted(calls[k][2] for k in warm) == ["float32", "float64"]
    for k in warm:
        assert k + 1 in timed and calls[k + 1][2] == calls[k][2]
        assert not any(calls[j][2] == calls[k][2] for j in timed if j < k)
        assert calls[k][0] == 2 * (8.0 if calls[k][2] == "float64" else 2.0)  # two steps of that setting's dt


def test_every_knob_ladder_loads_as_a_scene():
    """Each knob's values, coarse to fine, become overrides the scene loader accepts (and that
    reach the setting they name)."""
    from lcewarp.scene import load_scene
    from lcewarp.study import KNOBS, _override, ladders

    scene = load_scene("scenes/default.toml")
    ladder = ladders(scene)
    assert set(ladder) == set(KNOBS)
    assert all(a > b for a, b in zip(ladder["light_cutoff"], ladder["light_cutoff"][1:]))
    for knob in KNOBS:
        for value in ladder[knob]:
            loaded = load_scene("scenes/default.toml", _override(knob, value, scene))
            if knob == "light_cutoff":
                assert loaded.simulation.light_cutoff == value
