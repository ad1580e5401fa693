"""Scene files: TOML -> validated, typed scene (pydantic), with units and SPEC defaults.

All validation lives here and runs before any heavy work; a bad scene raises
:class:`SceneError` whose message names each offending field, the value and what is allowed.

    [simulation]  name, duration (s), dt (s), temperature (degC), voxel (um), model, device, coupling
    [material]    kappa, mu (MPa), Im, alpha_ratio, beta, beer_length (um), tau (s | "arrhenius")
    [effects]     mechanics, relaxation, photobleaching, shadowing ("auto" | true | false)
    [[structures]] type = "post": shape, size (um), height (um), center (um), director, sides, voxel, name
    [[lights]]    direction, intensity (mW/cm^2), on (list of [start, end] s), lamp_pair, half_angle (deg)
    [output]      dir, frame_every (s), fields, usd, xdmf, plots
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from lcewarp.effects import EffectsSection
from lcewarp.reduced.config import ReducedSection

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
FIELDS = ("positions", "trans_fraction", "intensity")


class SceneError(ValueError):
    """A scene that cannot be run; the message lists every problem found."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class SimulationSection(_Section):
    name: str = Field("lcewarp-run", min_length=1, pattern=r"^[A-Za-z0-9_.+-]+$")
    duration: Annotated[float, Field(gt=0, le=1e7, allow_inf_nan=False)] = 180.0  # s
    dt: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)] = 1.0  # s, the largest step
    temperature: Annotated[float, Field(ge=-50, le=250, allow_inf_nan=False)] = 60.0  # degC
    voxel: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = 3.0  # um
    model: Literal["fem", "analytic", "discrete"] = "fem"
    device: str = Field("auto", pattern=r"^(auto|cpu|cuda|cuda:\d+)$")
    coupling: Literal["split", "predictor-corrector"] = "split"
    rtol: Annotated[float, Field(gt=0, lt=1)] = 1e-6  # relative force residual of each equilibrium
    # Stage temperature programme [[t (s), T (degC)], ...], piecewise linear; None: constant `temperature`.
    temperature_schedule: list[tuple[NonNegative, Annotated[float, Field(ge=-50, le=250, allow_inf_nan=False)]]] | None = None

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
    Im: Annotated[float, Field(gt=3)] = 30.0  # Gent limit; inf = neo-Hookean
    alpha_ratio: NonNegative = 0.175
    beta: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = 1.0
    beer_length: Positive = 5.0  # um
    tau: Union[Annotated[float, Field(gt=0)], Literal["arrhenius"]] = 120.0  # s
    tau_reference: Positive = 120.0  # s, tau at 60 C for tau = "arrhenius"

    @field_validator("Im", "tau")
    @classmethod
    def _no_nan(cls, v):
        if isinstance(v, float) and math.isnan(v):
            raise ValueError("must be a number, not NaN")
        return v




class DirectorAngles(_Section):
    theta: Annotated[float, Field(ge=0, le=180, allow_inf_nan=False)] = 0.0  # deg from +z
    phi: Finite = 0.0  # deg, azimuth from +x


class PostSection(_Section):
    type: Literal["post"] = "post"
    name: str | None = None
    shape: Literal["square", "circle", "polygon"] = "square"
    size: Annotated[float, Field(gt=0, le=5000, allow_inf_nan=False)] = 30.0  # um, edge or diameter
    height: Annotated[float, Field(gt=0, le=5000, allow_inf_nan=False)] = 150.0  # um
    center: tuple[Finite, Finite] = (0.0, 0.0)  # um
    director: Union[DirectorAngles, tuple[Finite, Finite, Finite]] = DirectorAngles()
    sides: Annotated[int, Field(ge=0, le=64)] = 0
    voxel: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] | None = None  # um; default simulation.voxel

    @model_validator(mode="after")
    def _check(self):
        if self.shape == "polygon" and self.sides < 3:
            raise ValueError("shape = 'polygon' needs sides >= 3")
        if self.shape != "polygon" and self.sides:
            raise ValueError(f"sides is only for shape = 'polygon' (got shape = {self.shape!r})")
        if isinstance(self.director, tuple) and not np.linalg.norm(self.director) > 0:
            raise ValueError("director vector must have non-zero length")
        return self

    def director_vector(self) -> np.ndarray:
        from lcewarp.geometry.posts import director_from_angles

        if isinstance(self.director, tuple):
            d = np.asarray(self.director, dtype=np.float64)
            return d / np.linalg.norm(d)
        return director_from_angles(self.director.theta, self.director.phi)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether base-plane points (um) lie inside the post's cross-section."""
        from lcewarp.geometry.posts import _inside

        return _inside(self.shape, self.size, self.sides, x - self.center[0], y - self.center[1])


