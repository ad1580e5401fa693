"""Scene files: TOML -> validated, typed scene (pydantic), with units and the study's defaults.

All validation lives here (the ``[[structures]]`` entries in lcewarp/scene_structures.py) and runs
before any heavy work; a bad scene raises :class:`SceneError` whose message names each offending
field as the file spells it, the value and what is allowed (lcewarp/scene_messages.py), one line
per problem. Numbers are strict: an integer is a fine float, true/false or "3" is an error.

    [simulation]  name, duration (s), dt (s), temperature (degC), voxel (um), model, device, coupling
    [material]    kappa, mu (MPa), Im, alpha_ratio, beta, beer_length (um), tau (s | "arrhenius")
    [effects]     mechanics, relaxation, photobleaching, shadowing ("auto" | true | false)
    [[structures]] type = "post": shape, size (um), height (um), center (um), director, sides, voxel, name
                   type = "array": layout (string | square | radial | gradient | custom), center, spacing (um),
                   count, angle (deg), rows, cols, rings, per_ring, arc_spacing, center_post, spacing_end,
                   centers, file, missing, post = {shape, size, height, director, sides}, overrides, voxel, name
                   type = "jointed": shape (T | L | V | X | palm), arm_length, width, thickness (um), joint_angle (deg),
                   fronds, trunk_length, center, rotation (deg), director, anchor, anchor_arm, anchor_radius, voxel
                   type = "mesh": file, scale, rotate (deg), center, placement, director, clamp, anchor,
                   anchor_radius, voxel
    [[lights]]    direction, intensity (mW/cm^2), on (list of [start, end] s), lamp_pair, half_angle (deg)
    [output]      dir, frame_every (s), checkpoint_every (s), fields, usd, xdmf, plots, movie
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict, ValidationError, ValidationInfo, field_validator, model_validator

from lcewarp.effects import EffectsSection
from lcewarp.reduced.config import ReducedSection
from lcewarp.scene_messages import describe_errors, toml_text
from lcewarp.scene_structures import (  # noqa: F401 (the structure sections are part of this module's API)
    STRUCTURE_TYPES,
    ArraySection,
    DirectorAngles,
    Finite,
    Flag,
    JointedSection,
    MeshSection,
    NonNegative,
    Positive,
    PostSection,
    PostTemplate,
    StructureSection,
    _geometry_checked,
    _Section,
    geometry_problems,
)

FIELDS = ("positions", "trans_fraction", "intensity")


class SceneError(ValueError):
    """A scene that cannot be run; the message lists every problem found."""


class SimulationSection(_Section):
    name: str = Field("lcewarp-run", min_length=1, pattern=r"^[A-Za-z0-9_.+-]+$")
    duration: Annotated[float, Strict(), Field(gt=0, le=1e7, allow_inf_nan=False)] = 180.0  # s
    dt: Annotated[float, Strict(), Field(gt=0, le=1e5, allow_inf_nan=False)] = 1.0  # s, the largest step
    temperature: Annotated[float, Strict(), Field(ge=-50, le=250, allow_inf_nan=False)] = 60.0  # degC
    voxel: Annotated[float, Strict(), Field(gt=0, le=1000, allow_inf_nan=False)] = 3.0  # um
    model: Literal["fem", "analytic", "discrete"] = "fem"
    device: str = Field("auto", pattern=r"^(auto|cpu|cuda|cuda:\d+)$")
    coupling: Literal["split", "predictor-corrector"] = "split"
    rtol: Annotated[float, Strict(), Field(gt=0, lt=1)] = 1e-6  # relative force residual of each equilibrium
    # Newton-system preconditioner: geometric multigrid V-cycle, or 3x3 block Jacobi (lcewarp/mechanics.py).
    preconditioner: Literal["multigrid", "jacobi"] = "multigrid"
    # Storage of the stiffness blocks: float32 halves the traffic of every matrix product; forces,
    # energies and the convergence test stay float64 (lcewarp/mechanics.py SolverOptions).
    stiffness_precision: Literal["float64", "float32"] = "float64"
    # Newton's stiffness: assembled at every iteration, or kept across iterations and time steps while
    # each step it directs is a full step that cuts the force residual 4x (modified Newton; the
    # same rtol on the true residual: lcewarp/solver_options.py SolverOptions).
    tangent: Literal["newton", "reuse"] = "newton"
    # Light transport (lcewarp/light.py): every node's ray marched hex by hex to the light (exact path
    # lengths); the surface march (rays marched to the light from the lit surface nodes only; the
    # others march through their own structure and take the light arriving at its surface,
    # interpolated on the face: 3-5x faster at 100-400 posts on the CPU, 2x on an H100, tips within
    # 0.003-0.006 um of the march's; the default, and the march itself where no BVH is needed); or
    # the study's upstream recursion.
    light_transport: Literal["march", "surface_march", "recursion"] = "surface_march"
    # A ray stops once the light it would carry is below this fraction of the incident intensity
    # (optical depth ln(1/light_cutoff)): a node deeper in shadow gets less than light_cutoff * I0.
    # 1e-11 (depth 25) changes no result; 1e-6 (depth 14) saves ~10% of the march, 1e-5 ~20% (36% of
    # the surface march at 400 posts on an H100) and moves no tip by 1e-4 um: the default.
    light_cutoff: Annotated[float, Strict(), Field(gt=0, le=1e-2)] = 1e-5
    # Stage temperature programme [[t (s), T (degC)], ...], piecewise linear; None: constant `temperature`.
    temperature_schedule: (
        list[tuple[NonNegative, Annotated[float, Strict(), Field(ge=-50, le=250, allow_inf_nan=False)]]] | None
    ) = None

    @property
    def start_temperature(self) -> float:
        """The stage temperature at t = 0, degC (the schedule's first value, if there is one)."""
        from lcewarp.effects import temperature_at

        return temperature_at(self.temperature_schedule, self.temperature, 0.0)

    @model_validator(mode="after")
    def _dt_within_duration(self):
        if self.dt > self.duration:
            raise ValueError(f"dt = {self.dt} s must not exceed duration = {self.duration} s")
        sched = self.temperature_schedule
        if sched:
            if any(b[0] <= a[0] for a, b in zip(sched, sched[1:])):
                raise ValueError("temperature_schedule times must increase strictly")
            from lcewarp.effects import T_NEMATIC_ISOTROPIC, temperature_at

            if temperature_at(sched, self.temperature, 0.0) >= T_NEMATIC_ISOTROPIC:
                raise ValueError(
                    f"temperature_schedule must start below T_NI = {T_NEMATIC_ISOTROPIC} degC (the thermal order "
                    "loss is measured from the start temperature)"
                )
        return self


class MaterialSection(_Section):
    kappa: Positive = 28.0  # MPa
    mu: Positive = 0.57  # MPa
    Im: Annotated[float, Strict(), Field(gt=3)] = 30.0  # Gent limit; inf = neo-Hookean
    alpha_ratio: NonNegative = 0.175
    beta: Annotated[float, Strict(), Field(ge=0, le=10, allow_inf_nan=False)] = 1.0
    beer_length: Positive = 5.0  # um
    tau: Annotated[float, Strict(), Field(gt=0)] | Literal["arrhenius"] = 120.0  # s
    tau_reference: Positive = 120.0  # s, tau at 60 C for tau = "arrhenius"
    # the stage temperature softens the elastomer: mu(T) = mu exp(-softening (T - 60 C)), 1/degC
    softening: Annotated[float, Strict(), Field(ge=0, le=0.1, allow_inf_nan=False)] = 0.0
    # how alpha follows the softening: "with_modulus" (alpha = alpha_ratio mu(T), the same actuation
    # strain at every temperature) or "fixed" (alpha = alpha_ratio mu(60 C): the strain grows as 1/mu(T))
    nematic_coupling: Literal["with_modulus", "fixed"] = "with_modulus"

    @field_validator("Im", "tau")
    @classmethod
    def _no_nan(cls, v):
        if isinstance(v, float) and math.isnan(v):
            raise ValueError("must be a number, not NaN")
        return v


class LightSection(_Section):
    name: str | None = None
    direction: tuple[Finite, Finite, Finite] = (-1.0, 0.0, 0.0)  # propagation direction
    intensity: Annotated[float, Strict(), Field(ge=0, le=1e5, allow_inf_nan=False)] = 115.0  # mW/cm^2
    on: list[tuple[NonNegative, NonNegative]] | None = None  # on-intervals, s; None = always on
    lamp_pair: Flag = False  # two sources at +-half_angle about direction (a finite lamp)
    half_angle: Annotated[float, Strict(), Field(gt=0, le=45)] = 1.0  # deg

    @model_validator(mode="after")
    def _check(self):
        d = np.asarray(self.direction, dtype=float)
        if not np.linalg.norm(d) > 0:
            raise ValueError("direction must be a non-zero vector (the propagation direction)")
        if d[2] / np.linalg.norm(d) > 1e-12:
            raise ValueError(
                f"direction {list(self.direction)} travels upwards (z > 0): light from below the substrate "
                "cannot reach the posts; use z <= 0"
            )
        if self.on is not None:
            for a, b in self.on:
                if not b > a:
                    raise ValueError(f"on-interval [{a}, {b}] must have start < end (s)")
            if any(self.on[k][1] > self.on[k + 1][0] for k in range(len(self.on) - 1)):
                raise ValueError("on-intervals must be sorted in time and must not overlap")
        return self


class OutputSection(_Section):
    dir: str = "results"
    frame_every: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)] = 1.0  # s
    checkpoint_every: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)] | None = None  # s; unset: each frame
    fields: list[Literal["positions", "trans_fraction", "intensity"]] = ["trans_fraction"]
    usd: Flag = True
    xdmf: Flag = True
    plots: Flag = True
    movie: Flag = False  # <name>.mp4, the oblique view (lcewarp render)

    @field_validator("movie")
    @classmethod
    def _movie_encoder(cls, movie: bool) -> bool:
        import importlib.util

        if movie and importlib.util.find_spec("imageio_ffmpeg") is None:
            raise ValueError("output.movie = true needs imageio-ffmpeg: pip install 'lcewarp[track]'")
        return movie


