"""Hard cases (scenes/hard) at CI resolution: stable, converged, no inverted element, the step
size checked against dt/4, return to rest, no drift over 100 cycles, kill -9 and resume.

Each scene is run coarsened (6 um voxels, smaller posts of the same aspect, shorter duration) so
the suite fits CI; the full-resolution scenes are for research runs.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import lcewarp
from lcewarp.record.hdf5 import read_result
from lcewarp.record.xdmf import write_xdmf
from lcewarp.scene import SceneError, load_scene

HARD = Path(__file__).resolve().parents[1] / "scenes" / "hard"
CPU = ['simulation.device="cpu"', "output.usd=false", "output.xdmf=false", "output.plots=false"]

# scene -> CI overrides (keys as for --set)
CASES = {
    "high-intensity-1000mW.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=40.0",
        "simulation.dt=2.0",
    ],
    "thin-post-15um.toml": [
        "simulation.voxel=3.0",
        "structures.0.size=6.0",
        "structures.0.height=60.0",
        "simulation.duration=40.0",
        "simulation.dt=4.0",
    ],
    "thick-post-50um.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=24.0",
        "structures.0.height=72.0",
        "simulation.duration=40.0",
        "simulation.dt=4.0",
    ],
    "big-step-dt10.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=80.0",
    ],
    "big-step-dt30.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=120.0",
    ],
    "hot-105C.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=80.0",
        "simulation.dt=4.0",
    ],
    "strong-coupling-beta3.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=40.0",
        "simulation.dt=4.0",
    ],
    "nearly-incompressible.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=40.0",
        "simulation.dt=4.0",
    ],
    "grazing-light.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=40.0",
        "simulation.dt=4.0",
    ],
    "axial-light.toml": [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=40.0",
        "simulation.dt=4.0",
    ],
    "anchored-arm-end.toml": [
        "simulation.voxel=6.0",
        "structures.0.arm_length=60.0",
        "structures.0.width=18.0",
        "structures.0.thickness=18.0",
        "structures.0.anchor_radius=9.0",
        "simulation.duration=24.0",
        "simulation.dt=4.0",
    ],
    "dense-array.toml": ["simulation.voxel=6.0", "simulation.duration=24.0", "simulation.dt=4.0"]
    + [f"structures.{k}.size=12.0" for k in range(9)]
    + [f"structures.{k}.height=48.0" for k in range(9)]
    + [f"structures.{k}.center=[{16.0 * (k % 3)}, {16.0 * (k // 3)}]" for k in range(9)],
}


def ci_scene(name, extra=()):
    """The hard scene at CI size; frames every 4 s or every step if steps are longer."""
    overrides = CPU + ["output.frame_every=30.0"] + CASES[name] + list(extra)
    scene = load_scene(HARD / name, overrides)
    if any(o.startswith("output.frame_every") for o in extra):
        return scene
    return load_scene(HARD / name, overrides + [f"output.frame_every={max(4.0, scene.simulation.dt)}"])


def run(name, extra=()):
    return lcewarp.run(ci_scene(name, extra), write_files=False)


def test_every_hard_scene_has_a_ci_case():
    assert {p.name for p in HARD.glob("*.toml")} == set(CASES) | {"cycling-100x.toml"}


@pytest.mark.parametrize("name", sorted(CASES))
def test_hard_case_is_stable_converged_and_resolved_in_time(name):
    result = run(name)
    log = result.log
    assert result.complete
    assert np.all(np.isfinite(result.tip)) and np.all(np.isfinite(result.twist))
    assert log.min_jacobian > 0.0  # no inverted element after any solve
    assert log.energy_increases == 0  # every equilibrium solve descended monotonically
    assert np.abs(result.tip).max() > 0.01  # the light did act
    # The scene's dt against dt/4: the tip trajectories agree within 2 um, or the run warned.
    coarse = ci_scene(name)
    dt = coarse.simulation.dt
    fine = lcewarp.run(
        ci_scene(name, [f"simulation.dt={dt / 4}", f"output.frame_every={coarse.output.frame_every}"]),
        write_files=False,
    )
    assert np.allclose(fine.time, result.time)
    gap = np.linalg.norm(fine.tip - result.tip, axis=2).max()
    assert gap < 2.0 or log.step_warnings, f"dt = {dt} s: tip differs from dt/4 by {gap:.2f} um without a warning"


def test_surface_march_follows_the_march_through_the_dense_array():
    """The dense array's posts shade each other under oblique light while shadow edges sweep over
    them: with the surface march (interpolated light at each post's surface) the run stays stable
    and every tip within 0.02 um of the exact march's (measured 0.0007 um of 1.5 um)."""
    runs = {t: run("dense-array.toml", [f'simulation.light_transport="{t}"']) for t in ("march", "surface_march")}
    surface = runs["surface_march"]
    assert surface.complete and surface.log.min_jacobian > 0.0 and np.all(np.isfinite(surface.tip))
    assert np.linalg.norm(runs["march"].tip - runs["march"].tip[0], axis=-1).max() > 1.0
    assert np.linalg.norm(surface.tip - runs["march"].tip, axis=-1).max() < 0.02


def test_light_from_below_is_rejected_before_any_work():
    with pytest.raises(SceneError, match=r"lights\[0\].*below the substrate"):
        load_scene(HARD / "invalid" / "light-from-below.toml")


def test_posts_return_to_rest_after_the_light_goes_off():
    """1000 mW/cm^2 for 30 s, then dark for 15 tau (tau shortened to 10 s for CI): back to rest."""
    result = run("high-intensity-1000mW.toml", ["material.tau=10.0", "simulation.duration=180.0"])
    assert np.linalg.norm(result.tip[7, 0]) > 1.0  # it moved while lit (frame 7: t = 28 s)
    assert np.linalg.norm(result.tip[-1], axis=1).max() < 0.5
    assert result.log.steady_skips > 0  # relaxed dark steps cost nothing


def test_hundred_cycles_show_no_numerical_drift():
    """100 cycles of 40 s on / 60 s off: once the cycle is periodic (cis left over from the 60 s
    off with tau = 120 s settles within a few cycles), the last cycle repeats cycle 5 within 2%."""
    overrides = CPU + [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=36.0",
        "simulation.dt=20.0",
        "output.frame_every=20.0",
    ]
    result = lcewarp.run(load_scene(HARD / "cycling-100x.toml", overrides), write_files=False)
    assert result.complete and np.all(np.isfinite(result.tip))
    per_cycle = result.tip[1:, 0].reshape(100, 5, 3)  # frames at 20, 40, ..., 100 s of each cycle
    first_periodic, last = per_cycle[4], per_cycle[99]
    scale = np.linalg.norm(first_periodic, axis=1).max()
    assert np.linalg.norm(last - first_periodic, axis=1).max() < 0.02 * scale
    # The very first cycle starts from fresh material: it differs by the leftover cis, physically.
    assert result.log.min_jacobian > 0.0


def test_cpu_runs_are_deterministic():
    a = run("grazing-light.toml")
    b = run("grazing-light.toml")
    assert np.array_equal(a.tip, b.tip) and np.array_equal(a.twist, b.twist)


def test_kill_9_keeps_every_frame_and_resume_finishes(tmp_path):
    scene = tmp_path / "long.toml"
    scene.write_text((HARD / "grazing-light.toml").read_text())
    overrides = CPU + [
        "simulation.voxel=6.0",
        "structures.0.size=12.0",
        "structures.0.height=60.0",
        "simulation.duration=120.0",
        "simulation.dt=1.0",
        "output.frame_every=1.0",
        'simulation.name="long"',
    ]
    args = [sys.executable, "-m", "lcewarp", "run", str(scene), "--out", str(tmp_path / "out"), "-q"]
    for o in overrides:
        args += ["--set", o]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    h5 = tmp_path / "out" / "long.h5"
    deadline = time.time() + 120
    frames = 0
    while time.time() < deadline and proc.poll() is None:
        if h5.exists():
            try:
                with h5py.File(h5, "r", libver="latest", swmr=True) as f:
                    frames = f["time"].shape[0]
            except OSError:
                frames = 0
            if frames >= 8:
                break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with h5py.File(h5, "r", swmr=True) as f:  # the way the README opens a killed run's file
        kept = f["time"].shape[0]
        assert kept >= 8 and np.all(np.diff(f["time"][:kept]) > 0)
        assert f["tip"].shape[0] >= kept and np.all(np.isfinite(f["tip"][:kept]))
        assert f["status/complete"][0] == 0
    # The project's readers open it as it is, and leave it as it is.
    before = h5.read_bytes()
    assert len(read_result(h5)["time"]) == kept
    assert write_xdmf(h5).exists()
    assert h5.read_bytes() == before
    done = subprocess.run(args + ["--resume"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    reference = lcewarp.run(load_scene(scene, overrides), write_files=False)
    with h5py.File(h5, "r") as f:
        assert f["status/complete"][0] == 1
        assert np.array_equal(f["time"][...], reference.time)
        assert np.array_equal(f["tip"][...], reference.tip)
