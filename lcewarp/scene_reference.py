"""The scene-file reference (docs/scenes.md), generated from the pydantic scene models.

    python -m lcewarp.scene_reference > docs/scenes.md

Every section, structure type and nested table of :class:`lcewarp.scene.Scene` is walked through
its ``model_fields`` and its JSON schema, so the reference follows the models as they change:
allowed values come from the types and constraints (``gt``, ``ge``, ``lt``, ``le``, ``Literal``
choices, patterns, tuple lengths), defaults from the fields, meanings from each field's
``description``, else from the comment beside or above it in the model's source. Units come
from a field's ``json_schema_extra["unit"]`` where the model gives one, else from :data:`UNITS`
(keyed by field path), else from a unit the description begins with.
"""

from __future__ import annotations

import ast
import functools
import inspect
import io
import json
import math
import re
import textwrap
import tokenize
import typing
from dataclasses import dataclass

from pydantic import BaseModel
from pydantic_core import to_jsonable_python

COMMAND = "python -m lcewarp.scene_reference > docs/scenes.md"

# Units of the fields, by path: "<table>.<field>", where a table is a section ("simulation"),
# a structure type ("structures.post"), a nested table ("structures.array.post"), or
# "*" for a field of that name in any table. Fields without a unit (flags, choices, counts,
# fractions, ratios) have none here.
UNITS = {
    "simulation.duration": "s",
    "simulation.dt": "s",
    "simulation.temperature": "degC",
    "simulation.voxel": "um",
    "material.softening": "1/degC",
    "simulation.temperature_schedule": "[s, degC]",
    "material.kappa": "MPa",
    "material.mu": "MPa",
    "material.beer_length": "um",
    "material.tau": "s",
    "material.tau_reference": "s",
    "*.theta": "deg",
    "*.phi": "deg",
    "*.size": "um",
    "*.height": "um",
    "*.center": "um",
    "*.voxel": "um",
    "*.anchor_radius": "um",
    "structures.array.spacing": "um",
    "structures.array.angle": "deg",
    "structures.array.arc_spacing": "um",
    "structures.array.spacing_end": "um",
    "structures.array.centers": "um",
    "structures.jointed.arm_length": "um",
    "structures.jointed.width": "um",
    "structures.jointed.thickness": "um",
    "structures.jointed.joint_angle": "deg",
    "structures.jointed.trunk_length": "um",
    "structures.jointed.rotation": "deg",
    "structures.jointed.anchor": "um (coordinates)",
    "structures.mesh.scale": "um per file unit",
    "structures.mesh.rotate": "deg",
    "structures.mesh.anchor": "um",
    "lights.intensity": "mW/cm^2",
    "lights.on": "s",
    "lights.half_angle": "deg",
    "output.frame_every": "s",
    "output.checkpoint_every": "s",
    "reduced.penetration_depth": "um",
    "reduced.l_shadow": "um",
    "reduced.p_light": "uN/um^3",
    "reduced.k_x": "uN/um",
    "reduced.k_y": "uN/um",
    "reduced.delta_non": "um",
    "reduced.response_time": "s",
    "reduced.atol": "um",
    "reduced.lamp_angle": "deg",
}

