"""Scene files: TOML -> validated, typed scene (pydantic), with units and SPEC defaults.

All validation lives here and runs before any heavy work; a bad scene raises
:class:`SceneError` whose message names each offending field, the value and what is allowed.

    [simulation]  name, duration (s), dt (s), temperature (degC), voxel (um), model, device, coupling
    [material]    kappa, mu (MPa), Im, alpha_ratio, beta, beer_length (um), tau (s | "arrhenius")
    [effects]     mechanics, relaxation, photobleaching, shadowing ("auto" | true | false)
    [[structures]] type = "post": shape, size (um), height (um), center (um), director, sides, voxel, name
                   type = "array": layout (string | square | radial | gradient | custom), center, spacing (um),
                   count, angle (deg), rows, cols, rings, per_ring, arc_spacing, center_post, spacing_end,
                   centers, file, missing, post = {shape, size, height, director, sides}, overrides, voxel, name
                   type = "jointed": shape (T | L | V | X | palm), arm_length, width, thickness (um), joint_angle (deg),
                   fronds, trunk_length, center, rotation (deg), director, anchor, anchor_arm, anchor_radius, voxel
                   type = "mesh": file, scale, rotate (deg), center, placement, director, clamp, anchor, anchor_radius, voxel
    [[lights]]    direction, intensity (mW/cm^2), on (list of [start, end] s), lamp_pair, half_angle (deg)
    [output]      dir, frame_every (s), fields, usd, xdmf, plots
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple, Union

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
    # Newton-system preconditioner: geometric multigrid V-cycle, or 3x3 block Jacobi (lcewarp/mechanics.py).
    preconditioner: Literal["multigrid", "jacobi"] = "multigrid"
    # Storage of the stiffness blocks: float32 halves the traffic of every matrix product; forces,
    # energies and the convergence test stay float64 (lcewarp/mechanics.py SolverOptions).
    stiffness_precision: Literal["float64", "float32"] = "float64"
    # Light transport (lcewarp/light.py): every node's ray marched hex by hex to the light (exact path
    # lengths); the surface march (rays marched to the light from the lit surface nodes only; the
    # others march through their own structure and take the light arriving at its surface,
    # interpolated on the face: 3-5x faster at 100-400 posts on the CPU, 2x on an H100, tips within
    # 0.003-0.006 um of the march's; the default, and the march itself where no BVH is needed); or
    # SPEC's upstream recursion.
    light_transport: Literal["march", "surface_march", "recursion"] = "surface_march"
    # A ray stops once the light it would carry is below this fraction of the incident intensity
    # (optical depth ln(1/light_cutoff)): a node deeper in shadow gets less than light_cutoff * I0.
    # 1e-11 (depth 25) changes no result; 1e-6 (depth 14) saves ~10% of the march, 1e-5 ~20% (36% of
    # the surface march at 400 posts on an H100) and moves no tip by 1e-4 um: the default.
    light_cutoff: Annotated[float, Field(gt=0, le=1e-2)] = 1e-5
    # Stage temperature programme [[t (s), T (degC)], ...], piecewise linear; None: constant `temperature`.
    temperature_schedule: (
        list[tuple[NonNegative, Annotated[float, Field(ge=-50, le=250, allow_inf_nan=False)]]] | None
    ) = None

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
    tau: Annotated[float, Field(gt=0)] | Literal["arrhenius"] = 120.0  # s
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


def _director_vector(director) -> np.ndarray:
    from lcewarp.geometry.posts import director_from_angles

    if isinstance(director, tuple):
        d = np.asarray(director, dtype=np.float64)
        return d / np.linalg.norm(d)
    return director_from_angles(director.theta, director.phi)


Length = Annotated[float, Field(gt=0, le=5000, allow_inf_nan=False)]  # um
Voxel = Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]  # um


class PostTemplate(_Section):
    """A post's cross-section, height and director: the post every site of an array gets (keys
    and units as in ``type = "post"``), and the part of a ``type = "post"`` entry they share."""

    shape: Literal["square", "circle", "polygon"] = "square"
    size: Length = 30.0  # um, edge or diameter
    height: Length = 150.0  # um
    director: DirectorAngles | tuple[Finite, Finite, Finite] = DirectorAngles()
    sides: Annotated[int, Field(ge=0, le=64)] = 0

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
        return _director_vector(self.director)


class PostSection(PostTemplate):
    type: Literal["post"] = "post"
    name: str | None = None
    center: tuple[Finite, Finite] = (0.0, 0.0)  # um
    voxel: Voxel | None = None  # um; default simulation.voxel

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether base-plane points (um) lie inside the post's cross-section."""
        from lcewarp.geometry.posts import _inside

        return _inside(self.shape, self.size, self.sides, x - self.center[0], y - self.center[1])


