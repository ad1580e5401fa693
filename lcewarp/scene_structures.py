"""Structures of a scene: posts, arrays of posts, jointed shapes and mesh files (the
``[[structures]]`` entries of lcewarp/scene.py), and the checks that need them laid out or
voxelized: voxel against size, holds, readable closed meshes, overlapping footprints.

Lengths um, angles deg. Numbers are strict: an integer is a fine float, but true/false or "3"
is an error (lax parsing would read voxel = true as 1 um).
"""

from __future__ import annotations

import functools
import os
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, ValidationInfo, model_validator

Positive = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Flag = Annotated[bool, Strict()]

# Memory the validation itself needs (bytes): per post of an array (its layout row and section
# object) and per voxel of the grid a jointed shape or mesh file is voxelized on. A scene that
# would need more than half of this machine's memory to be checked is refused before the work.
CHECK_BYTES_PER_POST = 4096
CHECK_BYTES_PER_GRID_CELL = 16


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


def _geometry_checked(info: ValidationInfo) -> bool:
    """Whether this validation runs the geometry checks (see :func:`load_scene`)."""
    return not (isinstance(info.context, dict) and info.context.get("geometry") is False)


def _host_memory() -> int:
    """Physical memory of this machine (bytes)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _too_much_to_check(what: str, nbytes: float) -> str:
    """A problem line when checking ``what`` would need more than half of this machine's memory."""
    host = _host_memory()
    if nbytes <= 0.5 * host:
        return ""
    return (
        f"{what}: checking it needs about {nbytes / 2**30:,.0f} GiB, more than half of this machine's "
        f"{host / 2**30:,.0f} GiB"
    )


class DirectorAngles(_Section):
    theta: Annotated[float, Strict(), Field(ge=0, le=180, allow_inf_nan=False)] = 0.0  # deg from +z
    phi: Finite = 0.0  # deg, azimuth from +x


def _director_vector(director) -> np.ndarray:
    from lcewarp.geometry.posts import director_from_angles

    if isinstance(director, tuple):
        d = np.asarray(director, dtype=np.float64)
        return d / np.linalg.norm(d)
    return director_from_angles(director.theta, director.phi)


Length = Annotated[float, Strict(), Field(gt=0, le=5000, allow_inf_nan=False)]  # um
Voxel = Annotated[float, Strict(), Field(gt=0, le=1000, allow_inf_nan=False)]  # um


class PostTemplate(_Section):
    """A post's cross-section, height and director: the post every site of an array gets (keys
    and units as in ``type = "post"``), and the part of a ``type = "post"`` entry they share."""

    shape: Literal["square", "circle", "polygon"] = "square"
    size: Length = 30.0  # um, edge or diameter
    height: Length = 150.0  # um
    director: DirectorAngles | tuple[Finite, Finite, Finite] = DirectorAngles()
    sides: Annotated[int, Strict(), Field(ge=0, le=64)] = 0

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

Count = Annotated[int, Strict(), Field(ge=1, le=100_000)]
Index = Annotated[int, Strict(), Field(ge=0)]
Site = Index | tuple[Index, Index]