def checkpoint_stride(output: OutputSection) -> int:
    """Frames from one checkpoint to the next: output.checkpoint_every / output.frame_every (a
    whole number, which the scene checks), 1 if unset."""
    if output.checkpoint_every is None:
        return 1
    return max(1, round(output.checkpoint_every / output.frame_every))


class Scene(_Section):
    simulation: SimulationSection = SimulationSection()
    material: MaterialSection = MaterialSection()
    effects: EffectsSection = EffectsSection()
    structures: list[StructureSection] = Field(min_length=1)
    lights: list[LightSection] = []
    output: OutputSection = OutputSection()
    reduced: ReducedSection = ReducedSection()

    @model_validator(mode="after")
    def _geometry(self, info: ValidationInfo):
        problems = []
        if self.output.frame_every < self.simulation.dt:
            problems.append(
                f"output.frame_every = {self.output.frame_every} s is shorter than simulation.dt = "
                f"{self.simulation.dt} s (frames are written at step ends)"
            )
        every = self.output.checkpoint_every
        ratio = every / self.output.frame_every if every is not None else 1.0
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            problems.append(
                f"output.checkpoint_every = {every} s is not a whole number of output.frame_every = "
                f"{self.output.frame_every} s (checkpoints go with frames)"
            )
        if _geometry_checked(info):
            problems += geometry_problems(self, layouts=False)
        if problems:
            raise ValueError("\n".join(problems))
        return self

    def structure_names(self) -> list[str]:
        """One name per structure of the built mesh, in build order (lcewarp.geometry.build): a
        post, shape or mesh is ``name`` or "<type><k>"; every post of an array is
        "<name or array<k>>[<lattice index>]" (missing posts have no name)."""
        names = []
        for k, s in enumerate(self.structures):
            if s.type == "array":
                names += s.post_names(k)
            else:
                names.append(s.name or f"{s.type}{k}")
        return names