# -- arrays, jointed shapes, mesh files (one scene entry, one or more structures) ------------

Count = Annotated[int, Field(ge=1, le=100_000)]
Site = Union[Annotated[int, Field(ge=0)], tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]]]


class PostOverride(_Section):
    """Keys of one post of an array that differ from the template; ``index``: the post's lattice
    index or its (row, col) / (ring, k) label."""

    index: Site
    shape: Literal["square", "circle", "polygon"] | None = None
    size: Length | None = None  # um
    height: Length | None = None  # um
    director: DirectorAngles | tuple[Finite, Finite, Finite] | None = None
    sides: Annotated[int, Field(ge=0, le=64)] | None = None

    def changes(self) -> dict:
        return {
            k: getattr(self, k)
            for k in ("shape", "size", "height", "director", "sides")
            if getattr(self, k) is not None
        }


# Keys of an array that belong to some layouts only, and the layouts needing them.
_LAYOUT_REQUIRED = {
    "string": ("count", "spacing"),
    "gradient": ("count", "spacing", "spacing_end"),
    "square": ("rows", "cols", "spacing"),
    "radial": ("rings", "spacing"),
    "custom": (),
}
_LAYOUT_OPTIONAL = {
    "string": ("angle",),
    "gradient": ("angle",),
    "square": ("angle",),
    "radial": ("angle", "per_ring", "arc_spacing", "center_post"),
    "custom": ("centers", "file"),
}