# Meanings of fields whose model gives neither a description nor a comment (a field's own
# description, where the model has one, comes first).
MEANINGS = {
    "simulation.name": "name of the run: the result files are <output.dir>/<name>.h5 and beside it",
    "simulation.duration": "simulated time",
    "simulation.dt": "largest time step; steps are also cut at frame times and light switches",
    "simulation.temperature": 'stage temperature (sets tau with material.tau = "arrhenius")',
    "simulation.voxel": "edge of the cubic voxels (hexahedra) every structure is meshed with",
    "simulation.model": "fem: the finite-element model; analytic: the bimorph of a single square post; "
    "discrete: the array model of cylindrical posts (docs/physics.md)",
    "simulation.device": "where the kernels run: auto (a CUDA GPU if there is one, else the CPU), cpu, cuda, cuda:N",
    "simulation.coupling": "time coupling of light, chemistry and mechanics: split (first order) or "
    "predictor-corrector (second order, twice the work)",
    "simulation.rtol": "relative force residual at which each equilibrium solve stops",
    "simulation.preconditioner": "preconditioner of the Newton systems: geometric multigrid V-cycle or 3x3 "
    "block Jacobi",
    "simulation.stiffness_precision": "storage of the stiffness blocks; float32 halves the traffic of every matrix "
    "product, while forces, energies and the convergence test stay float64",
    "simulation.tangent": "the stiffness of each Newton step: newton assembles it at every iteration; reuse keeps "
    "the last one across iterations and time steps while each step it directs is a full step that cuts the force "
    "residual 4x, and assembles afresh otherwise (the same rtol on the true residual)",
    "simulation.light_cutoff": "a ray stops once its light is below this fraction of the incident (optical depth "
    "ln(1/light_cutoff)): a node deeper in shadow gets less than light_cutoff I0",
    "simulation.temperature_schedule": "stage temperature programme [[t, T], ...], piecewise linear; unset: the "
    "constant temperature",
    "simulation.light_transport": "march: every node's ray marched hex by hex to the light (exact path lengths); "
    "surface_march: only rays from the lit surface go beyond their own structure, the others take the light "
    "arriving at its surface (the march itself where no structure can shade another); recursion: the study's "
    "upstream interpolation scheme",
    "material.kappa": "bulk modulus",
    "material.mu": "shear modulus",
    "material.Im": "Gent limit of the first invariant (finite extensibility); inf gives a neo-Hookean solid",
    "material.alpha_ratio": "strain-order coupling alpha over mu",
    "material.beta": "order lost per unit cis fraction",
    "material.beer_length": "attenuation length l_B of fresh (all-trans) material",
    "material.tau": 'cis-to-trans thermal relaxation time, or "arrhenius" (from the stage temperature); '
    "inf: no relaxation",
    "effects.mechanics": "solve the mechanical equilibrium every step (false: light and chemistry only)",
    "effects.relaxation": "thermal cis-to-trans relaxation (false: tau = infinity)",
    "effects.photobleaching": "attenuation follows the trans fraction (false: frozen at 1/l_B)",
    "effects.shadowing": "light leaving one structure and striking another; auto: on where a ray towards a "
    "light from one structure's reachable region can meet another",
    "effects.self_shadowing": "light leaving a structure and striking it again; auto: on for non-convex "
    "structures and for posts that can tilt so far that they overhang along a ray",
    "effects.thermal_actuation": "bulk thermal order loss while simulation.temperature_schedule changes the "
    "temperature; auto: on when it does",
    "effects.skip_steady": "while every light is off and the cis fraction is below 1e-6 everywhere, steps launch "
    "no kernels (the skipped relaxation is applied exactly when a light comes back on)",
    "material.tau_reference": 'tau at 60 degC, for tau = "arrhenius"',
    "*.theta": "polar angle of the director from +z",
    "*.phi": "azimuth of the director from +x (90: tilted into the yz plane)",
    "structures.mesh.scale": "file units to um: one factor, or one per axis",
    "*.type": "structure type",
    "*.size": "edge (square), diameter (circle) or circumscribed diameter (polygon)",
    "*.height": "height along z",
    "*.center": "base centre (x, y)",
    "*.voxel": "voxel edge of this structure; unset: simulation.voxel",
    "structures.array.center": "midpoint of a string, centre of a lattice or of the rings",
    "structures.array.spacing": "centre to centre (radial: between rings; gradient: the first gap)",
    "structures.array.count": "posts of a string or gradient",
    "structures.array.rows": "rows of a square array",
    "structures.array.cols": "columns of a square array",
    "structures.array.rings": "rings around the centre of a radial array",
    "structures.array.per_ring": "radial: posts on every ring, or a list with one count per ring",
    "structures.array.centers": "custom: post centres, offset by center",
    "structures.array.file": "custom: CSV file of x, y centres (um), relative to the scene file",
    "structures.jointed.fronds": "palm: number of fronds",
    "structures.jointed.anchor": 'anchor point: "centre", "joint" or "arm_end" (on the underside, z = 0), '
    "or structure-frame coordinates [u, v] or [u, v, w] from the joint",
    "structures.jointed.anchor_radius": "the nodes within this distance of the anchor point are fixed; unset: "
    "width / 2",
    "*.name": "name in results and plots (default: <type><index>; array posts: <name>[<lattice index>])",
    "*.shape": "cross-section or outline",
    "*.director": "nematic director: angles {theta, phi} or a vector [x, y, z] (normalized)",
    "*.sides": "number of sides of a polygon post",
    "structures.array.layout": "how the sites are placed (see Rules below)",
    "structures.array.missing": "sites left out (defects), by index or (row, col) / (ring, k); the others keep "
    "their numbers",
    "structures.array.post": "the post every site gets (table below)",
    "structures.array.overrides": "per-post changes of the template (table below)",
    "structures.array.overrides.index": "the post: its lattice index or (row, col) / (ring, k)",
    "structures.jointed.director": "nematic director in the structure frame (turns with rotation)",
    "structures.mesh.file": "closed triangle mesh (STL, OBJ, PLY, ...), relative to the scene file",
    "structures.mesh.clamp": "base: the lowest node layer is fixed; anchor: the nodes within anchor_radius "
    "of anchor are",
    "structures.mesh.director": "nematic director in the lab frame",
    "lights.name": "name in results and the USD stage",
    "lights.direction": "propagation direction (from the source into the scene); z <= 0",
    "lights.intensity": "intensity (a lamp pair: the total of its two sources)",
    "lights.on": "on-intervals [[start, end], ...], sorted, not overlapping; unset: always on",
    "lights.lamp_pair": "a finite lamp: two ideal sources at +-half_angle about direction, half the intensity each",
    "lights.half_angle": "angle of each source of a lamp pair from direction",
    "output.dir": "output folder (relative to the working directory)",
    "output.frame_every": "time between recorded frames",
    "output.checkpoint_every": "time between the frames that also hold the state a run resumes from; unset: each frame",
    "output.fields": "per-node fields stored every frame",
    "output.usd": "write the animated USD stage",
    "output.xdmf": "write the XDMF sidecar (ParaView)",
    "output.plots": "write the PNG plots",
    "output.movie": "write <name>.mp4, the oblique view ray-traced by lcewarp render (needs lcewarp[track])",
    "reduced.kinetics": "first-order activation kinetics of the cis fraction (false: photostationary at once)",
    "reduced.penetration_depth": "depth l_B of the activated layer; unset: material.beer_length",
    "reduced.branch": "analytic model: auto (per lit face), seeking (y1 + y2) or avoiding (y1 - y2)",
    "reduced.bending": "analytic model: the study's closed form or the force and moment balance",
    "reduced.l_shadow": "discrete model: length of each post's triangular shadow",
    "reduced.p_light": "discrete model: force density of activated material per unit cis fraction; unset: beam theory",
    "reduced.k_x": "discrete model: tip spring along x; unset: 3 E I / h^3",
    "reduced.k_y": "discrete model: tip spring along y; unset: 3 E I / h^3",
    "reduced.delta_non": "discrete model: thickness of the non-responsive outer ring",
    "reduced.disks": "discrete model: disks in each post's stack",
    "reduced.cells": "discrete model: Gauss cells across each disk's lit width (even)",
    "reduced.response_time": "discrete model: time constant of the tip following its force; unset: 10 s "
    "without kinetics, 2 s with",
    "reduced.integrator": "discrete model: rk4 (fixed steps) or adaptive (Dormand-Prince 5(4))",
    "reduced.rtol": "discrete model: relative tolerance of the adaptive integrator",
    "reduced.atol": "discrete model: absolute tolerance of the adaptive integrator",
    "reduced.lamp_angle": "discrete model: lights within this angle share one activated crescent",
    "reduced.segments": "discrete model: sides of the cylinder drawn for each post (even)",
}

