"""What a scene will need, known before any work, and the checks that refuse it early.

    plan = plan_scene(scene)                      # sizes from the scene's dimensions alone
    problems = refusals(plan, "cuda:0", out_dir)  # too large for the device, an output folder that is a file
    notes = warnings(scene)                       # runs that would work, but likely not as meant

The estimates voxelize nothing and allocate nothing: a post is a prism of its cross-section
(cells = area / voxel^2 per layer, round(height / voxel) layers), an array counts its lattice
sites without building them, a jointed shape sums its arms' outlines, a mesh file is measured
(bounding box, volume, surface area) by trimesh. Hex and node counts of prisms are exact for
square posts and within a few per cent otherwise; device memory and result size follow from them
with the bytes each hex, node and recorded value takes.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lcewarp.scene import Scene, SceneError

# Device memory per hex and per node of the model and solver at their peak (bytes), from the
# arrays they allocate: the per-Gauss-point stiffness factors (8 x 280 bytes a hex,
# EquilibriumSolver.gauss_terms) and the stiffness blocks (27 a node) dominate.
BYTES_PER_HEX = 64 * 4 + 8 * 4 + 24 + 8 * 4 + 8 * 280


def bytes_per_node(stiffness_precision: str = "float64") -> int:
    """Device bytes per node at the peak: the stiffness blocks and the copy of them held while the
    multigrid hierarchy is built; the hierarchy (about 0.24 coarse nodes a fine node, with their
    blocks, inverses and vectors, and the prolongation: 879 bytes a node in float64, counted on a
    16-post model); the solver's vectors; and 600 bytes of what the arrays counted here leave out
    (the light's scratch for each light, the BVH, launch buffers): the excess, the same within 1 %
    for 400 and 1,000 posts at 3 um in float64 and float32, of the memory pool's high-water mark
    on an H200 over this count (docs/performance.md)."""
    block = 72 if stiffness_precision == "float64" else 36
    multigrid = int(0.24 * 27 * block) + 413
    return 2 * 27 * block + multigrid + 20 * 24 + 72 + 64 + 600


BYTES_PER_NODE = bytes_per_node()  # float64: the bound where the precision is not known yet

# Bytes per node of each recorded field (float64), and the HDF5 result's fixed parts.
FIELD_BYTES = {"positions": 24, "trans_fraction": 8, "intensity": 8}
LOG_BYTES = 1 << 16
MANY_STEPS = 1_000_000


@dataclass
class Plan:
    """Sizes of one scene's run. Counts of the FE mesh (hexes, nodes; surface nodes and quads of
    its boundary) or, for the reduced models, of the drawn posts; steps and frames of the time
    loop; device_bytes, result_bytes (HDF5, before compression) and usd_bytes estimated."""

    name: str
    model: str
    structures: int
    hexes: int
    nodes: int
    surface_nodes: int
    surface_quads: int
    lights: int
    steps: int
    frames: int
    fields: list
    device_bytes: int
    result_bytes: int
    usd_bytes: int
    notes: list = field(default_factory=list)

    @property
    def dofs(self) -> int:
        """Unknowns of each equilibrium solve: 3 displacement components per node."""
        return 3 * self.nodes

    def lines(self, scene: Scene) -> list[str]:
        """The plan as printed by ``lcewarp check`` and ``lcewarp run``."""
        sim, out = scene.simulation, scene.output
        if self.model == "fem":
            mesh = f"{self.hexes:,} hexes, {self.nodes:,} nodes, {self.dofs:,} DOFs (voxel {sim.voxel:g} um)"
        else:
            mesh = f"{self.model} model, {self.surface_nodes:,} surface nodes drawn"
        files = f"result ~ {size_text(self.result_bytes)} (HDF5, before compression)"
        if out.usd:
            files += f", USD ~ {size_text(self.usd_bytes)}"
        return [
            f"  plan: {self.structures:,} structure(s), {mesh}; {self.lights} light(s)",
            f"  time: {self.steps:,} steps of up to {sim.dt:g} s, {self.frames:,} frames every "
            f"{out.frame_every:g} s over {sim.duration:g} s, a checkpoint every "
            f"{out.checkpoint_every or out.frame_every:g} s",
            f"  needs: device memory ~ {size_text(self.device_bytes)}; {files}; "
            f"fields {', '.join(self.fields) or 'none'}",
        ]


def size_text(nbytes: float) -> str:
    """1536 -> '1.5 KiB'."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(nbytes) < 1024 or unit == "TiB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return ""


# -- structure sizes -----------------------------------------------------------------------


@dataclass
class _Size:
    """Counts of one or more structures: structures, hexes, nodes, surface nodes (quads ~ the same)."""

    structures: int = 0
    hexes: float = 0.0
    nodes: float = 0.0
    surface: float = 0.0

    def add(self, other: _Size, times: float = 1.0) -> None:
        self.structures += int(round(other.structures * times))
        self.hexes += other.hexes * times
        self.nodes += other.nodes * times
        self.surface += other.surface * times


