"""Reduced models: the analytic bimorph (SPEC Model 2) and the discrete array model (Model 3).

    result = lcewarp.run(scene)          # simulation.model = "analytic" | "discrete" lands here

Both are faster tiers of the same scenes as the finite-element model (``model = "fem"``): they
take the posts (``type = "post"`` and the posts of ``type = "array"``), lights, material and the
``[reduced]`` section (lcewarp/reduced/config.py), and give the same output contract: a
:class:`lcewarp.runner.Result` and, with write_files, the HDF5 result (tip, twist, a surface mesh of
tilted prisms or cylinders per post for the USD stage and the plots; no hexes, so no XDMF).

- ``analytic`` (analytic.py): each square post on its own, the layer of depth l_B behind each lit
  face bends and shears the post (closed form or section balance); numpy, microseconds per frame.
- ``discrete`` (discrete.py): cylinders as disk stacks, triangular shadows between posts, force
  integral over the lit area, springs, Runge-Kutta in time; Warp kernels over posts and disks.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PostArray", "run_reduced", "scene_lights", "scene_material", "scene_posts"]


@dataclass
class PostArray:
    """The posts of a scene as the reduced models see them. names (P,); centers (P, 2) um (base
    centres); sizes (P,) um (edge of a square, diameter of a circle or polygon); heights (P,) um;
    shapes (P,) "square" | "circle" | "polygon"; directors (P, 3) unit; phis (P,) deg (the director's
    azimuth as given, used for the tilt plane of z-aligned posts)."""

    names: list
    centers: np.ndarray
    sizes: np.ndarray
    heights: np.ndarray
    shapes: list
    directors: np.ndarray
    phis: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def from_arrays(cls, centers, size=30.0, height=150.0, shape="circle", director=(0.0, 0.0, 1.0), names=None):
        """Posts from centre coordinates (P, 2) um and shared or per-post size/height (um)."""
        centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
        P = len(centers)
        d = np.broadcast_to(np.asarray(director, dtype=np.float64), (P, 3)).copy()
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return cls(
            list(names) if names is not None else [f"post{k}" for k in range(P)],
            centers,
            np.broadcast_to(np.asarray(size, dtype=np.float64), (P,)).copy(),
            np.broadcast_to(np.asarray(height, dtype=np.float64), (P,)).copy(),
            [shape] * P if isinstance(shape, str) else list(shape),
            d,
            np.degrees(np.arctan2(d[:, 1], d[:, 0])),
        )


def scene_posts(scene) -> PostArray:
    """Every post of the scene in result order: ``type = "post"`` structures and the posts of
    ``type = "array"`` structures (via their ``expand()``); other structure types are refused."""
    from lcewarp.scene import SceneError

    names = scene.structure_names()
    sections = []
    for k, s in enumerate(scene.structures):
        kind = getattr(s, "type", "post")
        if kind == "post":
            sections.append(s)
        elif hasattr(s, "expand"):
            sections += list(s.expand()[1])
        else:
            raise SceneError(
                f"structures[{k}]: simulation.model = {scene.simulation.model!r} handles posts and arrays "
                f"of posts, not type = {kind!r}; use model = 'fem'"
            )
    if len(names) != len(sections):
        raise SceneError(f"the scene names {len(names)} structures but lays out {len(sections)} posts")
    directors = np.array([s.director_vector() for s in sections], dtype=np.float64).reshape(-1, 3)
    phis = np.array(
        [
            s.director.phi if hasattr(s.director, "phi") else math.degrees(math.atan2(d[1], d[0]))
            for s, d in zip(sections, directors)
        ],
        dtype=np.float64,
    )
    return PostArray(
        names=names,
        centers=np.array([s.center for s in sections], dtype=np.float64).reshape(-1, 2),
        sizes=np.array([s.size for s in sections], dtype=np.float64),
        heights=np.array([s.height for s in sections], dtype=np.float64),
        shapes=[s.shape for s in sections],
        directors=directors,
        phis=phis,
    )


def scene_lights(scene) -> list:
    """The scene's lights as :class:`lcewarp.light.DirectionalLight` (lamp pairs expanded)."""
    from lcewarp.light import DirectionalLight, lamp_pair

    lights = []
    for k, l in enumerate(scene.lights):
        name = l.name or f"light{k}"
        on = [tuple(iv) for iv in l.on] if l.on is not None else None
        lights += (
            lamp_pair(l.direction, l.intensity, l.half_angle, on, name)
            if l.lamp_pair
            else [DirectionalLight(l.direction, l.intensity, on, name)]
        )
    return lights


def scene_material(scene):
    """:class:`lcewarp.material.Material` of the scene's [material] section."""
    from lcewarp.material import Material

    m = scene.material
    return Material(
        kappa=m.kappa, mu=m.mu, Im=m.Im, alpha_ratio=m.alpha_ratio, beta=m.beta, beer_length=m.beer_length, tau=m.tau
    )


