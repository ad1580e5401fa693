"""Which physics a scene calls for: the effect plan, with the reason for every decision.

Effects and their switches ([effects] in a scene; "auto" lets the rules below decide):

- mechanics: quasi-static equilibrium every step (false: optics and chemistry only).
- light_transport: attenuation through the structures; off while every light is off.
- photobleaching: attenuation follows the trans fraction (false: frozen at 1/l_B).
- inter_shadowing ("shadowing"): light leaving one structure and striking another (BVH).
  auto: on only if some structure, anywhere within its reachable region (rest box grown by a
  bound on its deflection), lies on a ray towards a light from another structure's region.
- self_shadowing: light leaving a structure and striking it again. auto: on for a non-convex
  structure (jointed shapes, meshes) and for posts that can tilt far enough that their upper part
  overhangs their lower part as seen from a light (tilt bound > 90 deg - light elevation).
- relaxation: thermal cis-to-trans relaxation (false: tau = infinity).
- temperature_dependence: tau(T) from the Arrhenius fit (material.tau = "arrhenius").
- thermal_actuation: bulk order loss S(T)/S(T0) when the temperature changes during the run
  (simulation.temperature_schedule); auto: on iff the schedule changes the temperature.
- skip_steady: while every light is off and the cis fraction has relaxed below 1e-6 everywhere
  (so the shape is at rest within 1e-6 of the largest deflection), dark steps launch no kernels;
  the skipped relaxation is applied exactly, in one step, when a light comes back on.
- light_schedule: steps are cut at the lights' switching times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

Auto = bool | Literal["auto"]


class EffectsSection(BaseModel):
    """[effects]: switches for the physics of a scene (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
    mechanics: bool = True
    relaxation: bool = True
    photobleaching: bool = True
    shadowing: Auto = "auto"  # inter-structure shadowing (BVH)
    self_shadowing: Auto = "auto"
    thermal_actuation: Auto = "auto"
    skip_steady: bool = True


@dataclass(frozen=True)
class Effects:
    """The physics a :class:`lcewarp.simulation.Simulation` runs (see the module docstring);
    a scene's are its :class:`EffectPlan`'s decisions (:meth:`EffectPlan.effects`)."""

    mechanics: bool = True
    inter_shadowing: bool = True
    self_shadowing: bool = True
    photobleaching: bool = True
    relaxation: bool = True
    thermal_actuation: bool = False
    skip_steady: bool = True


@dataclass
class EffectPlan:
    """Resolved effects: decisions[name] = {"ran": bool, "why": str}."""

    decisions: dict = field(default_factory=dict)

    def ran(self, name: str) -> bool:
        return bool(self.decisions[name]["ran"])

    def set(self, name: str, ran: bool, why: str) -> None:
        self.decisions[name] = {"ran": bool(ran), "why": why}

    def effects(self) -> Effects:
        """The switches a Simulation takes."""
        from dataclasses import fields

        return Effects(**{f.name: self.ran(f.name) for f in fields(Effects)})


def tilt_bound(size: float, height: float, alpha_ratio: float, beta: float) -> float:
    """Upper bound (rad) of the tilt of a post's axis: the largest bimorph curvature
    1.5 eps / size (two bonded layers of equal stiffness, Timoshenko's bimetal at its optimal
    thickness ratio) over the whole height, plus the shear tilt 2 eps, with
    eps = 1.5 alpha beta / (2 mu) the largest free strain of fully isomerized material."""
    eps = 1.5 * alpha_ratio * beta / 2.0
    return min(math.pi, 1.5 * eps * height / size + 2.0 * eps)


def _light_elevation(direction) -> float:
    """Angle (rad) of the ray towards the light above the horizontal (0 = horizontal light)."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    return math.asin(min(1.0, max(-1.0, -d[2])))


def reachable_boxes(mesh, tilt: np.ndarray) -> np.ndarray:
    """(P, 2, 3) rest bounding box of each structure grown by its deflection bound, um."""
    P = mesh.structure_count
    lo = np.full((P, 3), np.inf)
    hi = np.full((P, 3), -np.inf)
    for k in range(3):
        np.minimum.at(lo[:, k], mesh.structure_of_node, mesh.rest_positions[:, k])
        np.maximum.at(hi[:, k], mesh.structure_of_node, mesh.rest_positions[:, k])
    height = hi[:, 2] - lo[:, 2]
    grow = height * np.minimum(1.0, np.sin(np.minimum(tilt, math.pi / 2)) + 0.05)
    lo = lo - np.stack([grow, grow, 0.1 * height], axis=1)
    hi = hi + np.stack([grow, grow, 0.1 * height], axis=1)
    return np.stack([lo, hi], axis=1)


def structures_can_shade_each_other(boxes: np.ndarray, toward_light: np.ndarray) -> bool:
    """Whether a ray towards the light from inside one box can reach another box.

    Conservative (never says no when yes): each box is replaced by its bounding sphere; a ray
    from sphere A along u reaches sphere B if B lies ahead of A along u and their centres are
    closer than the sum of radii across u.
    """
    u = toward_light / np.linalg.norm(toward_light)
    centre = boxes.mean(axis=1)
    radius = 0.5 * np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1)
    P = len(centre)
    if P < 2:
        return False
    along = centre @ u
    across = centre - along[:, None] * u[None, :]
    order = np.argsort(along)
    # Pairs (a, b) with b ahead of a (towards the light) by more than -(ra + rb), close across u.
    for start in range(0, P, 512):
        a = order[start : start + 512]
        d_across = np.linalg.norm(across[a][:, None, :] - across[None, :, :], axis=2)
        ahead = along[None, :] - along[a][:, None] > -(radius[a][:, None] + radius[None, :])
        close = d_across < radius[a][:, None] + radius[None, :]
        hit = ahead & close
        hit[np.arange(len(a)), a] = False
        if hit.any():
            return True
    return False


def plan_effects(scene, mesh, convex: list[bool], post_dims: list[tuple[float, float]]) -> EffectPlan:
    """Decide the effects of a scene for its built mesh.

    convex[s]: whether structure s is convex at rest (posts of convex section); post_dims[s]:
    (size, height) um used for the tilt bound.
    """
    plan = EffectPlan()
    any_on = any(light.intensity > 0 for light in scene.lights)
    _plan_switches(plan, scene, any_on)
    material = scene.material
    tilts = np.array([tilt_bound(size, height, material.alpha_ratio, material.beta) for size, height in post_dims])
    directions = _source_directions(scene.lights)
    _plan_inter_shadowing(plan, scene.effects, mesh, tilts, directions, any_on)
    _plan_self_shadowing(plan, scene.effects, convex, tilts, directions, any_on)
    return plan


def _plan_switches(plan: EffectPlan, scene, any_on: bool) -> None:
    """The effects a scene switches directly (mechanics, relaxation, ...) and the light's."""
    e = scene.effects
    plan.set(
        "mechanics", e.mechanics, "default" if e.mechanics else "effects.mechanics = false: optics and chemistry only"
    )
    plan.set("light_transport", any_on, "a light with intensity > 0" if any_on else "no light is ever on")
    plan.set(
        "photobleaching",
        any_on and e.photobleaching,
        "attenuation follows the trans fraction"
        if e.photobleaching
        else "effects.photobleaching = false: attenuation frozen at 1/l_B",
    )
    plan.set(
        "relaxation",
        e.relaxation,
        "thermal cis-to-trans relaxation" if e.relaxation else "effects.relaxation = false: tau = infinity",
    )
    arr = scene.material.tau == "arrhenius"
    plan.set(
        "temperature_dependence", arr, "material.tau = 'arrhenius'" if arr else f"tau fixed at {scene.material.tau} s"
    )
    from lcewarp.material import Material

    material = scene.material
    start = scene.simulation.start_temperature
    softened = material.softening > 0 and start != 60.0
    if softened:
        mu = Material.from_section(material).shear_modulus(start)
        alpha = "alpha follows it" if material.nematic_coupling == "with_modulus" else "alpha fixed at its 60 C value"
        why = f"mu({start:g} C) = {mu:.3g} MPa (material.softening = {material.softening:g} /degC), {alpha}"
    else:
        why = "material.softening = 0" if material.softening == 0 else "the stage is at 60 C, the reference"
    plan.set("softening", softened, why)
    schedule = scene.simulation.temperature_schedule
    varies = bool(schedule) and len({T for _, T in schedule} | {scene.simulation.temperature}) > 1
    if e.thermal_actuation == "auto":
        plan.set(
            "thermal_actuation",
            varies,
            "auto: the temperature schedule changes the temperature"
            if varies
            else "auto: constant stage temperature (its order loss is part of the rest state)",
        )
    else:
        plan.set(
            "thermal_actuation",
            bool(e.thermal_actuation),
            f"effects.thermal_actuation = {str(e.thermal_actuation).lower()}",
        )
    plan.set("light_schedule", any(light.on is not None for light in scene.lights), "steps cut at light switches")
    plan.set(
        "skip_steady",
        e.skip_steady,
        "dark, relaxed steps launch no kernels" if e.skip_steady else "effects.skip_steady = false",
    )


def _source_directions(lights) -> list[np.ndarray]:
    """Propagation directions of the lit sources (a lamp pair's two)."""
    from lcewarp.light import lamp_pair

    directions = []
    for light in lights:
        if light.intensity <= 0:
            continue
        if light.lamp_pair:
            directions += [np.asarray(x.direction) for x in lamp_pair(light.direction, 1.0, light.half_angle)]
        else:
            directions.append(np.asarray(light.direction, float))
    return directions


def _plan_inter_shadowing(plan: EffectPlan, e, mesh, tilts, directions, any_on: bool) -> None:
    if e.shadowing != "auto":
        plan.set("inter_shadowing", bool(e.shadowing) and any_on, f"effects.shadowing = {str(e.shadowing).lower()}")
    elif not any_on:
        plan.set("inter_shadowing", False, "auto: no light")
    elif mesh.structure_count < 2:
        plan.set("inter_shadowing", False, "auto: a single structure")
    else:
        boxes = reachable_boxes(mesh, tilts)
        meet = any(structures_can_shade_each_other(boxes, -d) for d in directions)
        plan.set(
            "inter_shadowing",
            meet,
            "auto: some structure lies on a ray towards a light from another"
            if meet
            else "auto: no ray towards a light from any structure's reachable region meets another structure",
        )


def _plan_self_shadowing(plan: EffectPlan, e, convex, tilts, directions, any_on: bool) -> None:
    if e.self_shadowing != "auto":
        plan.set(
            "self_shadowing",
            bool(e.self_shadowing) and any_on,
            f"effects.self_shadowing = {str(e.self_shadowing).lower()}",
        )
    elif not any_on:
        plan.set("self_shadowing", False, "auto: no light")
    elif not all(convex):
        plan.set("self_shadowing", True, "auto: a non-convex structure")
    else:
        elevation = max(_light_elevation(d) for d in directions)
        overhang = bool(np.any(tilts > math.pi / 2 - elevation))
        reach = f"auto: posts can tilt up to {math.degrees(tilts.max()):.0f} deg and the light rises"
        plan.set(
            "self_shadowing",
            overhang,
            f"{reach} {round(math.degrees(elevation)) + 0:d} deg: "
            + ("an upper part can overhang the lower one" if overhang else "no part can overhang another along a ray"),
        )


# Thermal order: Haller's law S(T) = (1 - T/T_NI)^b (kelvin) below T_NI, 0 above [lcewarp assumption].
T_NEMATIC_ISOTROPIC = 92.0  # degC, the study
HALLER_EXPONENT = 0.25


def order_parameter(temperature: float) -> float:
    """Nematic order S(T) relative to perfect order (Haller's law), dimensionless."""
    t, t_ni = temperature + 273.15, T_NEMATIC_ISOTROPIC + 273.15
    return (1.0 - t / t_ni) ** HALLER_EXPONENT if t < t_ni else 0.0


def temperature_at(schedule, start_temperature: float, t: float) -> float:
    """Stage temperature (degC) at time t (s): piecewise linear through the schedule points."""
    if not schedule:
        return start_temperature
    times = np.array([p[0] for p in schedule], float)
    temps = np.array([p[1] for p in schedule], float)
    return float(np.interp(t, times, temps))


def _cross2(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise vertices) of 2D points, Andrew's monotone chain."""
    pts = np.unique(points, axis=0)
    if len(pts) < 3:
        return pts

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and _cross2(out[-1] - out[-2], p - out[-2]) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def structure_geometry(mesh) -> tuple[list[bool], list[tuple[float, float]]]:
    """Per structure: whether it is convex at rest (a vertical prism whose voxel section holds
    every cell centre inside its convex hull), and (size, height) um (smaller horizontal extent,
    vertical extent) for the tilt bound. The convexity of one cell layout is worked out once
    (the posts of an array share theirs)."""
    # A voxel hex's corner 0 is its lowest: the corners give the cells' lattice positions as well
    # as the centres would, without averaging eight corners of every hex.
    corners = mesh.rest_positions[mesh.hexes[:, 0]]
    convex, dims, layouts = [], [], {}
    for s in range(mesh.structure_count):
        c = corners[mesh.element_offsets[s] : mesh.element_offsets[s + 1]]
        ijk = np.round((c - c.min(axis=0)) / float(mesh.voxel_sizes[s])).astype(np.int64)
        nodes = mesh.rest_positions[mesh.node_offsets[s] : mesh.node_offsets[s + 1]]
        lo, hi = nodes.min(axis=0), nodes.max(axis=0)
        dims.append((float(min(hi[0] - lo[0], hi[1] - lo[1])), float(hi[2] - lo[2])))
        key = (ijk.shape, ijk.tobytes())
        if key not in layouts:
            layouts[key] = _convex_prism(ijk)
        convex.append(layouts[key])
    return convex, dims


def _convex_prism(ijk: np.ndarray) -> bool:
    """Whether cells at integer positions ijk (n, 3) form a vertical prism whose section holds
    every lattice point inside its convex hull."""
    layers = np.unique(ijk[:, 2])
    section = {tuple(x) for x in ijk[ijk[:, 2] == layers[0]][:, :2]}
    if not all({tuple(x) for x in ijk[ijk[:, 2] == k][:, :2]} == section for k in layers):
        return False
    sec = np.array(sorted(section), dtype=np.float64)
    hull = _hull_2d(sec)
    if len(hull) < 3:
        return True
    gi, gj = np.meshgrid(
        np.arange(sec[:, 0].min(), sec[:, 0].max() + 1),
        np.arange(sec[:, 1].min(), sec[:, 1].max() + 1),
        indexing="ij",
    )
    grid = np.stack([gi.ravel(), gj.ravel()], axis=1)
    edges = np.roll(hull, -1, axis=0) - hull
    inside = np.all(
        edges[None, :, 0] * (grid[:, None, 1] - hull[None, :, 1])
        - edges[None, :, 1] * (grid[:, None, 0] - hull[None, :, 0])
        >= -1e-9,
        axis=1,
    )
    return int(inside.sum()) == len(sec)