# What a table is for, shown under its heading (in place of the model's docstring, where it has one).
INTROS = {
    "simulation": "The run: its length, steps, resolution, stage temperature and methods.",
    "material": "The elastomer and its photochemistry (docs/physics.md).",
    "effects": "Switches for the physics; `auto` lets the run decide from the scene, and every decision "
    "and its reason is printed and stored in the result.",
    "structures.mesh": "A closed triangle mesh from a file (STL, OBJ, PLY, ... read by trimesh), scaled to um, "
    "rotated (about x, then y, then z), placed and voxelized at the structure's voxel: a cell belongs to it when "
    "its centre lies inside the surface. The path is relative to the scene file.",
    "lights": "Ideal directional sources (none: a dark run).",
    "output": "What is written, and how often.",
    "structures.post.director": "A director given as angles (it may also be given as a vector `[x, y, z]`).",
}

# Rules that involve several fields (checked when the scene is loaded, before any work).
RULES = [
    "`simulation.dt` must not exceed `simulation.duration`; `output.frame_every` must be at least "
    "`simulation.dt` (frames are written at step ends); `output.checkpoint_every` is a whole number of "
    "`output.frame_every`.",
    "`simulation.temperature_schedule` times increase strictly, and the schedule starts below T_NI = 92 degC.",
    "A structure's voxel (its own `voxel`, else `simulation.voxel`) may not exceed its size, height, "
    "width, thickness or arm length.",
    "Structures (every post of an array counts) may not overlap; an anchor must hold at least one node "
    "and every piece of the structure.",
    "A light's `direction` is non-zero and does not travel upwards (light from below the substrate cannot "
    "reach the posts); its `on` intervals have start < end, sorted, not overlapping.",
    '`shape = "polygon"` needs `sides >= 3`; `sides` is only for polygons; a director vector has non-zero length.',
    'Jointed shapes: `fronds` and `trunk_length` only for `shape = "palm"`; `anchor_arm` only for '
    '`anchor = "arm_end"` and below the shape\'s number of arms.',
    'Mesh files: `clamp = "anchor"` needs `anchor` and `anchor_radius`, which are only for it; the mesh '
    "must be closed (watertight) and larger than a voxel.",
    "Arrays: a custom layout takes exactly one of `centers` and `file`; a gradient needs `count >= 2`; a "
    "radial array takes `per_ring` or `arc_spacing`, not both, and `rings = 0` needs `center_post = true`.",
]