class PostOverride(_Section):
    """Keys of one post of an array that differ from the template; ``index``: the post's lattice
    index or its (row, col) / (ring, k) label."""

    index: Site
    shape: Literal["square", "circle", "polygon"] | None = None
    size: Length | None = None  # um
    height: Length | None = None  # um
    director: DirectorAngles | tuple[Finite, Finite, Finite] | None = None
    sides: Annotated[int, Strict(), Field(ge=0, le=64)] | None = None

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
    rings: Annotated[int, Strict(), Field(ge=0, le=1000)] | None = None  # radial, rings around the centre
    per_ring: Count | list[Count] | None = None  # radial: posts on each ring
    arc_spacing: Length | None = None  # um, radial: post spacing along each ring (default spacing)
    center_post: Flag = True  # radial: a post at the centre
    spacing_end: Length | None = None  # um, gradient: last gap
    centers: list[tuple[Finite, Finite]] | None = None  # um, custom (offset by center)
    file: str | None = None  # custom: CSV of x, y um (path relative to the working directory)
    missing: list[Site] = []
    post: PostTemplate = PostTemplate()
    overrides: list[PostOverride] = []
    voxel: Voxel | None = None  # um; default simulation.voxel

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo):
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
                f"{stray[0]} is only for layout = {' or '.join(map(repr, users))} "
                f"(this array's layout is {self.layout!r})"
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
            sites = self.site_count()
        except ValueError as err:
            raise ValueError(str(err)) from None
        problem = _too_much_to_check(f"{sites:,} posts", sites * CHECK_BYTES_PER_POST)
        if problem:
            raise ValueError(problem + "; use fewer posts")
        if _geometry_checked(info):
            try:
                self.expand_layout()
            except ValueError as err:
                raise ValueError(str(err)) from None
        return self

    def site_count(self) -> int:
        """Lattice sites of the layout, defects included, counted without building the layout
        (a custom layout's file is read)."""
        if self.layout in ("string", "gradient"):
            return self.count
        if self.layout == "square":
            return self.rows * self.cols
        if self.layout == "radial":
            from lcewarp.geometry.arrays import ring_counts

            rings = ring_counts(self.rings, self.spacing, self.per_ring, self.arc_spacing) if self.rings else []
            return int(np.sum(rings)) + int(self.center_post)
        if self.centers is not None:
            return len(self.centers)
        from lcewarp.geometry.arrays import read_centers_csv

        return len(read_centers_csv(self.file))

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
    joint_angle: Annotated[float, Strict(), Field(gt=0, lt=180, allow_inf_nan=False)] | None = (
        None  # deg; None: the shape's default
    )
    fronds: Annotated[int, Strict(), Field(ge=1, le=32)] = 5  # palm
    trunk_length: Length | None = None  # um, palm (default arm_length)
    center: tuple[Finite, Finite] = (0.0, 0.0)  # um, lab position of the joint
    rotation: Finite = 0.0  # deg, of the structure frame about +z
    director: DirectorAngles | tuple[Finite, Finite, Finite] = DirectorAngles()  # structure frame
    anchor: str | tuple[Finite, Finite] | tuple[Finite, Finite, Finite] = "centre"  # or (u, v[, w]) um
    anchor_arm: Annotated[int, Strict(), Field(ge=0, le=32)] = 0  # arm index for anchor = "arm_end"
    anchor_radius: Length | None = None  # um; default width / 2
    voxel: Voxel | None = None  # um; default simulation.voxel

    @model_validator(mode="after")
    def _check(self):
        from lcewarp.geometry.jointed import ANCHORS

        if isinstance(self.anchor, str) and self.anchor not in (*ANCHORS, "center"):
            raise ValueError(
                f"anchor = {self.anchor!r}: use one of {', '.join(map(repr, ANCHORS))} "
                "or coordinates [u, v] / [u, v, w] um"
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
    scale: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)] | tuple[Positive, Positive, Positive] = (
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

    def measures(self) -> tuple[np.ndarray, float, float]:
        """(bounds (2, 3) um, volume um^3, area um^2 of its voxelized surface) of the placed mesh,
        without voxelizing it: the voxels' faces cover each triangle's area times |n_x| + |n_y| +
        |n_z| (cached; raises ValueError for a missing, unreadable or open file)."""
        return _mesh_measures(self.file, _hashable(self.scale), tuple(self.rotate), tuple(self.center), self.placement)

    def cells(self, voxel: float):
        """(cells, origin, bounds) of the placed, voxelized mesh (cached; raises ValueError)."""
        from lcewarp.geometry.meshfile import mesh_cells

        return mesh_cells(self.file, voxel, self.scale, tuple(self.rotate), tuple(self.center), self.placement)


def _hashable(scale):
    return tuple(scale) if isinstance(scale, (list, tuple)) else scale


@functools.lru_cache(maxsize=32)
def _mesh_measures(file, scale, rotate, center, placement) -> tuple[np.ndarray, float, float]:
    from lcewarp.geometry.meshfile import load_mesh

    mesh = load_mesh(file, scale, rotate, center, placement)
    staircase = float(np.dot(mesh.area_faces, np.abs(mesh.face_normals).sum(axis=1)))
    return np.asarray(mesh.bounds, dtype=np.float64), float(mesh.volume), staircase


StructureSection = Annotated[PostSection | ArraySection | JointedSection | MeshSection, Field(discriminator="type")]


STRUCTURE_TYPES = ("post", "array", "jointed", "mesh")


def geometry_problems(scene, layouts: bool = True) -> list[str]:
    """What only shows once the structures of a scene (lcewarp.scene.Scene) are laid out and
    voxelized: array layouts (missing and overridden posts; skipped with layouts=False, when the
    validation of each array did it), voxel against size, holds, mesh files, overlaps. Structures
    whose voxelization would not fit this machine's memory are reported, not voxelized."""
    problems = [
        p
        for k, s in enumerate(scene.structures)
        if s.type in ("jointed", "mesh") and (p := _voxelizing_problem(k, s, s.voxel or scene.simulation.voxel))
    ]
    for k, s in enumerate(scene.structures):
        if layouts and s.type == "array":
            try:
                s.expand_layout()
            except ValueError as err:
                problems.append(f"structures[{k}]: {err}")
    if problems:
        return problems
    footprints = []
    for k, s in enumerate(scene.structures):
        found, prints = _structure_geometry(k, s, s.voxel or scene.simulation.voxel)
        problems += found
        footprints += prints
    return problems + _overlaps(footprints)


def _voxelizing_problem(k: int, s, voxel: float) -> str:
    """A problem line if voxelizing structure k (a jointed shape or a mesh) at ``voxel`` um
    would need more than half of this machine's memory (its bounding box's grid of cells)."""
    if s.type == "jointed":
        box = s.geometry().bbox()
        extent = np.array([box[1] - box[0], box[3] - box[2], s.thickness])
    else:
        try:
            bounds = s.measures()[0]
        except ValueError:
            return ""  # reported by the mesh check itself
        extent = bounds[1] - bounds[0]
    cells = float(np.prod(np.ceil(extent / voxel) + 1))
    problem = _too_much_to_check(
        f"structures[{k}]: {cells:.3g} voxels of {voxel:g} um over its {' x '.join(f'{e:.4g}' for e in extent)} um "
        "bounding box",
        cells * CHECK_BYTES_PER_GRID_CELL,
    )
    return problem + "; use a larger voxel" if problem else ""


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
