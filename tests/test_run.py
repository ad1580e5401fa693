"""Running scenes end to end: HDF5 round trip, API without files, interruption and resume."""

import h5py
import numpy as np
import pytest

import lcewarp
from lcewarp.record.hdf5 import read_result
from lcewarp.runner import RunInterrupted
from lcewarp.simulation import Simulation


def tiny_scene(name="tiny", duration=12.0, **output):
    out = {
        "frame_every": 2.0,
        "fields": ["trans_fraction", "intensity", "positions"],
        "usd": False,
        "xdmf": False,
        "plots": False,
    }
    out.update(output)
    return {
        "simulation": {"name": name, "duration": duration, "dt": 2.0, "voxel": 3.0, "device": "cpu"},
        "structures": [{"type": "post", "size": 6.0, "height": 30.0, "director": {"theta": 55.0, "phi": 90.0}}],
        "lights": [{"direction": [-1.0, 0.0, -0.2], "intensity": 200.0, "on": [[0.0, 8.0]]}],
        "output": out,
    }


def test_api_runs_without_touching_disk(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = lcewarp.run(tiny_scene(), write_files=False)
    assert list(tmp_path.iterdir()) == []
    assert result.complete and np.allclose(result.time, np.arange(0, 13, 2.0))
    assert result.tip.shape == (7, 1, 3) and result.twist.shape == (7, 1)
    assert result.fields["intensity"].shape == (7, result.fields["trans_fraction"].shape[1])
    assert np.all(result.tip[0] == 0) and np.linalg.norm(result.tip[4, 0]) > 0.1
    assert result.effects["mechanics"]["ran"] and not result.effects["temperature_dependence"]["ran"]


def test_hdf5_holds_what_the_run_returned(tmp_path):
    result = lcewarp.run(tiny_scene(), out_dir=tmp_path)
    data = read_result(result.files["h5"])
    assert np.array_equal(data["time"], result.time)
    assert np.array_equal(data["tip"], result.tip) and np.array_equal(data["twist"], result.twist)
    assert np.array_equal(data["fields/intensity"], result.fields["intensity"])
    assert data["attrs"]["format"] == "lcewarp-result" and data["status/complete"][0] == 1
    assert "[simulation]" in data["attrs"]["scene"] and data["effects"]["light_transport"]["ran"]
    surface = data["surface_nodes"]
    assert np.allclose(data["surface_positions"][-1], data["fields/positions"][-1][surface], atol=1e-5)
    assert data["light_on"][:, 0].tolist() == [1, 1, 1, 1, 0, 0, 0]
    # The tip is the top-face centroid displacement: check it against the stored positions.
    top = np.isclose(data["rest_positions"][:, 2], 30.0)
    tip = data["fields/positions"][:, top].mean(axis=1) - data["rest_positions"][top].mean(axis=0)
    assert np.allclose(tip, data["tip"][:, 0], atol=1e-12)
    with h5py.File(result.files["h5"], "r") as f:
        assert f["tip"].compression == "gzip"


def test_resume_after_interruption_gives_the_uninterrupted_result(tmp_path, monkeypatch):
    reference = lcewarp.run(tiny_scene(), out_dir=tmp_path / "ref")
    calls = {"n": 0}
    original = Simulation.step

    def interrupted_step(self, state, dt):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return original(self, state, dt)

    monkeypatch.setattr(Simulation, "step", interrupted_step)
    with pytest.raises(RunInterrupted) as stop:
        lcewarp.run(tiny_scene(), out_dir=tmp_path / "cut")
    assert len(stop.value.result.time) == 4  # frames at 0, 2, 4, 6 s
    partial = read_result(tmp_path / "cut" / "tiny.h5")
    assert len(partial["time"]) == 4 and partial["status/complete"][0] == 0
    monkeypatch.setattr(Simulation, "step", original)
    lcewarp.run(tiny_scene(), out_dir=tmp_path / "cut", resume=True)
    resumed = read_result(tmp_path / "cut" / "tiny.h5")
    assert np.array_equal(resumed["time"], reference.time)
    assert np.array_equal(resumed["tip"], reference.tip)  # the CPU is deterministic: same bits
    assert np.array_equal(resumed["fields/trans_fraction"], reference.fields["trans_fraction"])
    assert resumed["status/complete"][0] == 1


def kept_stiffness_scene(tangent):
    scene = tiny_scene(frame_every=4.0)
    scene["simulation"]["tangent"] = tangent
    return scene


def test_a_kept_stiffness_reaches_the_same_equilibria_with_fewer_assemblies():
    newton = lcewarp.run(kept_stiffness_scene("newton"), write_files=False)
    reuse = lcewarp.run(kept_stiffness_scene("reuse"), write_files=False)
    assert newton.log.stiffness_assemblies == newton.log.newton_iterations
    assert reuse.log.stiffness_assemblies < 0.7 * newton.log.stiffness_assemblies
    # Both converge to rtol 1e-6 on the true force residual: the same shapes to round-off of that.
    assert np.abs(newton.tip).max() > 0.1
    assert np.allclose(reuse.tip, newton.tip, rtol=0.0, atol=1e-4)
    assert np.allclose(reuse.twist, newton.twist, rtol=0.0, atol=1e-3)


def test_resume_with_a_kept_stiffness_gives_the_uninterrupted_result(tmp_path, monkeypatch):
    """Every frame forgets the kept stiffness, so a run resumed from a frame assembles where the
    uninterrupted run did: the same bits."""
    reference = lcewarp.run(kept_stiffness_scene("reuse"), out_dir=tmp_path / "ref")
    calls = {"n": 0}
    original = Simulation.step

    def interrupted_step(self, state, dt):
        calls["n"] += 1
        if calls["n"] == 4:  # after the step from 4 to 6 s, between the frames at 4 and 8 s
            raise KeyboardInterrupt
        return original(self, state, dt)

    monkeypatch.setattr(Simulation, "step", interrupted_step)
    with pytest.raises(RunInterrupted):
        lcewarp.run(kept_stiffness_scene("reuse"), out_dir=tmp_path / "cut")
    monkeypatch.setattr(Simulation, "step", original)
    lcewarp.run(kept_stiffness_scene("reuse"), out_dir=tmp_path / "cut", resume=True)
    resumed = read_result(tmp_path / "cut" / "tiny.h5")
    assert np.array_equal(resumed["tip"], reference.tip)
    assert np.array_equal(resumed["fields/positions"], reference.fields["positions"])


def sparse_checkpoint_scene(checkpoint_every):
    scene = tiny_scene(checkpoint_every=checkpoint_every)  # frames every 2 s, steps of 2 s
    scene["simulation"]["tangent"] = "reuse"
    return scene


def test_resume_from_a_checkpoint_frames_back_recomputes_them_to_the_same_bits(tmp_path, monkeypatch):
    """Checkpoints every third frame (output.checkpoint_every), a kept stiffness: stopped two frames
    past the checkpoint at 6 s, the file keeps all six frames; resuming drops the two, recomputes
    them from 6 s to the uninterrupted run's bits, and the solver's effort adds up as in one run."""
    reference = lcewarp.run(sparse_checkpoint_scene(6.0), out_dir=tmp_path / "ref")
    original = _interrupt_at_step(monkeypatch, 6)  # in the step from 10 to 12 s
    with pytest.raises(RunInterrupted):
        lcewarp.run(sparse_checkpoint_scene(6.0), out_dir=tmp_path / "cut")
    monkeypatch.setattr(Simulation, "step", original)
    cut = read_result(tmp_path / "cut" / "tiny.h5")
    assert cut["time"].tolist() == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    assert sorted(cut["checkpoint/time"].tolist()) == [0.0, 6.0]
    resumed = lcewarp.run(sparse_checkpoint_scene(6.0), out_dir=tmp_path / "cut", resume=True)
    assert resumed.resumed_at == 6.0
    stored = read_result(tmp_path / "cut" / "tiny.h5")
    assert np.array_equal(stored["time"], reference.time)
    assert np.array_equal(stored["tip"], reference.tip)
    assert np.array_equal(stored["fields/positions"], reference.fields["positions"])
    assert np.array_equal(stored["fields/trans_fraction"], reference.fields["trans_fraction"])
    for counter in ("mechanics_solves", "newton_iterations", "cg_iterations", "stiffness_assemblies", "substeps"):
        assert stored["log"][counter] == getattr(reference.log, counter)
    # The surface a frame stores is its nodes' positions, rounded to float32 (gathered on the device).
    surface = stored["surface_nodes"]
    assert np.array_equal(stored["surface_positions"], stored["fields/positions"][:, surface].astype(np.float32))
    assert np.array_equal(
        stored["surface_trans_fraction"], stored["fields/trans_fraction"][:, surface].astype(np.float32)
    )


def test_sparse_checkpoints_keep_the_stiffness_longer_and_the_same_equilibria():
    """A frame without a checkpoint keeps the stiffness: fewer assemblies, the same shapes to the
    solver's tolerance."""
    every = lcewarp.run(sparse_checkpoint_scene(None), write_files=False)
    sparse = lcewarp.run(sparse_checkpoint_scene(12.0), write_files=False)
    assert sparse.log.stiffness_assemblies < every.log.stiffness_assemblies
    assert np.abs(every.tip).max() > 0.1
    assert np.allclose(sparse.tip, every.tip, rtol=0.0, atol=1e-4)


def test_resume_refuses_a_different_scene(tmp_path):
    lcewarp.run(tiny_scene(duration=4.0), out_dir=tmp_path)
    with pytest.raises(lcewarp.scene.SceneError, match="different scene"):
        lcewarp.run(tiny_scene(duration=8.0), out_dir=tmp_path, resume=True)


def test_resume_drops_a_frame_written_after_the_last_checkpoint(tmp_path, monkeypatch):
    """A crash between extending `time` and writing the checkpoint, or inside the checkpoint: the
    frame past the newest complete checkpoint slot is dropped and recomputed, never resumed from
    a wrong state."""
    reference = lcewarp.run(tiny_scene(), write_files=False)
    calls = {"n": 0}
    original = Simulation.step

    def interrupted_step(self, state, dt):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self, state, dt)

    monkeypatch.setattr(Simulation, "step", interrupted_step)
    with pytest.raises(RunInterrupted):
        lcewarp.run(tiny_scene(), out_dir=tmp_path)
    monkeypatch.setattr(Simulation, "step", original)
    path = tmp_path / "tiny.h5"
    with h5py.File(path, "a", libver="latest") as f:  # a frame whose checkpoint never came
        for name in ("time", "tip", "twist"):
            d = f[name]
            d.resize(d.shape[0] + 1, axis=0)
            d[-1] = 99.0
        # ... and the writer died inside that checkpoint: state written into the slot it was
        # filling (the older one), the slot's time not yet.
        slot = int(np.argmin(f["checkpoint/time"][...]))
        f["checkpoint/positions"][slot] = np.nan
        f["checkpoint/trans_fraction"][slot] = 0.123
    lcewarp.run(tiny_scene(), out_dir=tmp_path, resume=True)
    resumed = read_result(path)
    assert np.array_equal(resumed["time"], reference.time)
    assert np.array_equal(resumed["tip"], reference.tip)