def _prism(area: float, perimeter: float, layers: int) -> _Size:
    """A prism of ``area`` cells per layer with ``perimeter`` cell edges around it, ``layers``
    layers: hexes, nodes (grid points of its layers) and boundary nodes. Exact for rectangles."""
    if area <= 0 or layers <= 0:
        return _Size(1)
    plane = area + perimeter / 2 + 1  # grid points of one layer (Pick)
    return _Size(1, area * layers, plane * (layers + 1), 2 * plane + perimeter * max(layers - 1, 0))


def _post_size(shape: str, size: float, height: float, sides: int, voxel: float) -> _Size:
    """A post as post_cells voxelizes it: n = round(size / voxel) cells across, round(height / voxel)
    layers; a voxelized convex section has the staircase boundary of its bounding box, 4 n edges."""
    n = max(1, round(size / voxel))
    if shape == "circle":
        area = math.pi / 4 * n * n
    elif shape == "polygon":
        area = sides / 8 * math.sin(2 * math.pi / sides) * n * n
    else:
        area = n * n
    return _prism(area, 4 * n, max(1, round(height / voxel)))


def _array_size(s, voxel: float) -> _Size:
    """The posts of an array: lattice sites less the missing ones, overridden posts on their own."""
    template = s.post
    posts = s.site_count() - len({str(m) for m in s.missing})
    total = _Size()
    for o in s.overrides:
        changed = {**template.model_dump(), **o.changes()}
        total.add(_post_size(changed["shape"], changed["size"], changed["height"], changed["sides"], voxel))
    rest = max(posts - len(s.overrides), 0)
    total.add(_post_size(template.shape, template.size, template.height, template.sides, voxel), rest)
    return total


def _jointed_size(s, voxel: float) -> _Size:
    """A jointed shape: the outline's pieces (arms as polygons, rounded ends as disks), summed;
    the boundary of the voxelized outline is a staircase, as long as the outline's L1 length."""
    polygons, disks = s.geometry().pieces()
    area, perimeter = 0.0, 0.0
    for p in polygons:
        x, y = p[:, 0], p[:, 1]
        area += 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))
        perimeter += float(np.abs(np.diff(p, axis=0, append=p[:1])).sum())
    area += sum(math.pi * r * r for _, r in disks)
    perimeter += sum(8 * r for _, r in disks)
    return _prism(area / voxel**2, perimeter / voxel, max(1, round(s.thickness / voxel)))


def _mesh_size(s, voxel: float) -> _Size:
    """A mesh file: volume / voxel^3 hexes, the voxelized surface's area / voxel^2 boundary nodes
    (nothing if it cannot be read: the scene's geometry check reports why)."""
    try:
        _, volume, area = s.measures()
    except ValueError:
        return _Size(1)
    surface = area / voxel**2
    return _Size(1, volume / voxel**3, volume / voxel**3 + surface / 2, surface)


def _fem_size(scene: Scene) -> _Size:
    total = _Size()
    for s in scene.structures:
        v = s.voxel or scene.simulation.voxel
        if s.type == "post":
            total.add(_post_size(s.shape, s.size, s.height, s.sides, v))
        elif s.type == "array":
            total.add(_array_size(s, v))
        elif s.type == "jointed":
            total.add(_jointed_size(s, v))
        else:
            total.add(_mesh_size(s, v))
    return total


def estimated_hexes(scene: Scene) -> int:
    """Hexes the scene will voxelize into, from its dimensions alone (no voxelization)."""
    return int(_fem_size(scene).hexes)


def fem_needs(scene: Scene) -> tuple[int, int]:
    """(hexes, device bytes) of the scene's finite-element model, whatever simulation.model says
    (``lcewarp tiers`` runs the reduced scenes with the FE model too)."""
    size = _fem_size(scene)
    nodes_bytes = size.nodes * bytes_per_node(scene.simulation.stiffness_precision)
    return int(size.hexes), int(size.hexes * BYTES_PER_HEX + nodes_bytes)


# -- time loop -----------------------------------------------------------------------------


def frame_count(duration: float, frame_every: float) -> int:
    """Frames of lcewarp.runner.frame_times: 0, frame_every, ... and the end."""
    count = int(math.floor(duration / frame_every + 1e-9))
    return count + 1 + int(duration - count * frame_every > 1e-9 * duration)


def step_count(duration: float, dt: float, frame_every: float) -> int:
    """Steps of the time loop: each frame interval in steps of at most dt (light switches are
    resolved inside a step and add none)."""
    full = int(math.floor(duration / frame_every + 1e-9))
    rest = duration - full * frame_every
    steps = full * math.ceil(frame_every / dt - 1e-9)
    return steps + (math.ceil(rest / dt - 1e-9) if rest > 1e-9 * duration else 0)


# -- the plan ------------------------------------------------------------------------------


