"""Parameter sweeps on dask.distributed: a sweep on two CPU workers equals the runs done one by one;
a worker killed mid-run is replaced and its run resumes to the same bits; failed runs are retried
(bounded) and reported; restarting a finished sweep submits nothing; bad sweeps fail before any work.

Scenes are tiny (a 6x6x12 um post of 6 um voxels, 8 s at dt = 2 s) so that every run takes a
fraction of a second on a 2-core CPU; the worker processes load Warp's cached CPU kernels.
"""

import argparse
import csv
import dataclasses
import os
import shutil
import sys
import textwrap

import cloudpickle
import numpy as np
import pytest

pytest.importorskip("distributed")

from distributed import WorkerPlugin  # noqa: E402
from hdf5_readers import objects_hdf5_1_14_cannot_open, record_writes  # noqa: E402

import lcewarp  # noqa: E402
from lcewarp import cli  # noqa: E402
from lcewarp import sweep as sweeping  # noqa: E402
from lcewarp.cli import sweep as sweep_cli  # noqa: E402
from lcewarp.record.hdf5 import read_result  # noqa: E402
from lcewarp.sweep import SweepError, load_sweep, run_sweep  # noqa: E402

# The worker plugins below are defined here: ship them to the workers by value, not by module name.
cloudpickle.register_pickle_by_value(sys.modules[__name__])

TINY_SCENE = """
[simulation]
name = "tiny"
duration = 8.0
dt = 2.0
voxel = 6.0
device = "cpu"

[[structures]]
type = "post"
size = 6.0
height = 12.0
director = { theta = 55.0, phi = 90.0 }

[[lights]]
direction = [-1.0, 0.0, -0.2]
intensity = 200.0

[output]
frame_every = 2.0
usd = false
xdmf = false
plots = false
"""


def write_sweep(folder, body, name="tiny-sweep"):
    """A sweep file ``<folder>/<name>.toml`` on the tiny scene, output under ``<folder>/out``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "tiny.toml").write_text(TINY_SCENE)
    path = folder / f"{name}.toml"
    path.write_text(
        f'scene = "tiny.toml"\n\n[output]\ndir = "{(folder / "out").as_posix()}"\n\n' + textwrap.dedent(body)
    )
    return path


GRID = """
[sweep]
mode = "grid"
fixed = ["simulation.duration=6.0"]

[sweep.parameters]
"lights.0.intensity" = [50.0, 200.0]
"structures.0.director.theta" = [45.0, 60.0]
"""

LIST = """
[sweep]
mode = "list"

[sweep.parameters]
"lights.0.intensity" = [30.0, 120.0, 240.0]
"""


def one_by_one(sweep):
    """The sweep's runs done one after another in this process, without files."""
    return {
        r.name: lcewarp.run(sweep.scene_path, overrides=list(r.overrides), device="cpu", write_files=False)
        for r in sweep.runs
    }


def assert_same_as(sweep, reference):
    for run in sweep.runs:
        data = read_result(run.h5)
        ref = reference[run.name]
        assert data["status/complete"][0] == 1
        assert np.array_equal(data["time"], ref.time), run.name
        assert np.array_equal(data["tip"], ref.tip), run.name  # the CPU is deterministic: the same bits
        assert np.array_equal(data["twist"], ref.twist), run.name


@pytest.fixture(scope="module")
def client():
    """Two single-threaded worker processes, shared by the tests that inject faults."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
        Client(cluster) as c,
    ):
        yield c


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A 2 x 2 grid sweep run to the end on a LocalCluster of two CPU workers (the default path:
    run_sweep starts and closes the cluster itself)."""
    path = write_sweep(tmp_path_factory.mktemp("grid"), GRID)
    return path, run_sweep(path, workers=2, device="cpu", progress=False, log=lambda *a: None)


