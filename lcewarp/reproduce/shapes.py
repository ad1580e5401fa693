"""Jointed shapes, Fig. 5 and Supp. Figs. 31-35, and bulk heating (Supp. Figs. 10b and 34).

A shape is measured at its arm ends and its joint (the mean displacement of the surface nodes
near each, :func:`lcewarp.reproduce.runs.arm_trajectories`): the opening of a V (the distance
between its two arm ends), the length and the turn of each bar of an X (arm ends 0-2 and 1-3),
and the bending of an arm (its end's motion relative to the joint across the arm's axis, against
its motion along it). Arm ends at the anchor are held and left out.
"""

from __future__ import annotations

import math

import numpy as np

from lcewarp.reproduce import figures
from lcewarp.reproduce.measures import SIGNIFICANT, magnitude, one_run, peak, sign, signed_at_peak, significant, unit
from lcewarp.reproduce.panel import Check, MeasureError, Panel

SHAPE_SCENES = {
    "fig5-v-x.toml": "V, director x",
    "fig5-v-y.toml": "V, director y",
    "fig5-x-centre.toml": "X held at the centre",
    "fig5-x-arm-end.toml": "X held at an arm end",
    "fig5-t.toml": "T",
    "fig5-l.toml": "L",
    "fig5-palm.toml": "palm tree",
}


def _arms(run) -> dict:
    if run.arms is None:
        raise MeasureError(f"run {run.name} is not a jointed shape")
    return run.arms


def _positions(arms) -> np.ndarray:
    """(T, A, 3) um: arm-end positions (rest (x, y, 0) plus displacement)."""
    rest = np.concatenate([np.asarray(arms["rest_ends"]), np.zeros((len(arms["rest_ends"]), 1))], axis=1)
    return rest[None] + np.asarray(arms["ends"])


def end_scale(arms) -> float:
    """The largest arm-end displacement (um) of the run."""
    ends = np.asarray(arms["ends"])
    return float(np.nanmax(magnitude(ends))) if ends.size else 0.0


def opening_change(arms) -> float:
    """Change (um) of the distance between arm ends 0 and 1 in the xy plane, with its sign, at
    its largest (positive: the V opens)."""
    pos = _positions(arms)[..., :2]
    rest = np.linalg.norm(np.asarray(arms["rest_ends"][0]) - np.asarray(arms["rest_ends"][1]))
    return signed_at_peak(np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1) - rest)


def bar_changes(arms) -> dict:
    """Of an X's two bars (arm ends 0-2 and 1-3): the relative length change (with its sign, at
    its largest) of the bar nearest the director ("along") and of the other ("across"), the turn
    (deg, counter-clockwise seen from +z, at its largest) of the bar along the director, and the
    arc (um) that turn sweeps at the bar's end."""
    if len(arms["rest_ends"]) != 4:
        raise MeasureError(f"an X has 4 arm ends, this shape has {len(arms['rest_ends'])}")
    pos, rest = _positions(arms)[..., :2], np.asarray(arms["rest_ends"])
    director = unit(np.asarray(arms["director"])[:2])
    bars = []
    for a, b in ((0, 2), (1, 3)):
        axis0 = rest[a] - rest[b]
        axis = pos[:, a] - pos[:, b]
        length0 = float(np.linalg.norm(axis0))
        turn = np.degrees(np.arctan2(axis[:, 1], axis[:, 0]) - math.atan2(axis0[1], axis0[0]))
        turn = (turn + 180.0) % 360.0 - 180.0
        bars.append(
            {
                "change": signed_at_peak(np.linalg.norm(axis, axis=1) / length0 - 1.0),
                "turn": signed_at_peak(turn),
                "length": length0,
                "alignment": abs(float(unit(axis0) @ director)),
            }
        )
    along, across = sorted(bars, key=lambda bar: -bar["alignment"])
    return {
        "along": along["change"],
        "across": across["change"],
        "turn": along["turn"],
        "arc": math.radians(abs(along["turn"])) * along["length"] / 2.0,
    }


def arm_bending(arms) -> tuple[int, int]:
    """(free arms whose end moves farther across the arm's axis than along it, relative to the
    joint, free arms)."""
    rest_joint = np.asarray(arms["rest_joint"])
    bending, free = 0, 0
    for a, end in enumerate(np.asarray(arms["rest_ends"])):
        if bool(np.asarray(arms["anchored"])[a]):
            continue
        free += 1
        axis = np.append(unit(end - rest_joint), 0.0)
        r = np.asarray(arms["ends"])[:, a] - np.asarray(arms["joint"])
        axial = r @ axis
        across = magnitude(r - axial[:, None] * axis)
        bending += int(np.nanmax(across) > np.nanmax(np.abs(axial)))
    return bending, free


# -- Fig. 5 ---------------------------------------------------------------------------------


def measure_shapes(runs) -> dict:
    out = {}
    for scene, label in SHAPE_SCENES.items():
        arms = _arms(one_run(runs, scene))
        out[f"{label}: largest arm-end displacement (um)"] = end_scale(arms)
        if label.startswith("V"):
            out[f"{label}: opening change (um)"] = opening_change(arms)
        elif label.startswith("X"):
            bars = bar_changes(arms)
            out[f"{label}: bar along the director, length change"] = bars["along"]
            out[f"{label}: bar across the director, length change"] = bars["across"]
            out[f"{label}: turn of the bar along the director (deg)"] = bars["turn"]
            out[f"{label}: arc of that turn (um)"] = bars["arc"]
        else:
            bending, free = arm_bending(arms)
            out[f"{label}: arms bending more than stretching"] = bending
            out[f"{label}: free arms"] = free
    return out