def plan_scene(scene: Scene) -> Plan:
    """The sizes of a validated scene's run (see the module); the geometry checks need not
    have run (load_scene(..., geometry=False))."""
    sim, out = scene.simulation, scene.output
    fields = list(dict.fromkeys(out.fields))
    lights = sum(2 if light.lamp_pair else 1 for light in scene.lights)
    frames = frame_count(sim.duration, out.frame_every)
    if sim.model == "fem":
        size = _fem_size(scene)
        hexes, nodes, surface = int(size.hexes), int(size.nodes), int(size.surface)
        structures = size.structures
        device = hexes * BYTES_PER_HEX + nodes * bytes_per_node(sim.stiffness_precision)
    else:
        structures = _post_count(scene)
        per_post = 24 if sim.model == "analytic" else 2 * scene.reduced.segments
        hexes, nodes = 0, structures * per_post
        surface = nodes
        disks = scene.reduced.disks * scene.reduced.cells if sim.model == "discrete" else 1
        device = structures * (disks * 64 + per_post * 48)
    # The run log is stored once and in each of the two checkpoint slots.
    static = nodes * (24 + 4 + 2 * 56) + hexes * 32 + surface * (4 + 20) + 3 * LOG_BYTES
    per_frame = 8 + structures * 32 + surface * 16 + lights + nodes * sum(FIELD_BYTES[f] for f in fields)
    return Plan(
        name=sim.name,
        model=sim.model,
        structures=structures,
        hexes=hexes,
        nodes=nodes,
        surface_nodes=surface,
        surface_quads=surface,
        lights=lights,
        steps=step_count(sim.duration, sim.dt, out.frame_every),
        frames=frames,
        fields=fields,
        device_bytes=int(device),
        result_bytes=int(static + frames * per_frame),
        usd_bytes=int(surface * 16 * (frames + 1)) if out.usd else 0,
    )


def _post_count(scene: Scene) -> int:
    count = 0
    for s in scene.structures:
        count += s.site_count() - len({str(m) for m in s.missing}) if s.type == "array" else 1
    return count


# -- refusals and warnings -----------------------------------------------------------------


def memory_problem(need: float, device: str, what: str) -> str:
    """A problem line if ``need`` bytes exceed 80% of the device's memory ("" if they fit)."""
    from lcewarp.device import device_memory

    available = device_memory(device)
    if need <= 0.8 * available:
        return ""
    return (
        f"the scene needs about {size_text(need)} for {what}, more than 80% of the "
        f"{size_text(available)} of {device}; use a larger simulation.voxel or fewer structures"
    )


def check_memory(hexes: int, device: str) -> None:
    """Refuse a mesh of ``hexes`` hexes that would not fit the device, before any heavy work
    (raises SceneError); about one node per hex in voxel solids."""
    problem = memory_problem(hexes * (BYTES_PER_HEX + BYTES_PER_NODE), device, f"{hexes:,} hexes")
    if problem:
        raise SceneError(problem)


def output_problem(out_dir: str | Path, label: str = "output.dir") -> str:
    """A problem line if results cannot be written under ``out_dir`` ("" if they can): it is a
    file, lies under a file, or its nearest existing folder is not writable."""
    path = Path(out_dir)
    if path.exists() and not path.is_dir():
        return f"{label} = {str(path)!r} is a file, not a folder"
    parent = path
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        return f"{label} = {str(path)!r} cannot be made: {str(parent)!r} is a file"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{label} = {str(path)!r}: the folder {str(parent)!r} is not writable"
    return ""


def refusals(plan: Plan, device: str | None, out_dir: str | Path | None = None, label: str = "output.dir") -> list[str]:
    """Why the planned run cannot start on ``device`` (resolved, e.g. "cpu", "cuda:0"; None: no
    memory check) writing under ``out_dir`` (None: writes nothing); empty when it can."""
    what = f"{plan.hexes:,} hexes" if plan.model == "fem" else f"{plan.structures:,} posts"
    problems = [memory_problem(plan.device_bytes, device, what) if device is not None else ""]
    if out_dir is not None:
        problems.append(output_problem(out_dir, label))
    return [p for p in problems if p]


def warnings(scene: Scene, plan: Plan | None = None) -> list[str]:
    """Scenes that run, but likely not as meant: a light that never shines during the run,
    more than a million time steps, frames further apart than the run is long."""
    sim, out = scene.simulation, scene.output
    found = []
    for k, light in enumerate(scene.lights):
        if light.on is not None and not any(start < sim.duration for start, _ in light.on):
            name = f" ({light.name})" if light.name else ""
            shown = ", ".join(f"[{a:g}, {b:g}]" for a, b in light.on) or "none"
            found.append(
                f"lights[{k}]{name} never shines: its on-intervals ({shown} s) start after the run ends "
                f"(simulation.duration = {sim.duration:g} s)"
            )
    steps = plan.steps if plan is not None else step_count(sim.duration, sim.dt, out.frame_every)
    if steps > MANY_STEPS:
        found.append(
            f"{steps:,} time steps (simulation.duration = {sim.duration:g} s at dt = {sim.dt:g} s): "
            "this run will take long; is dt meant to be this small?"
        )
    if out.frame_every > sim.duration:
        found.append(
            f"output.frame_every = {out.frame_every:g} s is longer than simulation.duration = {sim.duration:g} s: "
            "only the first and the last frame are written"
        )
    return found