class ArraySection(_Section):
    """Many posts from one template on a layout (see lcewarp/geometry/arrays.py for the
    conventions). Lengths um, angles deg. Posts are numbered in lattice order (row-major for
    square arrays, along the axis for strings, centre then ring by ring for radial ones);
    ``missing`` (defects) and ``overrides`` name posts by that index or by (row, col) / (ring, k).
    """

    type: Literal["array"] = "array"
    name: str | None = None
    layout: Literal["string", "square", "radial", "gradient", "custom"]
    center: tuple[Finite, Finite] = (0.0, 0.0)  # um: midpoint of the string / centre of the lattice
    spacing: Length | None = None  # um, centre to centre (radial: between rings; gradient: first gap)
    count: Count | None = None  # string, gradient
    angle: Finite = 0.0  # deg from +x: string axis, square lattice axis, first post of each ring
    rows: Count | None = None  # square
    cols: Count | None = None  # square
    rings: Annotated[int, Field(ge=0, le=1000)] | None = None  # radial, rings around the centre
    per_ring: Count | list[Count] | None = None  # radial: posts on each ring
    arc_spacing: Length | None = None  # um, radial: post spacing along each ring (default spacing)
    center_post: bool = True  # radial: a post at the centre
    spacing_end: Length | None = None  # um, gradient: last gap
    centers: list[tuple[Finite, Finite]] | None = None  # um, custom (offset by center)
    file: str | None = None  # custom: CSV of x, y um (path relative to the working directory)
    missing: list[Site] = []
    post: PostTemplate = PostTemplate()
    overrides: list[PostOverride] = []
    voxel: Voxel | None = None  # um; default simulation.voxel

    @model_validator(mode="after")
    def _check(self):
        required, optional = _LAYOUT_REQUIRED[self.layout], _LAYOUT_OPTIONAL[self.layout]
        absent = [k for k in required if getattr(self, k) is None]
        if absent:
            raise ValueError(f"layout = {self.layout!r} needs {' and '.join(absent)}")
        defaults = {k: f.default for k, f in type(self).model_fields.items()}
        specific = {k for keys in (*_LAYOUT_REQUIRED.values(), *_LAYOUT_OPTIONAL.values()) for k in keys}
        stray = [k for k in sorted(specific - set(required) - set(optional)) if getattr(self, k) != defaults[k]]
        if stray:
            users = [name for name in _LAYOUT_REQUIRED if stray[0] in _LAYOUT_REQUIRED[name] + _LAYOUT_OPTIONAL[name]]
            raise ValueError(
                f"{stray[0]} is only for layout = {' or '.join(map(repr, users))} (this array's layout is {self.layout!r})"
            )
        if self.layout == "custom" and (self.centers is None) == (self.file is None):
            raise ValueError(
                "layout = 'custom' needs exactly one of centers (a list of [x, y] um) or file (a CSV of x, y um)"
            )
        if self.layout == "gradient" and self.count < 2:
            raise ValueError("layout = 'gradient' needs count >= 2")
        if self.layout == "radial" and self.per_ring is not None and self.arc_spacing is not None:
            raise ValueError("give per_ring or arc_spacing, not both")
        if self.layout == "radial" and isinstance(self.per_ring, list) and len(self.per_ring) != self.rings:
            raise ValueError(f"per_ring lists {len(self.per_ring)} rings, but rings = {self.rings}")
        if self.layout == "radial" and self.rings == 0 and not self.center_post:
            raise ValueError("a radial array with rings = 0 needs center_post = true")
        template = self.post.model_dump()
        for j, o in enumerate(self.overrides):
            try:
                PostTemplate.model_validate({**template, **o.changes()})
            except ValidationError as err:
                raise ValueError(f"overrides[{j}]: {err.errors()[0]['msg'].removeprefix('Value error, ')}") from None
        try:
            self.expand_layout()
        except ValueError as err:
            raise ValueError(str(err)) from None
        return self

    def layout_sites(self):
        """Every lattice site before the defects are removed (a :class:`Layout`)."""
        from lcewarp.geometry.arrays import make_layout

        keys = (
            "center",
            "spacing",
            "count",
            "angle",
            "rows",
            "cols",
            "rings",
            "per_ring",
            "arc_spacing",
            "center_post",
            "spacing_end",
            "centers",
            "file",
        )
        return make_layout(self.layout, **{k: getattr(self, k) for k in keys})

    def expand_layout(self):
        """(Layout of the posts present, per-post parameter dicts), in lattice order."""
        from lcewarp.geometry.arrays import expand_array

        return expand_array(
            self.layout_sites(), self.missing, self.post.model_dump(), [(o.index, o.changes()) for o in self.overrides]
        )

    def expand(self):
        """(Layout, list of :class:`PostSection`): one post per site present, in lattice order."""
        layout, params = self.expand_layout()
        posts = [
            PostSection(center=(float(x), float(y)), voxel=self.voxel, **p) for (x, y), p in zip(layout.centers, params)
        ]
        return layout, posts

    def post_names(self, k: int) -> list[str]:
        from lcewarp.geometry.arrays import remove_missing

        base = self.name or f"array{k}"
        return [f"{base}[{i}]" for i in remove_missing(self.layout_sites(), self.missing).index]