def _format_errors(err: ValidationError, data: Any, source: str) -> str:
    """One line per problem (see lcewarp/scene_messages.py); a single problem on one line."""
    lines = [part for line in describe_errors(err, data, Scene, STRUCTURE_TYPES) for part in line.split("\n")]
    if len(lines) == 1:
        return f"invalid scene {source}: {lines[0]}"
    return f"invalid scene {source}:\n" + "\n".join(f"  {line}" for line in lines)


def apply_overrides(data: dict, overrides: list[str] | None) -> dict:
    """Apply `--set key=value` overrides: dotted keys (list items by index), TOML values.

    e.g. "simulation.dt=0.5", "lights.0.intensity=42", "structures.0.director.theta=45".
    """
    import copy

    data = copy.deepcopy(data)
    for item in overrides or []:
        if "=" not in item:
            raise SceneError(f"--set {item!r}: expected KEY=VALUE, e.g. simulation.dt=0.5")
        key, raw = (part.strip() for part in item.split("=", 1))
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        parts = key.split(".")
        if not all(parts):
            raise SceneError(f"--set {key}: a dotted key such as simulation.dt or lights.0.intensity is needed")
        node: Any = data
        for depth, (part, after) in enumerate(zip(parts, parts[1:] + [None])):
            where = ".".join(parts[:depth]) or "the scene"
            if isinstance(node, list):
                if not part.lstrip("-").isdigit():
                    indices = "it is empty" if not node else f"use an index 0..{len(node) - 1}"
                    raise SceneError(f"--set {key}: {where} is a list ({indices}), not a table: it has no key {part!r}")
                index = int(part)
                if not -len(node) <= index < len(node):
                    raise SceneError(f"--set {key}: index {index} is out of range (the scene has {len(node)})")
                if after is None:
                    node[index] = value
                else:
                    node = node[index]
            elif isinstance(node, dict):
                if after is None:
                    node[part] = value
                else:
                    node = node.setdefault(part, [] if after.isdigit() else {})
            else:
                raise SceneError(
                    f"--set {key}: {where} is a value ({toml_text(node)}), not a table: it has no key {part!r}"
                )
    return data