def run_reduced(scene, device=None, out_dir: Path = Path("results"), write_files: bool = True, progress: bool = False):
    """Run a scene with simulation.model = "analytic" or "discrete"; returns a
    :class:`lcewarp.runner.Result` (time s, tip (T, P, 3) um, twist (T, P) deg, fields per surface
    node) and, with write_files, ``<out_dir>/<name>.h5`` plus the USD stage and plots as the scene's
    [output] asks (no XDMF: the reduced models have no hexes)."""
    from lcewarp.runner import Result, RunGuard, RunInterrupted, _progress, frame_times
    from lcewarp.scene import SceneError

    model = scene.simulation.model
    posts, lights, material = scene_posts(scene), scene_lights(scene), scene_material(scene)
    if model == "analytic":
        from lcewarp.reduced.analytic import AnalyticEngine

        engine = AnalyticEngine(scene, posts, lights, material)
        device_name = "cpu (numpy)"
    elif model == "discrete":
        from lcewarp.device import resolve_device
        from lcewarp.reduced.discrete import DiscreteEngine

        try:
            device_name = resolve_device(device or scene.simulation.device)
        except ValueError as err:
            raise SceneError(f"simulation.device: {err}") from None
        engine = DiscreteEngine(scene, posts, lights, material, device_name)
    else:
        raise SceneError(f"run_reduced: simulation.model = {model!r} is not a reduced model")

    fields = list(dict.fromkeys(scene.output.fields))
    times = frame_times(scene.simulation.duration, scene.output.frame_every)
    h5_path = Path(out_dir) / f"{scene.simulation.name}.h5"
    writer = None
    if write_files:
        from lcewarp.record.hdf5 import ResultWriter

        writer = ResultWriter(h5_path, _header(scene, engine, posts, lights, fields, device_name))
    recorded = {k: [] for k in ("time", "tip", "twist")}
    recorded_fields = {n: [] for n in fields}
    guard = RunGuard(writer, _progress(progress, scene, float(times[-1]), 0.0))
    with guard:
        for t in times:
            engine.advance(float(t))
            _record(engine, float(t), lights, fields, writer, recorded, recorded_fields)
            if guard.bar is not None:
                guard.bar.update(float(t), time.perf_counter() - guard.start)
        guard.complete = True
    files = {}
    if write_files:
        files["h5"] = h5_path
        if scene.output.usd:
            from lcewarp.record.usd import write_usd

            files["usd"] = write_usd(h5_path)
        if scene.output.plots:
            from lcewarp.record.plots import plot_result

            files["plots"] = plot_result(h5_path) + engine.extra_plots(h5_path)
    result = Result(
        name=scene.simulation.name,
        time=np.array(recorded["time"]),
        tip=np.array(recorded["tip"]).reshape(-1, len(posts), 3),
        twist=np.array(recorded["twist"]).reshape(-1, len(posts)),
        structure_names=posts.names,
        rest_centers=posts.centers,
        fields={n: np.array(v) for n, v in recorded_fields.items()},
        effects=engine.effects,
        files=files,
        wall_time=guard.wall,
        complete=guard.complete,
        device=device_name,
    )
    if guard.interrupted is not None:
        raise RunInterrupted(result) from guard.interrupted
    return result


def _record(engine, t, lights, fields, writer, recorded, recorded_fields) -> None:
    from lcewarp.record.hdf5 import Frame

    tip, twist, x, trans, intensity = engine.snapshot()
    values = {"positions": x, "trans_fraction": trans, "intensity": intensity}
    frame = Frame(
        time=t,
        tip=tip,
        twist=twist,
        surface_positions=x.astype(np.float32),
        surface_trans_fraction=trans.astype(np.float32),
        light_on=np.array([l.is_on(t) for l in lights], dtype=np.int8),
        positions=x,
        trans_fraction=trans,
        fields={n: values[n] for n in fields},
    )
    if writer is not None:
        writer.append(frame)
    recorded["time"].append(t)
    recorded["tip"].append(tip)
    recorded["twist"].append(twist)
    for n in fields:
        recorded_fields[n].append(values[n])


def _header(scene, engine, posts, lights, fields, device_name):
    import warp as wp

    from lcewarp import __version__
    from lcewarp.record.hdf5 import ResultHeader
    from lcewarp.scene import scene_to_toml

    s = engine.surface
    attrs = {
        "name": scene.simulation.name,
        "scene": scene_to_toml(scene),
        "lcewarp_version": __version__,
        "warp_version": wp.__version__,
        "device": device_name,
        "dt": scene.simulation.dt,
        "duration": scene.simulation.duration,
        "frame_every": scene.output.frame_every,
        "effects": json.dumps(engine.effects),
        "model": scene.simulation.model,
        "reduced_parameters": json.dumps(engine.parameters()),
    }
    return ResultHeader(
        rest_positions=s.rest,
        hexes=np.zeros((0, 8), dtype=np.int32),
        structure_of_node=s.post,
        structure_names=posts.names,
        rest_centers=posts.centers,
        surface_nodes=np.arange(len(s.rest)),
        surface_quads=s.quads,
        structure_of_quad=s.quad_post,
        light_directions=[l.direction for l in lights],
        light_intensities=[l.intensity for l in lights],
        light_names=[l.name for l in lights],
        light_on_intervals=[l.on for l in lights],
        fields=fields,
        attrs=attrs,
    )