class JointedSection(_Section):
    """A free-standing T, L, V, X or palm-tree shape held at one anchor point (see
    lcewarp/geometry/jointed.py for the frames, the arms and their numbering). Lengths um,
    angles deg; the shape lies on the xy plane, ``thickness`` along +z; ``director`` in the
    structure frame (rotated by ``rotation`` about z with the shape)."""

    type: Literal["jointed"] = "jointed"
    name: str | None = None
    shape: Literal["T", "L", "V", "X", "palm"]
    arm_length: Length = 200.0  # um, joint to free end (palm: the fronds)
    width: Length = 60.0  # um, of every arm
    thickness: Length = 70.0  # um, along z
    joint_angle: Annotated[float, Field(gt=0, lt=180, allow_inf_nan=False)] | None = (
        None  # deg; None: the shape's default
    )
    fronds: Annotated[int, Field(ge=1, le=32)] = 5  # palm
    trunk_length: Length | None = None  # um, palm (default arm_length)
    center: tuple[Finite, Finite] = (0.0, 0.0)  # um, lab position of the joint
    rotation: Finite = 0.0  # deg, of the structure frame about +z
    director: DirectorAngles | tuple[Finite, Finite, Finite] = DirectorAngles()  # structure frame
    anchor: str | tuple[Finite, Finite] | tuple[Finite, Finite, Finite] = "centre"  # or (u, v[, w]) um
    anchor_arm: Annotated[int, Field(ge=0, le=32)] = 0  # arm index for anchor = "arm_end"
    anchor_radius: Length | None = None  # um; default width / 2
    voxel: Voxel | None = None  # um; default simulation.voxel

    @model_validator(mode="after")
    def _check(self):
        from lcewarp.geometry.jointed import ANCHORS

        if isinstance(self.anchor, str) and self.anchor not in (*ANCHORS, "center"):
            raise ValueError(
                f"anchor = {self.anchor!r}: use one of {', '.join(map(repr, ANCHORS))} or coordinates [u, v] / [u, v, w] um"
            )
        if self.shape != "palm" and (self.fronds != 5 or self.trunk_length is not None):
            raise ValueError("fronds and trunk_length are only for shape = 'palm'")
        if self.anchor_arm and self.anchor != "arm_end":
            raise ValueError("anchor_arm is only for anchor = 'arm_end'")
        if isinstance(self.director, tuple) and not np.linalg.norm(self.director) > 0:
            raise ValueError("director vector must have non-zero length")
        try:
            arms = len(self.geometry().arm_directions())
        except ValueError as err:
            raise ValueError(str(err)) from None
        if self.anchor_arm >= arms:
            raise ValueError(f"anchor_arm = {self.anchor_arm}: a {self.shape} shape has arms 0..{arms - 1}")
        return self

    def geometry(self):
        from lcewarp.geometry.jointed import JointedShape

        return JointedShape(
            self.shape,
            self.arm_length,
            self.width,
            self.thickness,
            self.joint_angle,
            self.fronds,
            self.trunk_length,
            tuple(self.center),
            self.rotation,
        )

    def director_vector(self) -> np.ndarray:
        """Unit director in the structure frame."""
        return _director_vector(self.director)


class MeshSection(_Section):
    """A closed triangle mesh from a file (STL, OBJ, PLY, ... via trimesh), scaled to um, rotated,
    placed and voxelized at the structure's voxel (see lcewarp/geometry/meshfile.py). The path
    is relative to the working directory. clamp: "base" fixes the lowest node layer, "anchor" the
    nodes within anchor_radius um of the lab point anchor (um)."""

    type: Literal["mesh"] = "mesh"
    name: str | None = None
    file: str = Field(min_length=1)
    scale: Annotated[float, Field(gt=0, allow_inf_nan=False)] | tuple[Positive, Positive, Positive] = (
        1.0  # um per file unit
    )
    rotate: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)  # deg about x, then y, then z
    center: tuple[Finite, Finite] = (0.0, 0.0)  # um
    placement: Literal["base", "file"] = "base"  # base: bbox bottom centre at (center, z = 0)
    director: DirectorAngles | tuple[Finite, Finite, Finite] = DirectorAngles()  # lab frame
    clamp: Literal["base", "anchor"] = "base"
    anchor: tuple[Finite, Finite, Finite] | None = None  # um, lab frame (clamp = "anchor")
    anchor_radius: Length | None = None  # um (clamp = "anchor")
    voxel: Voxel | None = None  # um; default simulation.voxel

    @model_validator(mode="after")
    def _check(self):
        if self.clamp == "anchor" and (self.anchor is None or self.anchor_radius is None):
            raise ValueError("clamp = 'anchor' needs anchor ([x, y, z] um) and anchor_radius (um)")
        if self.clamp != "anchor" and (self.anchor is not None or self.anchor_radius is not None):
            raise ValueError("anchor and anchor_radius are only for clamp = 'anchor'")
        if isinstance(self.director, tuple) and not np.linalg.norm(self.director) > 0:
            raise ValueError("director vector must have non-zero length")
        return self

    def director_vector(self) -> np.ndarray:
        return _director_vector(self.director)

    def cells(self, voxel: float):
        """(cells, origin, bounds) of the placed, voxelized mesh (cached; raises ValueError)."""
        from lcewarp.geometry.meshfile import mesh_cells

        return mesh_cells(self.file, voxel, self.scale, tuple(self.rotate), tuple(self.center), self.placement)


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