class LightSection(_Section):
    name: str | None = None
    direction: tuple[Finite, Finite, Finite] = (-1.0, 0.0, 0.0)  # propagation direction
    intensity: Annotated[float, Field(ge=0, le=1e5, allow_inf_nan=False)] = 115.0  # mW/cm^2
    on: list[tuple[NonNegative, NonNegative]] | None = None  # on-intervals, s; None = always on
    lamp_pair: bool = False  # two sources at +-half_angle about direction (a finite lamp)
    half_angle: Annotated[float, Field(gt=0, le=45)] = 1.0  # deg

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
    frame_every: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 1.0  # s
    fields: list[Literal["positions", "trans_fraction", "intensity"]] = ["trans_fraction"]
    usd: bool = True
    xdmf: bool = True
    plots: bool = True


StructureSection = Annotated[Union[PostSection], Field(discriminator="type")]


class Scene(_Section):
    simulation: SimulationSection = SimulationSection()
    material: MaterialSection = MaterialSection()
    effects: EffectsSection = EffectsSection()
    structures: list[StructureSection] = Field(min_length=1)
    lights: list[LightSection] = []
    output: OutputSection = OutputSection()
    reduced: ReducedSection = ReducedSection()

    @model_validator(mode="after")
    def _geometry(self):
        problems = []
        for k, s in enumerate(self.structures):
            voxel = s.voxel or self.simulation.voxel
            if voxel > s.size:
                problems.append(f"structures[{k}].voxel: {voxel} um is larger than the post size {s.size} um")
            if voxel > s.height:
                problems.append(f"structures[{k}].voxel: {voxel} um is larger than the post height {s.height} um")
        problems += _overlaps(self.structures)
        if self.output.frame_every < self.simulation.dt:
            problems.append(
                f"output.frame_every = {self.output.frame_every} s is shorter than simulation.dt = "
                f"{self.simulation.dt} s (frames are written at step ends)"
            )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def structure_names(self) -> list[str]:
        return [s.name or f"{s.type}{k}" for k, s in enumerate(self.structures)]


def _overlaps(structures) -> list[str]:
    """Pairs of posts whose cross-sections overlap (checked on a fine grid of footprint points)."""
    out = []
    boxes = [(s.center[0] - s.size / 2, s.center[0] + s.size / 2, s.center[1] - s.size / 2, s.center[1] + s.size / 2) for s in structures]
    for i in range(len(structures)):
        for j in range(i + 1, len(structures)):
            a, b = boxes[i], boxes[j]
            if a[1] <= b[0] or b[1] <= a[0] or a[3] <= b[2] or b[3] <= a[2]:
                continue
            si, sj = structures[i], structures[j]
            g = np.linspace(-0.5, 0.5, 41)
            x, y = np.meshgrid(si.center[0] + g * si.size, si.center[1] + g * si.size)
            if np.any(si.contains(x, y) & sj.contains(x, y)):
                out.append(f"structures[{i}] and structures[{j}] overlap (centres {list(si.center)} and {list(sj.center)} um)")
    return out


def _format_errors(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ""
        for part in e["loc"]:
            loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
        # Discriminated unions add the tag to the location; keep the path the user wrote.
        loc = loc.replace(".post", "")
        value = e.get("input")
        shown = "" if isinstance(value, dict) else f" = {value!r}"
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"  {loc or '(scene)'}{shown}: {msg}")
    return f"invalid scene {source}:\n" + "\n".join(lines)


def apply_overrides(data: dict, overrides: list[str] | None) -> dict:
    """Apply `--set key=value` overrides: dotted keys (list items by index), TOML values.

    e.g. "simulation.dt=0.5", "lights.0.intensity=42", "structures.0.director.theta=45".
    """
    import copy

    data = copy.deepcopy(data)
    for item in overrides or []:
        if "=" not in item:
            raise SceneError(f"--set {item!r}: expected KEY=VALUE, e.g. simulation.dt=0.5")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        parts = key.strip().split(".")
        node: Any = data
        for p, nxt in zip(parts[:-1], parts[1:]):
            if isinstance(node, list):
                idx = int(p)
                if not -len(node) <= idx < len(node):
                    raise SceneError(f"--set {key}: index {idx} is out of range (the scene has {len(node)})")
                node = node[idx]
            else:
                node = node.setdefault(p, [] if nxt.isdigit() else {})
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return data


def load_scene(source: str | Path | dict, overrides: list[str] | None = None) -> Scene:
    """Load and validate a scene from a TOML file path or a dict (raises SceneError)."""
    if isinstance(source, dict):
        data, name = source, "(dict)"
    else:
        path = Path(source)
        if not path.is_file():
            raise SceneError(f"scene file {str(path)!r} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as err:
            raise SceneError(f"scene file {str(path)!r} is not valid TOML: {err}") from None
        name = str(path)
    data = apply_overrides(data, overrides)
    try:
        return Scene.model_validate(data)
    except ValidationError as err:
        raise SceneError(_format_errors(err, name)) from None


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
