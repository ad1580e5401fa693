"""The runs of a panel: its scene files expanded (a sweep into its runs), each run's scene with the
reproduction's overrides, run one after the other on one device (finished runs reused,
interrupted ones continued), and what each run's scene sets, in the physics' words.

Results go to ``<out>/<panel>/<run>.h5``, or ``<out>/<voxel>um/<panel>/<run>.h5`` when the voxel
is overridden, so that results at different resolutions never meet. Only the HDF5 result is
written (no USD, XDMF, plots or per-node fields: the measurements read the tip, the twist and
the surface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcewarp.reproduce.panel import PanelRun, ReproduceError

# What every run of a reproduction writes: the HDF5 result alone.
OUTPUT_OVERRIDES = ("output.usd=false", "output.xdmf=false", "output.plots=false", "output.fields=[]")


@dataclass
class PlannedRun:
    """A run to do: the scene file it comes from (name under the scenes folder), its name, its
    validated scene and the folder of its result."""

    scene_file: str
    name: str
    scene: object
    out_dir: Path

    @property
    def h5(self) -> Path:
        return self.out_dir / f"{self.name}.h5"


def voxel_text(voxel: float) -> str:
    return f"{voxel:g}um"


def panel_dir(out_dir: Path, panel_id: str, voxel: float | None) -> Path:
    """Folder of a panel's results (see the module docstring)."""
    return Path(out_dir) / voxel_text(voxel) / panel_id if voxel else Path(out_dir) / panel_id


def plan_panel(panel, scenes_dir: Path, out_dir: Path, voxel: float | None = None, overrides=()) -> list[PlannedRun]:
    """Every run of a panel with its validated scene. ReproduceError for a missing scene file;
    SceneError (a bad scene or sweep) names the file and the field."""
    from lcewarp.scene import is_sweep, load_scene, read_toml
    from lcewarp.sweep import load_sweep, toml_literal

    extra = list(OUTPUT_OVERRIDES)
    if voxel:
        extra.append(f"simulation.voxel={toml_literal(float(voxel))}")
    extra += list(overrides)
    folder = panel_dir(out_dir, panel.id, voxel)
    planned = []
    for file in panel.scenes:
        path = Path(scenes_dir) / file
        if not path.is_file():
            raise ReproduceError(f"panel {panel.id}: scene file {path} does not exist (use --scenes DIR)")
        if is_sweep(read_toml(path)):
            sweep = load_sweep(path, out_dir=folder)
            for run in sweep.runs:
                scene = load_scene(sweep.scene_path, [*run.overrides, *extra])
                planned.append(PlannedRun(file, run.name, scene, folder))
        else:
            scene = load_scene(path, extra)
            planned.append(PlannedRun(file, scene.simulation.name, scene, folder))
    names = [p.name for p in planned]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ReproduceError(f"panel {panel.id}: two runs share the name {repeated[0]} (simulation.name)")
    return planned


def execute(planned: PlannedRun, device: str, progress: bool = False, log=print) -> PanelRun:
    """Run one planned run (resume=True: a complete result is reused, an interrupted one
    continued). A result written for another scene (its scene file changed) or unreadable is
    run afresh. A failed step gives a PanelRun with status "failed: ..." and no result; Ctrl-C
    propagates (lcewarp.runner.RunInterrupted) with the file kept for the next attempt."""
    from lcewarp.record.hdf5 import open_for_append
    from lcewarp.runner import run
    from lcewarp.scene import scene_to_toml
    from lcewarp.simulation import StepFailed
    from lcewarp.sweep import disk_state

    planned.out_dir.mkdir(parents=True, exist_ok=True)
    state = disk_state(planned.h5, scene_to_toml(planned.scene))
    if state == "stale":
        log(f"  {planned.h5} was written for another scene (its scene file changed): running it afresh")
    if state in ("stale", "unusable"):
        planned.h5.unlink()
    elif state == "partial":
        open_for_append(planned.h5).close()  # a killed writer's file is made writable again
    params = scene_parameters(planned.scene)
    try:
        result = run(planned.scene, device=device, out_dir=planned.out_dir, resume=True, progress=progress)
    except StepFailed as err:
        return PanelRun(planned.scene_file, planned.name, params, None, None, f"failed: {err}")
    status = "reused" if result.nothing_to_do else "resumed" if result.resumed_at is not None else "ran"
    return PanelRun(planned.scene_file, planned.name, params, result, arms_of(planned, params), status)


def finished(planned: PlannedRun) -> PanelRun | None:
    """The run as its complete result on disk holds it, or None (absent, partial, another scene)."""
    from lcewarp.runner import Result
    from lcewarp.scene import scene_to_toml
    from lcewarp.sweep import disk_state

    if disk_state(planned.h5, scene_to_toml(planned.scene)) != "complete":
        return None
    params = scene_parameters(planned.scene)
    result = Result.from_file(planned.h5, nothing_to_do=True)
    return PanelRun(planned.scene_file, planned.name, params, result, arms_of(planned, params), "reused")


# -- what a scene sets -----------------------------------------------------------------------