def test_sweep_on_two_workers_equals_the_runs_one_by_one(finished):
    path, result = finished
    sweep = result.sweep
    assert [r.name for r in sweep.runs] == [
        "tiny-sweep__lights.0.intensity_50.0__structures.0.director.theta_45.0",
        "tiny-sweep__lights.0.intensity_50.0__structures.0.director.theta_60.0",
        "tiny-sweep__lights.0.intensity_200.0__structures.0.director.theta_45.0",
        "tiny-sweep__lights.0.intensity_200.0__structures.0.director.theta_60.0",
    ]
    assert set(result.statuses.values()) == {"ran"} and result.submitted == 4 and not result.failed
    assert all(r.h5 == sweep.out_dir / r.name / f"{r.name}.h5" for r in sweep.runs)
    reference = one_by_one(sweep)
    assert_same_as(sweep, reference)
    assert all(len(ref.time) == 4 for ref in reference.values())  # fixed: duration = 6 s, frames 0, 2, 4, 6 s

    # The summary holds each run's values and scalars, computed from its trajectory.
    with open(result.files["csv"]) as f:
        rows = {r["run"]: r for r in csv.DictReader(f)}
    import h5py

    with h5py.File(result.files["h5"], "r") as f:
        runs = [v.decode() for v in f["run"][...]]
        max_tip, final_tip, max_twist = f["max_tip_um"][...], f["final_tip_um"][...], f["max_twist_deg"][...]
        intensity = f["parameters/lights.0.intensity"][...]
        assert f["max_tip_um"].attrs["units"] == "um" and f["wall_time_s"].attrs["units"] == "s"
        assert np.array_equal(f[f"trajectories/{runs[0]}/tip"][...], reference[runs[0]].tip)
    for k, name in enumerate(runs):
        ref = reference[name]
        magnitude = np.linalg.norm(ref.tip[:, 0], axis=1)
        assert max_tip[k] == magnitude.max() and np.array_equal(final_tip[k], ref.tip[-1, 0])
        assert max_twist[k] == np.abs(ref.twist[:, 0]).max()
        row = rows[name]
        assert (
            row["status"] == "ran"
            and float(row["lights.0.intensity"]) == intensity[k] == sweep.runs[k].values["lights.0.intensity"]
        )
        assert float(row["max_tip_time_s"]) == ref.time[magnitude.argmax()]
        assert float(row["max_tip_um"]) == pytest.approx(magnitude.max(), rel=1e-8)
        assert float(row["wall_time_s"]) > 0 and row["attempts"] == "1" and row["error"] == ""
    assert max_tip[2] > max_tip[0]  # more light, more bending
    assert result.files["plot"].stat().st_size > 10_000


def test_restarting_a_finished_sweep_does_no_work(finished, client, monkeypatch, tmp_path):
    path, result = finished

    def no_cluster(*args, **kwargs):
        raise AssertionError("a finished sweep must not start or connect to a cluster")

    monkeypatch.setattr(sweeping.cluster, "local_cluster", no_cluster)
    monkeypatch.setattr(sweeping.cluster, "connect", no_cluster)
    again = run_sweep(path, workers=2, device="cpu", progress=False)
    assert set(again.statuses.values()) == {"reused"} and again.submitted == 0

    # Also when handed a live client: count what reaches it.
    submissions = []
    original = type(client).submit
    monkeypatch.setattr(
        type(client), "submit", lambda self, *a, **k: submissions.append(k.get("key")) or original(self, *a, **k)
    )
    again = run_sweep(path, client=client, progress=False)
    assert submissions == [] and set(again.statuses.values()) == {"reused"}
    with open(again.files["csv"]) as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["reused"] * 4

    # A copy with one result removed and one cut back to an interrupted run redoes only those two:
    # the removed one from the start, the cut one from its last frame, to the same bits.
    import h5py

    out = tmp_path / "copy"
    shutil.copytree(result.sweep.out_dir, out)
    gone, cut = result.sweep.runs[1], result.sweep.runs[2]
    (out / gone.name / f"{gone.name}.h5").unlink()
    with h5py.File(out / cut.name / f"{cut.name}.h5", "a", libver="latest") as f:
        f["status/complete"][0] = 0
    again = run_sweep(path, out_dir=out, client=client, progress=False)
    assert len(submissions) == 2 and all(k.startswith((gone.name + "-", cut.name + "-")) for k in submissions)
    assert again.statuses == {r.name: "ran" if r in (gone, cut) else "reused" for r in result.sweep.runs}
    resumed = {r["run"]: r["resumed"] for r in again.rows}
    assert resumed[cut.name] and not resumed[gone.name]
    for run in (gone, cut):
        assert np.array_equal(read_result(out / run.name / f"{run.name}.h5")["tip"], read_result(run.h5)["tip"])