StructureSection = Annotated[PostSection | ArraySection | JointedSection | MeshSection, Field(discriminator="type")]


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
        problems, footprints = [], []
        for k, s in enumerate(self.structures):
            found, prints = _structure_geometry(k, s, s.voxel or self.simulation.voxel)
            problems += found
            footprints += prints
        problems += _overlaps(footprints)
        if self.output.frame_every < self.simulation.dt:
            problems.append(
                f"output.frame_every = {self.output.frame_every} s is shorter than simulation.dt = "
                f"{self.simulation.dt} s (frames are written at step ends)"
            )
        if problems:
            raise ValueError("; ".join(problems))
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


class _Footprint(NamedTuple):
    """What one structure covers on the substrate plane: label for messages, bounding box
    (xmin, xmax, ymin, ymax) um, an inside test contains(x, y) on um arrays, and its centre."""

    label: str
    box: tuple
    contains: Any
    center: tuple


def _box(center, size) -> tuple:
    return (center[0] - size / 2, center[0] + size / 2, center[1] - size / 2, center[1] + size / 2)


def _structure_geometry(k: int, s, voxel: float) -> tuple[list[str], list[_Footprint]]:
    """(problems, footprints) of scene structure k at its voxel size (um): voxel-vs-size checks,
    constraints that would not hold the voxelized structure (an anchor catching no node, pieces
    left free), unreadable, open or too small mesh files."""
    from lcewarp.geometry.voxel import hold_problem

    where = f"structures[{k}]"
    problems = []
    if s.type in ("post", "array"):
        posts = [s]
        labels = [where]
        if s.type == "array":
            layout, posts = s.expand()
            labels = [
                f"{where} post {i}" + (f" (row {r}, col {c})" if layout.kind == "square" else "")
                for i, (r, c) in zip(layout.index, layout.labels)
            ]
        for size in sorted({p.size for p in posts}):
            if voxel > size:
                problems.append(f"{where}.voxel: {voxel} um is larger than the post size {size} um")
        for height in sorted({p.height for p in posts}):
            if voxel > height:
                problems.append(f"{where}.voxel: {voxel} um is larger than the post height {height} um")
        return problems, [
            _Footprint(lab, _box(p.center, p.size), p.contains, tuple(p.center)) for lab, p in zip(labels, posts)
        ]
    if s.type == "jointed":
        for key in ("width", "thickness", "arm_length") + (("trunk_length",) if s.trunk_length is not None else ()):
            if voxel > getattr(s, key):
                problems.append(
                    f"{where}.voxel: {voxel} um is larger than the {key.replace('_', ' ')} {getattr(s, key)} um"
                )
        if problems:
            return problems, []
        shape = s.geometry()
        try:
            cells, origin = shape.cells(voxel)
            point = shape.anchor_point(s.anchor, voxel, s.anchor_arm)
        except ValueError as err:
            return [f"{where}: {err}"], []
        problem = hold_problem(
            cells, origin, voxel, "anchor", point, s.anchor_radius if s.anchor_radius is not None else s.width / 2
        )
        if problem:
            problems.append(f"{where}.anchor: {problem}")
        return problems, [_Footprint(where, tuple(shape.bbox()), shape.contains, tuple(s.center))]
    # mesh
    try:
        cells, origin, bounds = s.cells(voxel)
    except ValueError as err:
        return [f"{where}.file: {err}"], []
    problem = hold_problem(cells, origin, voxel, s.clamp, s.anchor, s.anchor_radius or 0.0)
    if problem:
        problems.append(f"{where}.{'anchor' if s.clamp == 'anchor' else 'clamp'}: {problem}")
    columns = cells.any(axis=2)
    ii, jj = np.nonzero(columns.any(axis=1))[0], np.nonzero(columns.any(axis=0))[0]
    box = (
        origin[0] + ii[0] * voxel,
        origin[0] + (ii[-1] + 1) * voxel,
        origin[1] + jj[0] * voxel,
        origin[1] + (jj[-1] + 1) * voxel,
    )

    def contains(x, y):
        i = np.floor((np.asarray(x) - origin[0]) / voxel).astype(np.int64)
        j = np.floor((np.asarray(y) - origin[1]) / voxel).astype(np.int64)
        ok = (i >= 0) & (i < columns.shape[0]) & (j >= 0) & (j < columns.shape[1])
        out = np.zeros(np.shape(i), dtype=bool)
        out[ok] = columns[i[ok], j[ok]]
        return out

    center = (0.5 * (bounds[0, 0] + bounds[1, 0]), 0.5 * (bounds[0, 1] + bounds[1, 1]))
    return problems, [_Footprint(where, box, contains, center)]