def shrink_check(m: dict, label: str, core: bool = True) -> Check:
    along = m[f"{label}: bar along the director, length change"]
    across = m[f"{label}: bar across the director, length change"]
    return Check(
        f"{label}: shrinks along the director (more than across it)",
        along < 0 and along < across,
        f"length change {along:+.3g} along, {across:+.3g} across",
        core=core,
    )


def checks_shapes(m: dict) -> list[Check]:
    vx, vy = (f"V, director {d}" for d in ("x", "y"))
    ox, oy = m[f"{vx}: opening change (um)"], m[f"{vy}: opening change (um)"]
    sx, sy = (m[f"{v}: largest arm-end displacement (um)"] for v in (vx, vy))
    xs = ("X held at the centre", "X held at an arm end")
    turning = [
        x for x in xs if significant(m[f"{x}: arc of that turn (um)"], m[f"{x}: largest arm-end displacement (um)"])
    ]
    checks = [
        Check(
            "the two V's move oppositely (one opens, the other closes: the director decides)",
            sign(ox, sx) * sign(oy, sy) < 0,
            f"opening change {ox:+.3g} um (director x), {oy:+.3g} um (director y)",
        ),
        *(shrink_check(m, x) for x in xs),
        Check(
            f"an X rotates (the turn's arc >= {SIGNIFICANT:g} of its largest arm-end displacement)",
            bool(turning),
            ", ".join(f"{x}: {m[f'{x}: turn of the bar along the director (deg)']:+.3g} deg" for x in xs),
        ),
    ]
    for label, what in (("T", "T bends its arms"), ("L", "L bends its arms"), ("palm tree", "palm fronds sway")):
        bending, free = m[f"{label}: arms bending more than stretching"], m[f"{label}: free arms"]
        checks.append(
            Check(
                f"{what} (every free arm's end moves more across than along it)",
                free > 0 and bending == free,
                f"{bending} of {free}",
            )
        )
    return checks


# -- heating --------------------------------------------------------------------------------

IN_PLANE, OUT_PLANE = (
    "post: tip in the tilt plane at max |tip| (um)",
    "post: tip out of the tilt plane at max |tip| (um)",
)
POST_TWIST, TWIST_ARC = "post: twist at max |twist| (deg)", "post: arc of that twist at the edge (um)"
X_LABEL = "X"


def measure_heating(runs) -> dict:
    post = one_run(runs, "heating-post.toml")
    phi = math.radians(post.params.get("phi", 90.0))
    tilt, normal = np.array([math.cos(phi), math.sin(phi)]), np.array([math.sin(phi), -math.cos(phi)])
    tip, twist = post.tip[:, 0], post.twist[:, 0]
    k = peak(magnitude(tip))
    turn = signed_at_peak(twist)
    bars = bar_changes(_arms(one_run(runs, "heating-x.toml")))
    return {
        IN_PLANE: float(tip[k, :2] @ tilt),
        OUT_PLANE: float(tip[k, :2] @ normal),
        POST_TWIST: turn,
        TWIST_ARC: math.radians(abs(turn)) * post.params.get("size", 30.0) / 2.0,
        "post: max |tip| (um)": float(magnitude(tip[k])),
        f"{X_LABEL}: bar along the director, length change": bars["along"],
        f"{X_LABEL}: bar across the director, length change": bars["across"],
    }


def checks_heating(m: dict) -> list[Check]:
    inside, outside, size = m[IN_PLANE], m[OUT_PLANE], m["post: max |tip| (um)"]
    return [
        Check(
            f"the oblique post tilts within its tilt plane (out of it below {SIGNIFICANT:g} of in it)",
            significant(inside, size) and abs(outside) < SIGNIFICANT * abs(inside),
            f"in {inside:+.3g} um, out {outside:+.3g} um",
        ),
        Check(
            f"it simply tilts, without twisting (the twist's arc below {SIGNIFICANT:g} of |tip|)",
            m[TWIST_ARC] < SIGNIFICANT * size,
            f"twist {m[POST_TWIST]:+.3g} deg, arc {m[TWIST_ARC]:.3g} um",
            core=False,
        ),
        shrink_check(m, X_LABEL),
    ]


def _label(run) -> str:
    return SHAPE_SCENES.get(run.scene, run.scene.removesuffix(".toml"))


PANELS = [
    Panel(
        "fig5",
        "Fig. 5, Supp. Figs. 31-35",
        tuple(SHAPE_SCENES),
        "V shapes open or close depending on the director; X shapes shrink along the director and rotate; T and L "
        "bend their arms; palm fronds sway.",
        measure_shapes,
        checks_shapes,
        lambda runs, path: figures.shapes_figure(runs, path, _label, "Fig. 5: jointed shapes"),
    ),
    Panel(
        "heating",
        "Supp. Figs. 10b and 34",
        ("heating-post.toml", "heating-x.toml"),
        "Heating above T_NI without light: oblique posts simply tilt (shear); X shapes shrink along the director.",
        measure_heating,
        checks_heating,
        lambda runs, path: figures.shapes_figure(runs, path, _label, "Bulk heating (60 -> 110 C, no light)"),
    ),
]