def test_sweep_files_hold_no_hdf5_object_newer_than_1_14(finished, monkeypatch, tmp_path):
    """ParaView and HDF5-1.14 tools open a sweep's files: the summary is written with object
    versions bounded to 1.14, and VTK's own HDF5 (1.14) opens every group, dataset and attribute
    of the summary and of every run's result."""
    import h5py

    _, result = finished
    reports = {r.name: sweeping.read_trajectory(r.h5) for r in result.sweep.runs}
    writes = record_writes(monkeypatch)
    files = sweeping.write_summary(dataclasses.replace(result.sweep, out_dir=tmp_path), result.rows, reports)
    assert [name for name, _ in writes] == [str(files["h5"])]
    assert all(high <= h5py.h5f.LIBVER_V114 for _, (low, high) in writes), writes
    for path in (files["h5"], result.files["h5"], *(r.h5 for r in result.sweep.runs)):
        assert objects_hdf5_1_14_cannot_open(path) == [], path


class KillOnSecondStep(WorkerPlugin):
    """Worker plugin: the first worker to take a second time step of its process exits on the spot
    (os._exit, like a crash or an OOM kill), mid-run; a marker file makes it happen once."""

    name = "kill-on-second-step"

    def __init__(self, marker):
        self.marker = str(marker)

    def setup(self, worker):
        from lcewarp.simulation import Simulation

        self.original = original = Simulation.step
        marker, steps = self.marker, [0]

        def step(sim, state, dt):
            steps[0] += 1
            if steps[0] == 2:
                try:
                    os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    pass
                else:
                    os._exit(17)
            return original(sim, state, dt)

        Simulation.step = step

    def teardown(self, worker):
        from lcewarp.simulation import Simulation

        Simulation.step = self.original


class FailRuns(WorkerPlugin):
    """Worker plugin: runs named in ``always`` raise every time; runs in ``once`` raise on their
    first attempt only (a marker file per run); runs in ``invalid`` raise a SceneError."""

    name = "fail-runs"

    def __init__(self, always, once, invalid, folder):
        self.always, self.once, self.invalid, self.folder = set(always), set(once), set(invalid), str(folder)

    def setup(self, worker):
        import lcewarp.runner

        self.original = original = lcewarp.runner.time_loop
        always, once, invalid, folder = self.always, self.once, self.invalid, self.folder

        def time_loop(engine, *args, **kwargs):
            from lcewarp.scene import SceneError

            name = engine.scene.simulation.name
            if name in invalid:
                raise SceneError(f"injected: {name} needs more memory than the device has")
            if name in always:
                raise RuntimeError(f"injected failure of {name}")
            if name in once:
                try:
                    os.close(os.open(os.path.join(folder, name + ".failed"), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    pass
                else:
                    raise RuntimeError(f"injected first-attempt failure of {name}")
            return original(engine, *args, **kwargs)

        lcewarp.runner.time_loop = time_loop

    def teardown(self, worker):
        import lcewarp.runner

        lcewarp.runner.time_loop = self.original


def test_a_worker_killed_mid_run_is_replaced_and_the_sweep_completes(client, tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, LIST))
    marker = tmp_path / "killed"
    client.register_plugin(KillOnSecondStep(marker))
    try:
        # Through the scheduler's address, as `lcewarp sweep --scheduler ADDRESS` connects.
        result = run_sweep(sweep, scheduler=client.scheduler.address, progress=False)
    finally:
        client.unregister_worker_plugin(KillOnSecondStep.name)
    assert marker.exists()  # a worker died mid-run
    assert set(result.statuses.values()) == {"ran"}
    # The scheduler moved the dead worker's run to a live worker (no retry of ours was needed),
    # which resumed it from its last frame on disk.
    assert result.attempts == {r.name: 1 for r in sweep.runs}
    assert sum(row["resumed"] for row in result.rows) == 1
    assert_same_as(sweep, one_by_one(sweep))


def test_failed_runs_are_retried_bounded_and_reported(client, tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, LIST.replace("240.0]", "240.0, 300.0]")))
    good, flaky, broken, invalid = (r.name for r in sweep.runs)
    client.register_plugin(FailRuns(always=[broken], once=[flaky], invalid=[invalid], folder=tmp_path))
    try:
        result = run_sweep(sweep, client=client, retries=1, progress=False)
    finally:
        client.unregister_worker_plugin(FailRuns.name)
    assert result.statuses == {good: "ran", flaky: "ran", broken: "failed", invalid: "failed"}
    assert result.failed == [broken, invalid]
    # A SceneError is not retried: the same input would fail the same way.
    assert result.attempts == {good: 1, flaky: 2, broken: 2, invalid: 1} and result.submitted == 6
    with open(result.files["csv"]) as f:
        rows = {r["run"]: r for r in csv.DictReader(f)}
    assert rows[broken]["status"] == "failed" and rows[broken]["error"] == f"RuntimeError: injected failure of {broken}"
    assert rows[invalid]["error"] == f"SceneError: injected: {invalid} needs more memory than the device has"
    assert rows[broken]["max_tip_um"] == "nan" and float(rows[flaky]["max_tip_um"]) > 0
    assert not sweep.runs[2].h5.exists()