def _overlaps(footprints: list[_Footprint], shown: int = 10) -> list[str]:
    """Pairs of structures (each post of an array counts) whose footprints overlap: candidates
    from a sort-and-sweep of the bounding boxes (fast for thousands of posts), then a 41 x 41
    grid of points over the intersection of the two boxes. At most ``shown`` pairs are listed."""
    from lcewarp.geometry.arrays import overlapping_boxes

    if len(footprints) < 2:
        return []
    first, second = overlapping_boxes(np.array([f.box for f in footprints], dtype=np.float64))
    g = np.linspace(0.0, 1.0, 43)[1:-1]
    found = []
    for i, j in zip(first.tolist(), second.tolist()):  # pairs whose boxes overlap: none in a valid array
        a, b = footprints[i], footprints[j]
        x0, x1 = max(a.box[0], b.box[0]), min(a.box[1], b.box[1])
        y0, y1 = max(a.box[2], b.box[2]), min(a.box[3], b.box[3])
        x, y = np.meshgrid(x0 + g * (x1 - x0), y0 + g * (y1 - y0))
        if np.any(a.contains(x, y) & b.contains(x, y)):
            found.append(
                f"{a.label} and {b.label} overlap (centres {[round(float(v), 6) for v in a.center]} and "
                f"{[round(float(v), 6) for v in b.center]} um)"
            )
    if len(found) > shown:
        found = found[:shown] + [f"... and {len(found) - shown} more overlapping pairs"]
    return found


STRUCTURE_TYPES = ("post", "array", "jointed", "mesh")


def _format_errors(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        parts = list(e["loc"])
        # The structures' discriminated union adds the type tag after structures[k]; drop it to
        # keep the path the user wrote (structures[0].post.size stays as written for an array).
        if len(parts) > 2 and parts[0] == "structures" and parts[2] in STRUCTURE_TYPES:
            del parts[2]
        loc = ""
        for part in parts:
            loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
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
        # Files a scene names (custom-array CSVs, meshes) are relative to the scene file.
        for st in data.get("structures", []) if isinstance(data.get("structures"), list) else []:
            if isinstance(st, dict) and isinstance(st.get("file"), str) and not Path(st["file"]).is_absolute():
                st["file"] = str((path.parent / st["file"]).resolve())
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