def light_side(direction) -> str:
    """Where the light comes from: "+x", "-x", "+y", "-y" for a light along an axis (a light from
    +x travels along -x), else its azimuth "from <deg> deg"."""
    d = -np.asarray(direction, dtype=np.float64)[:2]
    if not np.linalg.norm(d) > 0:
        return "above"
    azimuth = math.degrees(math.atan2(d[1], d[0]))
    for side, angle in (("+x", 0.0), ("+y", 90.0), ("-x", 180.0), ("-y", -90.0)):
        if abs((azimuth - angle + 180.0) % 360.0 - 180.0) < 1e-6:
            return side
    return f"from {azimuth:.4g} deg"


def _director_angles(director) -> tuple[float, float]:
    """(theta, phi) deg of a DirectorAngles or a director vector."""
    if isinstance(director, tuple):
        d = np.asarray(director, dtype=np.float64) / np.linalg.norm(director)
        return math.degrees(math.acos(max(-1.0, min(1.0, d[2])))), math.degrees(math.atan2(d[1], d[0]))
    return float(director.theta), float(director.phi)


def _wrap(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


def scene_parameters(scene) -> dict:
    """What a run's scene sets, in the physics' words: voxel um, duration s, temperature degC,
    temperature_schedule; the first light's light_direction (propagation), light_from, intensity
    mW/cm^2, light_on ([[start, end]] s or None: always on); the first structure's structure
    (type), shape, size um, height um, theta and phi deg (posts and arrays); layout, spacing um,
    count, angle deg and delta deg (the light's azimuth from the array axis) of an array;
    the jointed shape's shape, width um, arm_length um and anchor."""
    sim = scene.simulation
    p = {
        "voxel": sim.voxel,
        "duration": sim.duration,
        "temperature": sim.temperature,
        "temperature_schedule": sim.temperature_schedule,
        "light_direction": None,
    }
    if scene.lights:
        light = scene.lights[0]
        p.update(
            light_direction=tuple(float(v) for v in light.direction),
            light_from=light_side(light.direction),
            intensity=light.intensity,
            light_on=[[float(a), float(b)] for a, b in light.on] if light.on is not None else None,
        )
    s = scene.structures[0]
    p["structure"] = s.type
    template = s.post if s.type == "array" else s if s.type == "post" else None
    if template is not None:
        theta, phi = _director_angles(template.director)
        p.update(shape=template.shape, size=template.size, height=template.height, theta=theta, phi=phi)
    if s.type == "array":
        p.update(layout=s.layout, spacing=s.spacing, count=s.count, angle=s.angle)
        if p["light_direction"] is not None:
            d = p["light_direction"]
            p["delta"] = _wrap(math.degrees(math.atan2(d[1], d[0])) - s.angle)
    if s.type == "jointed":
        p.update(shape=s.shape, width=s.width, arm_length=s.arm_length, anchor=s.anchor)
    return p


# -- jointed shapes: the arm ends ------------------------------------------------------------


def arms_of(planned: PlannedRun, params: dict) -> dict | None:
    """The arm-end trajectories of a run whose first structure is a jointed shape, else None."""
    if params.get("structure") != "jointed":
        return None
    return arm_trajectories(planned.h5, planned.scene.structures[0], planned.scene.simulation.voxel)


def arm_trajectories(h5_path: Path, section, voxel: float) -> dict:
    """Arm ends and joint of a jointed shape (structure 0) from its result's surface nodes:
    rest_ends (A, 2) um and rest_joint (2,) um (lab); ends (T, A, 3) and joint (T, 3) um, the mean
    displacement of the surface nodes within width / 2 of each point; director (3,) lab unit;
    anchored (A,) whether an arm end lies at the anchor (held, so it cannot move)."""
    from lcewarp.record.hdf5 import open_for_reading

    shape = section.geometry()
    rest_ends = shape.to_lab(shape.arm_ends())
    rest_joint = shape.to_lab(np.zeros(2))
    with open_for_reading(h5_path) as f:
        T = int(f["time"].shape[0])
        nodes = np.asarray(f["surface_nodes"][()])
        keep = np.asarray(f["structure_of_node"][()])[nodes] == 0
        rest = np.asarray(f["rest_positions"][()])[nodes]
        moved = np.asarray(f["surface_positions"][:T], dtype=np.float64)
    rest, moved = rest[keep], moved[:, keep]
    radius = max(section.width / 2.0, 1.5 * voxel)

    def displacement(point):
        near = np.linalg.norm(rest[:, :2] - point, axis=1) <= radius
        if not near.any():
            near = np.argsort(np.linalg.norm(rest[:, :2] - point, axis=1))[:4]
        return (moved[:, near] - rest[near]).mean(axis=1)

    anchor = shape.anchor_point(section.anchor, voxel, section.anchor_arm)[:2]
    anchor_radius = section.width / 2.0 if section.anchor_radius is None else section.anchor_radius
    return {
        "rest_ends": rest_ends,
        "rest_joint": rest_joint,
        "ends": np.stack([displacement(e) for e in rest_ends], axis=1),
        "joint": displacement(rest_joint),
        "director": shape.vector_to_lab(section.director_vector()),
        "anchored": np.linalg.norm(rest_ends - anchor, axis=1) <= anchor_radius + section.width / 2.0,
    }