def test_gpu_workers_are_pinned_one_gpu_each(monkeypatch):
    # No GPU here: pretend two are visible and check the plan and each worker's environment.
    monkeypatch.setattr(sweeping.cluster, "cuda_device_ids", lambda: ["0", "1"])
    assert sweeping.plan_workers("auto", None, 5) == ("cuda", ["0", "1"])
    assert sweeping.plan_workers("cuda", None, 1) == ("cuda", ["0"])  # never more workers than runs
    assert sweeping.plan_workers("cpu", 2, 5) == ("cpu", [None, None])
    with pytest.raises(SweepError, match="2 GPU"):
        sweeping.plan_workers("cuda", 3, 5)
    from distributed import Client

    def worker_env():
        return os.environ.get("CUDA_VISIBLE_DEVICES"), os.environ.get(sweeping.DEVICE_ENV)

    with sweeping.local_cluster("cuda", ["0", "1"], dashboard_address=":0") as cluster, Client(cluster) as c:
        c.wait_for_workers(2)
        info = c.scheduler_info()["workers"]
        assert sorted(w["nthreads"] for w in info.values()) == [1, 1]
        assert sorted(c.run(worker_env).values()) == [("0", "cuda:0"), ("1", "cuda:0")]
        # --device cpu still means the CPU on a pinned worker.
        assert set(c.run(sweeping.worker_device, "cpu").values()) == {"cpu"}
    with sweeping.local_cluster("cpu", [None], dashboard_address=":0") as cluster, Client(cluster) as c:
        assert list(c.run(worker_env).values()) == [("", None)]  # CPU workers see no GPU


BAD = [
    ('sceen = "tiny.toml"\n[sweep.parameters]\n"lights.0.intensity" = [1.0]\n', ["sceen", "Extra inputs"]),
    ('[sweep]\nmode = "grid"\n[sweep.parameters]\n', ["sweep.parameters", "at least 1"]),
    (
        '[sweep]\nmode = "zigzag"\n[sweep.parameters]\n"lights.0.intensity" = [1.0]\n',
        ["sweep.mode", "'grid' or 'list'"],
    ),
    (
        '[sweep]\nmode = "list"\n[sweep.parameters]\n"lights.0.intensity" = [1.0, 2.0]\n"simulation.dt" = [1.0]\n',
        ["one length", "lights.0.intensity: 2, simulation.dt: 1"],
    ),
    ('[sweep.parameters]\n"simulation.name" = ["a", "b"]\n', ["simulation.name", "name_template"]),
    ('[sweep.parameters]\n"lights..0" = [1.0]\n', ["not a dotted scene key"]),
    ('[sweep.parameters]\n"lights.0.intensity" = [1.0, 2.0, 1.0]\n', ["'lights.0.intensity' repeats the value(s) 1.0"]),
    (
        '[sweep]\nname_template = "{sweep}-{intensity}"\n[sweep.parameters]\n"lights.0.intensity" = [1.0]\n',
        ["unknown placeholder {intensity}"],
    ),
    (
        '[sweep]\nname_template = "{sweep}"\n[sweep.parameters]\n"lights.0.intensity" = [1.0, 2.0]\n',
        ["both named 'tiny-sweep'"],
    ),
    (
        '[sweep]\nfixed = ["simulation.dt"]\n[sweep.parameters]\n"lights.0.intensity" = [1.0]\n',
        ["sweep.fixed", "expected KEY=VALUE"],
    ),
    # Bad values fail in the expanded run's scene, naming the run, its values and the field.
    (
        '[sweep.parameters]\n"lights.0.intensity" = [10.0, -1.0]\n',
        [
            "1 of 2 run(s)",
            "run tiny-sweep__lights.0.intensity_-1.0 (lights.0.intensity = -1.0)",
            "lights[0].intensity = -1.0",
            "greater than or equal to 0",
        ],
    ),
    ('[sweep.parameters]\n"lights.3.intensity" = [10.0]\n', ["lights.3.intensity = 10.0", "index 3 is out of range"]),
    ('[sweep.parameters]\n"lights.0.intensty" = [10.0]\n', ["lights[0].intensty", "unknown key; did you mean"]),
    ('[sweep.parameters]\n"simulation.dt" = [1.0, 20.0]\n', ["simulation.dt = 20.0", "must not exceed duration"]),
]