def _interrupt_at_step(monkeypatch, n):
    calls = {"n": 0}
    original = Simulation.step

    def interrupted_step(self, state, dt):
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt
        return original(self, state, dt)

    monkeypatch.setattr(Simulation, "step", interrupted_step)
    return original


def test_an_existing_result_is_replaced_only_when_asked(tmp_path, monkeypatch):
    first = lcewarp.run(tiny_scene(duration=4.0), out_dir=tmp_path)
    before = first.files["h5"].read_bytes()
    with pytest.raises(lcewarp.scene.SceneError, match="exists, a complete result; use --overwrite"):
        lcewarp.run(tiny_scene(duration=4.0), out_dir=tmp_path)
    assert first.files["h5"].read_bytes() == before
    again = lcewarp.run(tiny_scene(duration=4.0), out_dir=tmp_path, overwrite=True)
    assert again.complete and again.resumed_at is None and not again.nothing_to_do
    # An incomplete result points to --resume.
    original = _interrupt_at_step(monkeypatch, 2)
    with pytest.raises(RunInterrupted):
        lcewarp.run(tiny_scene(name="cut"), out_dir=tmp_path)
    monkeypatch.setattr(Simulation, "step", original)
    with pytest.raises(lcewarp.scene.SceneError, match=r"incomplete result \(2 frames\).*--resume"):
        lcewarp.run(tiny_scene(name="cut"), out_dir=tmp_path)