_UNIT_TOKENS = ("mW/cm^2", "uN/um^3", "uN/um", "degC", "MPa", "deg", "um", "s")


@dataclass
class Row:
    key: str
    allowed: str
    default: str
    unit: str
    meaning: str


@dataclass
class Table:
    path: str  # "simulation", "structures.post", "structures.array.post", ...
    heading: str
    intro: str
    rows: list


# -- models ------------------------------------------------------------------------------------


def _models_in(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (through Optional, Union, list, tuple, Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found = []
    for arg in typing.get_args(annotation):
        for m in _models_in(arg):
            if m not in found:
                found.append(m)
    return found


def _is_list(annotation) -> bool:
    origin = typing.get_origin(annotation)
    if origin is list:
        return True
    return any(_is_list(a) for a in typing.get_args(annotation) if typing.get_origin(a) is not None)


def _type_tag(model: type[BaseModel]) -> str | None:
    """The value of a model's ``type`` Literal field (the structures' discriminator), if any."""
    field = model.model_fields.get("type")
    if field is None:
        return None
    args = typing.get_args(field.annotation)
    return str(args[0]) if typing.get_origin(field.annotation) is typing.Literal and len(args) == 1 else None


# -- source comments ---------------------------------------------------------------------------


@functools.cache
def _field_comments(model: type[BaseModel]) -> dict[str, str]:
    """Comment text of each field a model class defines: its inline comments, else a comment block
    of a few words or more right above it."""
    try:
        source = textwrap.dedent(inspect.getsource(model))
    except (OSError, TypeError):
        return {}
    comments: dict[int, str] = {}
    try:
        for tok in tokenize.generate_tokens(io.StringIO(source).readline):
            if tok.type == tokenize.COMMENT:
                comments[tok.start[0]] = tok.string.lstrip("#").strip()
    except tokenize.TokenError:
        return {}
    lines = source.splitlines()
    out = {}
    cls = ast.parse(source).body[0]
    for node in getattr(cls, "body", []):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        inline = [comments[k] for k in range(node.lineno, node.end_lineno + 1) if k in comments]
        above, k = [], node.lineno - 1
        while k >= 1 and lines[k - 1].strip().startswith("#"):
            above.insert(0, comments.get(k, ""))
            k -= 1
        text = " ".join(inline) if inline else " ".join(above)
        if inline or len(text.split()) >= 5:
            out[node.target.id] = text
    return out


def _comment(model: type[BaseModel], name: str) -> str:
    for cls in model.__mro__:
        if isinstance(cls, type) and issubclass(cls, BaseModel) and name in inspect.get_annotations(cls):
            return _field_comments(cls).get(name, "")
    return ""


# -- rendering ---------------------------------------------------------------------------------


def _number(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int) or (isinstance(v, float) and v.is_integer() and abs(v) < 1e6):
        return str(int(v))
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    text = f"{v:g}"
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + ("-" if m.group(1) == "-" else "") + m.group(2), text)


def _value(v) -> str:
    """A default as it is written in TOML (unset for None)."""
    if v is None:
        return "unset"
    if isinstance(v, bool) or isinstance(v, (int, float)):
        return _number(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    return str(v)


def _bounds(s: dict) -> str:
    parts = []
    if "exclusiveMinimum" in s:
        parts.append(f"> {_number(s['exclusiveMinimum'])}")
    elif "minimum" in s:
        parts.append(f">= {_number(s['minimum'])}")
    if "exclusiveMaximum" in s:
        parts.append(f"< {_number(s['exclusiveMaximum'])}")
    elif "maximum" in s:
        parts.append(f"<= {_number(s['maximum'])}")
    return ", ".join(parts)


def _describe(s: dict, defs: dict, refs: dict) -> str:
    """Allowed values of a JSON-schema node, in words."""
    if "$ref" in s:
        name = s["$ref"].rsplit("/", 1)[-1]
        return f"table, see {refs.get(name, name)}"
    if "anyOf" in s or "oneOf" in s:
        options = [o for o in s.get("anyOf", s.get("oneOf", [])) if o.get("type") != "null"]
        return " or ".join(_describe(o, defs, refs) for o in options)
    if "const" in s:
        return _value(s["const"])
    if "enum" in s:
        return " | ".join(_value(v) for v in s["enum"])
    kind = s.get("type")
    if kind in ("number", "integer"):
        bounds = _bounds(s)
        return f"{kind} {bounds}" if bounds else kind
    if kind == "string":
        if "pattern" in s:
            return f"text matching `{s['pattern']}`"
        return "non-empty text" if s.get("minLength", 0) >= 1 else "text"
    if kind == "boolean":
        return "true | false"
    if kind == "array":
        if "prefixItems" in s:
            return "[" + ", ".join(_describe(i, defs, refs) for i in s["prefixItems"]) + "]"
        items = _describe(s.get("items", {}), defs, refs)
        text = f"list of {items}"
        if s.get("minItems"):
            text += f" (at least {s['minItems']})"
        return text
    return kind or "any"


def _unit(path: str, name: str, field, comment: str) -> str:
    extra = field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}
    if extra.get("unit"):
        return str(extra["unit"])
    for key in (path, f"*.{name}"):
        if key in UNITS:
            return UNITS[key]
    return _leading_unit(comment)[0]


def _leading_unit(text: str) -> tuple[str, str]:
    """(unit, rest) of a comment that begins with a unit ("um, edge or diameter"), else ("", text)."""
    for unit in _UNIT_TOKENS:
        m = re.match(rf"{re.escape(unit)}(?![\w/^])[\s,;:]*(.*)$", text.strip())
        if m:
            return unit, m.group(1)
    return "", text


def _meaning(path: str, name: str, model: type[BaseModel], field) -> tuple[str, str]:
    """(meaning, the field's source comment) of a field."""
    comment = " ".join(_comment(model, name).split())
    text = field.description or MEANINGS.get(path) or _leading_unit(comment)[1] or MEANINGS.get(f"*.{name}", "")
    text = re.sub(r"\bNone\b", "unset", " ".join(str(text).split()))
    return text, comment


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _table(model: type[BaseModel], path: str, heading: str, defs: dict, refs: dict) -> Table:
    schema = defs.get(model.__name__, model.model_json_schema())
    props, required = schema.get("properties", {}), set(schema.get("required", []))
    rows = []
    for name, field in model.model_fields.items():
        prop = props.get(name, {})
        key = field.alias or name
        meaning, comment = _meaning(f"{path}.{name}", name, model, field)
        unit = _unit(f"{path}.{name}", name, field, comment)
        default = "required" if name in required else _value(to_jsonable_python(field.get_default()))
        rows.append(Row(key, _describe(prop, defs, refs), default, unit, meaning))
    doc = inspect.getdoc(model) if model.__doc__ and model.__doc__ is not _base_doc(model) else ""
    doc = " ".join(s for s in re.split(r"(?<=\.)\s+", " ".join((doc or "").split())) if "docstring" not in s)
    return Table(path, heading, INTROS.get(path) or doc.replace("``", "`"), rows)


def _base_doc(model):
    """The docstring a model inherits from a base (not its own)."""
    for base in model.__mro__[1:]:
        if base.__doc__:
            return base.__doc__
    return None


def scene_tables() -> list[Table]:
    """Every table of a scene file, in the order of the file: each section or structure type, then
    the tables nested in it (a nested model is described where it first appears)."""
    from lcewarp.scene import Scene

    defs = Scene.model_json_schema().get("$defs", {})
    entries: list[tuple] = []
    seen: set[type] = set()
    refs: dict[str, str] = {}

    def walk(model, path, heading):
        seen.add(model)
        refs.setdefault(model.__name__, f"`{path}`")
        entries.append((model, path, heading))
        for name, field in model.model_fields.items():
            for sub in _models_in(field.annotation):
                if sub not in seen:
                    sub_path = f"{path}.{name}"
                    walk(sub, sub_path, f"`{sub_path}`" + (" (each item)" if _is_list(field.annotation) else ""))

    for name, field in Scene.model_fields.items():
        models = _models_in(field.annotation)
        if len(models) > 1 or (models and _type_tag(models[0])):
            for m in models:
                tag = _type_tag(m) or m.__name__
                walk(m, f"{name}.{tag}", f'`[[{name}]]` type = "{tag}"')
        elif models:
            walk(models[0], name, f"`[[{name}]]`" if _is_list(field.annotation) else f"`[{name}]`")
    return [_table(m, p, h, defs, refs) for m, p, h in entries]


def _layout_rules() -> list[str]:
    from lcewarp import scene

    required = getattr(scene, "_LAYOUT_REQUIRED", None)
    optional = getattr(scene, "_LAYOUT_OPTIONAL", None)
    if not isinstance(required, dict) or not isinstance(optional, dict):
        return []
    lines = []
    for layout, keys in required.items():
        need = ", ".join(f"`{k}`" for k in keys) or "nothing more"
        may = ", ".join(f"`{k}`" for k in optional.get(layout, ()))
        lines.append(f'`layout = "{layout}"` needs {need}' + (f"; may take {may}" if may else ""))
    return lines


def scene_reference_markdown() -> str:
    """docs/scenes.md: every scene field with its allowed values, default, unit and meaning."""
    out = [
        "# Scene files",
        "",
        f"<!-- Generated from the scene models by `{COMMAND}`; edit the models, not this file. -->",
        "",
        "A scene is a TOML file of tables: `[simulation]`, `[material]`, `[effects]`, one `[[structures]]` per",
        "structure, one `[[lights]]` per light, `[output]` and `[reduced]`. Every key is optional except",
        "those marked *required*; an unknown key, a wrong type, a number out of range or a rule below broken",
        "stops the run before any work, with one line per problem naming the field and what is allowed.",
        "`lcewarp check SCENE` checks a file without running it. Any value can be overridden on the",
        "command line: `--set simulation.dt=0.5`, `--set lights.0.intensity=42`,",
        "`--set structures.0.director.theta=45` (dotted keys, list items by index, TOML values).",
        "",
        "Numbers are finite, except `material.Im = inf` (a neo-Hookean solid) and `material.tau = inf` (no",
        "thermal relaxation). Lengths are in um, times in s, angles in deg, temperatures in degC, moduli in MPa",
        "and intensities in mW/cm^2. Files a scene names (meshes, centre lists) are relative to the scene file.",
        "",
    ]
    for table in scene_tables():
        out += [f"## {table.heading}", ""]
        if table.intro:
            out += [table.intro, ""]
        out += ["| key | allowed | default | unit | meaning |", "|---|---|---|---|---|"]
        for r in table.rows:
            out.append(
                f"| `{r.key}` | {_cell(r.allowed)} | {_cell(r.default)} | {_cell(r.unit)} | {_cell(r.meaning)} |"
            )
        out.append("")
    out += ["## Rules across fields", ""]
    out += [f"- {rule}" for rule in RULES + _layout_rules()]
    out.append("")
    return "\n".join(out)


def main() -> int:
    import sys

    sys.stdout.write(scene_reference_markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