@pytest.mark.parametrize("body, expected", BAD, ids=[str(k) for k in range(len(BAD))])
def test_bad_sweeps_fail_before_any_work_naming_the_key(body, expected, tmp_path, monkeypatch):
    def no_cluster(*args, **kwargs):
        raise AssertionError("an invalid sweep must not start a cluster")

    monkeypatch.setattr(sweeping.cluster, "local_cluster", no_cluster)
    (tmp_path / "tiny.toml").write_text(TINY_SCENE)
    path = tmp_path / "tiny-sweep.toml"
    path.write_text(body if body.startswith("sceen") else 'scene = "tiny.toml"\n' + body)
    with pytest.raises(SweepError) as err:
        run_sweep(path, device="cpu", progress=False)
    for text in expected:
        assert text in str(err.value), str(err.value)
    assert not (tmp_path / "results").exists()


def test_missing_scene_and_results_of_another_scene_are_refused(finished, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('scene = "nowhere.toml"\n[sweep.parameters]\n"lights.0.intensity" = [1.0]\n')
    with pytest.raises(SweepError, match="nowhere.toml.*relative to the sweep file"):
        load_sweep(path)
    # The finished grid's output with a changed fixed value: same run names, different scenes.
    grid_path, result = finished
    changed = grid_path.with_name("changed.toml")
    text = grid_path.read_text().replace("simulation.duration=6.0", "simulation.duration=4.0")
    changed.write_text(text.replace('scene = "tiny.toml"', 'scene = "tiny.toml"\nname = "tiny-sweep"'))
    with pytest.raises(SweepError, match="4 result file.*different scene"):
        run_sweep(changed, device="cpu", progress=False)


def test_cli_dry_run_lists_the_runs_and_a_finished_sweep_reports_reuse(finished, capsys, monkeypatch):
    path, result = finished
    parser = argparse.ArgumentParser(prog="lcewarp")
    sweep_cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["sweep", str(path), "--dry-run"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "tiny-sweep: 4 run(s) (grid of lights.0.intensity, structures.0.director.theta)" in out
    assert out.count("done (reused)") == 4 and "0 to run, 4 done" in out

    monkeypatch.setattr(sweeping, "local_cluster", lambda *a, **k: pytest.fail("nothing to run"))
    args = parser.parse_args(["sweep", str(path), "--device", "cpu", "--workers", "2", "--retries", "0", "-q"])
    assert args.func(args) == 0
    assert "4 run(s): 4 reused; 0 task(s) submitted" in capsys.readouterr().out
    for bad in (["--retries", "-1"], ["--workers", "0"], ["--device", "gpu"]):
        with pytest.raises(SystemExit):
            parser.parse_args(["sweep", str(path), *bad])
    args = parser.parse_args(["sweep", str(path), "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"])
    with pytest.raises(SweepError, match="--workers sizes the local cluster"):
        args.func(args)
    with pytest.raises(SystemExit):
        parser.parse_args(["sweep", str(path.with_name("absent.toml"))])
    bad = path.with_name("bad.toml")
    bad.write_text('scene = "tiny.toml"\n[sweep.parameters]\n"lights.0.intensity" = [-5.0]\n')
    assert cli.main(["sweep", str(bad)]) == 2  # a SweepError is printed, exit status 2, as `lcewarp run` does
    assert "lights[0].intensity = -5.0" in capsys.readouterr().err


def test_shipped_sweeps_expand_to_the_study_series():
    from pathlib import Path

    scenes = Path(__file__).resolve().parents[1] / "scenes"
    intensity = load_sweep(scenes / "paper" / "fig3d-intensities.toml")
    assert [r.values["lights.0.intensity"] for r in intensity.runs] == [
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
    assert intensity.runs[5].name == "fig3d-intensities__lights.0.intensity_15.8"
    assert intensity.scene_path.name == "fig3d-base.toml"
    tilt = load_sweep(scenes / "sweeps" / "director-tilt.toml")
    assert [r.name for r in tilt.runs] == [f"director-tilt__theta{t}deg" for t in ("45.0", "52.0", "55.0", "60.0")]
    temperature = load_sweep(scenes / "paper" / "fig3g-temperature.toml")
    # A grid of the temperatures by two tilts: each temperature twice, in the order written.
    assert [r.values["simulation.temperature"] for r in temperature.runs][::2] == [65.0, 85.0, 105.0]
