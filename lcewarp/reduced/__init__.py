"""Reduced models: the analytic bimorph (Supplementary Model 2) and the discrete array model (Model 3).

    result = lcewarp.run(scene)          # simulation.model = "analytic" | "discrete" runs these

Both are faster tiers of the same scenes as the finite-element model (``model = "fem"``): they
take the posts (``type = "post"`` and the posts of ``type = "array"``), lights, material and the
``[reduced]`` section (lcewarp/reduced/config.py), and give the same output contract: a
:class:`lcewarp.runner.Result` and, with write_files, the HDF5 result (tip, twist, a surface mesh of
tilted prisms or cylinders per post for the USD stage, the XDMF surface grid and the plots; no hexes).

- ``analytic`` (analytic.py): each square post on its own, the layer of depth l_B behind each lit
  face bends and shears the post (closed form or section balance); numpy, microseconds per frame.
- ``discrete`` (discrete.py): cylinders as disk stacks, triangular shadows between posts, force
  integral over the lit area, springs, Runge-Kutta in time; Warp kernels over posts and disks.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from lcewarp.record.hdf5 import Frame

__all__ = ["PostArray", "ReducedEngine", "build_reduced", "scene_posts"]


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


class ReducedEngine:
    """A reduced model (:class:`AnalyticEngine` or :class:`DiscreteEngine`) as an engine of the
    runner's time loop (:class:`lcewarp.engine.Engine`). Its result holds a surface mesh of tilted
    prisms or cylinders per post and no hexes. Not resumable: a resumed run starts again from
    t = 0, which costs these models milliseconds to seconds."""

    resumable = False

    def __init__(self, scene, model, posts: PostArray, lights: list, device: str):
        self.scene, self.reduced_model, self.posts, self.lights, self.device = scene, model, posts, lights, device
        self.structure_names, self.rest_centers = posts.names, posts.centers
        self.device_label = device
        self.time = 0.0

    @property
    def effects(self) -> dict:
        return self.reduced_model.effects

    def geometry(self) -> dict:
        s = self.reduced_model.surface
        return dict(
            rest_positions=s.rest,
            hexes=np.zeros((0, 8), dtype=np.int32),
            structure_of_node=s.post,
            surface_nodes=np.arange(len(s.rest)),
            surface_quads=s.quads,
            structure_of_quad=s.quad_post,
        )

    def attributes(self) -> dict:
        return {"model": self.scene.simulation.model, "reduced_parameters": json.dumps(self.reduced_model.parameters())}

    def advance(self, t: float, on_step=None) -> None:
        self.reduced_model.advance(float(t))
        self.time = float(t)
        if on_step is not None:
            on_step(self.time)

    def frame(self, fields: list, checkpoint: bool = True) -> Frame:
        tip, twist, x, trans, intensity = self.reduced_model.snapshot()
        values = {"positions": x, "trans_fraction": trans, "intensity": intensity}
        return Frame(
            time=self.time,
            tip=np.asarray(tip).reshape(len(self.posts), 3),
            twist=np.asarray(twist).reshape(len(self.posts)),
            surface_positions=x.astype(np.float32),
            surface_trans_fraction=trans.astype(np.float32),
            light_on=np.array([light.is_on(self.time) for light in self.lights], dtype=np.int8),
            positions=x if checkpoint else None,
            trans_fraction=trans if checkpoint else None,
            fields={n: values[n] for n in fields},
        )

    def log(self) -> None:
        return None

    def restore(self, checkpoint) -> None:
        raise NotImplementedError("the reduced models start again from t = 0")

    def extra_plots(self, h5_path) -> list:
        return self.reduced_model.extra_plots(h5_path)


def build_reduced(scene, device: str | None = None) -> ReducedEngine:
    """The engine of a scene with simulation.model = "analytic" or "discrete" (device: the
    resolved Warp device of the discrete model; the analytic model runs in numpy)."""
    from lcewarp.light import scene_lights
    from lcewarp.material import Material
    from lcewarp.scene import SceneError

    model = scene.simulation.model
    posts, lights, material = scene_posts(scene), scene_lights(scene), Material.of_scene(scene)
    if model == "analytic":
        from lcewarp.reduced.analytic import AnalyticEngine

        return ReducedEngine(scene, AnalyticEngine(scene, posts, lights, material), posts, lights, "cpu (numpy)")
    if model == "discrete":
        from lcewarp.reduced.discrete_engine import DiscreteEngine

        return ReducedEngine(scene, DiscreteEngine(scene, posts, lights, material, device), posts, lights, device)
    raise SceneError(f"simulation.model = {model!r} is not a reduced model")