def read_toml(path: str | Path, kind: str = "scene") -> dict:
    """The TOML table of a file, or SceneError naming the file and why it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{kind} file {str(path)!r} does not exist")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise SceneError(f"{kind} file {str(path)!r} is not a text file (TOML is UTF-8 text)") from None
    except OSError as err:
        raise SceneError(f"{kind} file {str(path)!r} cannot be read: {err.strerror}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{kind} file {str(path)!r} is not valid TOML: {err}") from None


def is_sweep(data: dict) -> bool:
    """Whether parsed TOML is a sweep file (a ``[sweep]`` table, lcewarp/sweep.py) rather than a scene."""
    return isinstance(data.get("sweep"), dict)


def is_design(data: dict) -> bool:
    """Whether parsed TOML is a design file (a ``[design]`` table, lcewarp/design) rather than a scene."""
    return isinstance(data.get("design"), dict)


def load_scene(source: str | Path | dict, overrides: list[str] | None = None, *, geometry: bool = True) -> Scene:
    """Load and validate a scene from a TOML file path or a dict (raises SceneError).

    geometry=False leaves out :func:`geometry_problems` (laying out arrays, voxelizing shapes and
    meshes, overlaps): lcewarp.preflight estimates the scene's size first, then runs them."""
    if isinstance(source, dict):
        data, name = source, "(dict)"
    else:
        path = Path(source)
        data, name = read_toml(path), str(path)
        if is_sweep(data):
            raise SceneError(f"{name} is a sweep file (it has a [sweep] table): run it with lcewarp sweep {name}")
        if is_design(data):
            raise SceneError(f"{name} is a design file (it has a [design] table): run it with lcewarp design {name}")
        # Files a scene names (custom-array CSVs, meshes) are relative to the scene file.
        for st in data.get("structures", []) if isinstance(data.get("structures"), list) else []:
            if isinstance(st, dict) and isinstance(st.get("file"), str) and not Path(st["file"]).is_absolute():
                st["file"] = str((path.parent / st["file"]).resolve())
    data = apply_overrides(data, overrides)
    try:
        return Scene.model_validate(data, context={"geometry": geometry})
    except ValidationError as err:
        raise SceneError(_format_errors(err, data, name)) from None
    except MemoryError:
        raise SceneError(
            f"invalid scene {name}: checking it ran out of memory (too many posts or too fine a voxel)"
        ) from None


def check_geometry(scene: Scene, source: str = "(scene)") -> Scene:
    """Run :func:`geometry_problems` on a scene loaded with geometry=False; returns the scene
    (raises SceneError listing the problems)."""
    problems = geometry_problems(scene)
    if len(problems) == 1:
        raise SceneError(f"invalid scene {source}: {problems[0]}")
    if problems:
        raise SceneError(f"invalid scene {source}:\n" + "\n".join(f"  {p}" for p in problems))
    return scene


def scene_to_toml(scene: Scene) -> str:
    """The validated scene as TOML text (stored in every result file)."""
    return _toml_dumps(scene.model_dump(mode="json", exclude_none=True))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return "inf" if v == math.inf else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def _toml_dumps(data: dict) -> str:
    out = []
    for key, value in data.items():
        if isinstance(value, list) and value and isinstance(value[0], dict):
            for item in value:
                out.append(f"[[{key}]]")
                out += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
                out.append("")
        elif isinstance(value, dict):
            out.append(f"[{key}]")
            out += [f"{k} = {_toml_value(v)}" for k, v in value.items()]
            out.append("")
    return "\n".join(out)