def test_resume_of_a_complete_run_leaves_the_file_byte_for_byte(tmp_path):
    first = lcewarp.run(tiny_scene(duration=4.0), out_dir=tmp_path)
    before = first.files["h5"].read_bytes()
    again = lcewarp.run(tiny_scene(duration=4.0), out_dir=tmp_path, resume=True)
    assert again.nothing_to_do and again.complete
    assert first.files["h5"].read_bytes() == before
    assert np.array_equal(again.tip, first.tip) and np.array_equal(again.time, first.time)
    assert again.wall_time == pytest.approx(first.wall_time)


def test_a_resumed_run_keeps_wall_time_and_log_cumulative(tmp_path, monkeypatch):
    reference = lcewarp.run(tiny_scene(), write_files=False)
    original = _interrupt_at_step(monkeypatch, 4)
    with pytest.raises(RunInterrupted):
        lcewarp.run(tiny_scene(), out_dir=tmp_path)
    monkeypatch.setattr(Simulation, "step", original)
    cut = read_result(tmp_path / "tiny.h5")
    resumed = lcewarp.run(tiny_scene(), out_dir=tmp_path, resume=True)
    assert resumed.resumed_at == pytest.approx(6.0) and resumed.frames_in_file == len(reference.time)
    assert np.array_equal(resumed.time, reference.time) and np.array_equal(resumed.tip, reference.tip)
    stored = read_result(tmp_path / "tiny.h5")
    assert stored["status/wall_time"][0] > cut["status/wall_time"][0] > 0.0
    assert stored["status/wall_time"][0] == pytest.approx(resumed.wall_time)
    # The solver's effort of both parts adds up to the uninterrupted run's (the same solves).
    for counter in ("mechanics_solves", "newton_iterations", "cg_iterations", "substeps", "chemistry_steps"):
        assert stored["log"][counter] == getattr(reference.log, counter) > cut["log"][counter]
