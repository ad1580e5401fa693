"""Arrays, Fig. 4 and Supp. Figs. 29-30: pairs, strings, square lattices, a radial array and
defects, each post shadowing the next.

"Out of plane" for a string (or a pair) is across its axis in the horizontal plane (the axis
turned by +90 deg about +z); a post's deflection is read, with its sign, at the frame where it
is largest. The first post is the one the light reaches first.
"""

from __future__ import annotations

import math

import numpy as np

from lcewarp.reproduce import figures
from lcewarp.reproduce.measures import (
    SIGNIFICANT,
    alternations,
    falls,
    lines_along,
    magnitude,
    majority_fraction,
    one_run,
    order_along,
    pattern_text,
    sign,
    significant,
    string_axes,
    toward_light,
)
from lcewarp.reproduce.panel import Check, MeasureError, Panel

POST, ACROSS_END, ACROSS_MAX = "post (0: lit first)", "out of plane at the end (um)", "out of plane at its largest (um)"
FIRST_TOWARD, SCALE = "first post towards the light (um)", "largest |tip| (um)"
PATTERN, ALTERNATIONS, POSSIBLE = "sign pattern of the shadowed posts", "sign alternations", "possible alternations"
DEFLECTED = "shadowed posts deflected out of plane"


def _signed_peaks(values: np.ndarray) -> np.ndarray:
    """(T, P) -> (P,) each column's value of largest magnitude, with its sign."""
    values = np.where(np.isfinite(values), values, 0.0)
    return values[np.argmax(np.abs(values), axis=0), np.arange(values.shape[1])]


def string_profile(run) -> dict:
    """Of a string (or pair) of posts, in the order the light reaches them: out-of-plane
    deflection (um) at the end and at its largest, towards-the-light deflection (um) at its
    largest |tip|, the largest |tip| (um) of the string, and the signs of the shadowed posts."""
    along, across = string_axes(run.params)
    order = order_along(run.rest_centers, along)
    tip = run.tip[:, order]
    size = magnitude(tip)
    scale = float(np.nanmax(size)) if size.size else 0.0
    out_of_plane = tip[:, :, :2] @ across
    toward = tip[:, :, :2] @ toward_light(run.params)
    at_max = np.nanargmax(np.where(np.isfinite(size), size, -np.inf), axis=0)
    peaks = _signed_peaks(out_of_plane)
    return {
        "order": order,
        "end": out_of_plane[-1],
        "peak": peaks,
        "toward": toward[at_max, np.arange(len(order))],
        "size": np.nanmax(size, axis=0),
        "scale": scale,
        "signs": [sign(v, scale) for v in peaks[1:]],
    }


# -- Fig. 4b: the undulating string -----------------------------------------------------------


def measure_string(runs) -> dict:
    prof = string_profile(one_run(runs))
    signs = prof["signs"]
    return {
        POST: list(range(len(prof["order"]))),
        ACROSS_END: [float(v) for v in prof["end"]],
        ACROSS_MAX: [float(v) for v in prof["peak"]],
        FIRST_TOWARD: float(prof["toward"][0]),
        SCALE: prof["scale"],
        PATTERN: pattern_text(signs),
        ALTERNATIONS: alternations(signs),
        POSSIBLE: max(len(signs) - 1, 0),
        DEFLECTED: sum(1 for s in signs if s != 0),
    }


def checks_string(m: dict) -> list[Check]:
    alt, possible, shadowed = m[ALTERNATIONS], m[POSSIBLE], len(m[PATTERN])
    return [
        Check(
            "the shadowed posts alternate sides (at least half of the neighbours on opposite sides)",
            possible > 0 and alt >= possible / 2,
            f"{m[PATTERN]}: {alt} of {possible}",
        ),
        Check(
            "each next shadowed post on the opposite side (an undulating line)",
            possible > 0 and alt == possible,
            f"{alt} of {possible}",
            core=False,
        ),
        Check(
            "the first post bends towards the light",
            sign(m[FIRST_TOWARD], m[SCALE]) > 0,
            f"{m[FIRST_TOWARD]:+.3g} um",
            core=False,
        ),
        Check(
            f"every shadowed post deflects out of plane (>= {SIGNIFICANT:g} of the largest |tip|)",
            m[DEFLECTED] == shadowed,
            f"{m[DEFLECTED]} of {shadowed}",
            core=False,
        ),
    ]


# -- Fig. 4a: pairs -------------------------------------------------------------------------

SPACING, REAR = "spacing (um)", "rear post out of plane at its largest (um)"
SHARE, RATIO, SIDE = (
    "rear post out-of-plane share at its largest |tip|",
    "rear / front max |tip|",
    "rear side x sign(delta)",
)


def measure_pairs(runs) -> dict:
    rows = {SPACING: [], REAR: [], SHARE: [], RATIO: [], SIDE: [], SCALE: []}
    for run in sorted(runs, key=lambda r: r.params["spacing"]):
        prof = string_profile(run)
        if len(prof["order"]) < 2:
            raise MeasureError(f"run {run.name} has {len(prof['order'])} post(s), not a pair")
        rear = prof["order"][1]
        tip = run.tip[:, rear]
        size = magnitude(tip)
        k = int(np.nanargmax(size))
        _, across = string_axes(run.params)
        rows[SPACING].append(run.params["spacing"])
        rows[REAR].append(float(prof["peak"][1]))
        rows[SHARE].append(float(abs(tip[k, :2] @ across) / size[k]) if size[k] > 0 else 0.0)
        rows[RATIO].append(float(prof["size"][1] / prof["size"][0]) if prof["size"][0] > 0 else math.nan)
        rows[SIDE].append(sign(prof["peak"][1], prof["scale"]) * int(np.sign(run.params.get("delta", 0.0))))
        rows[SCALE].append(prof["scale"])
    return rows


def checks_pairs(m: dict) -> list[Check]:
    near, far = 0, len(m[SPACING]) - 1
    share, share_text = falls(m[SPACING], m[SHARE])
    close = [s for s, w in zip(m[SIDE], m[SPACING]) if w < m[SPACING][far]]
    return [
        Check(
            f"at {m[SPACING][near]:g} um the shadowed post bends out of the pair's plane",
            significant(m[REAR][near], m[SCALE][near]),
            f"{m[REAR][near]:+.3g} um",
        ),
        Check("the out-of-plane share fades with the spacing", share, share_text, core=False),
        Check(
            f"at {m[SPACING][far]:g} um the rear post responds most like a lone post (rear/front nearest 1)",
            abs(1.0 - m[RATIO][far]) < abs(1.0 - m[RATIO][near]),
            f"rear/front {m[RATIO][near]:.3g} at {m[SPACING][near]:g} um, {m[RATIO][far]:.3g} at the largest",
            core=False,
        ),
        Check(
            "the closer pairs escape to one side (the side the small angle sets)",
            bool(close) and all(s != 0 for s in close) and len(set(close)) == 1,
            f"sides x sign(delta): {close}",
            core=False,
        ),
    ]


# -- Supp. Fig. 29: the angle of the lamp pair ----------------------------------------------

DELTA, MAJORITY = "delta (deg)", "shadowed posts on the commoner side (fraction)"


def measure_delta(runs) -> dict:
    rows = {DELTA: [], PATTERN: [], ALTERNATIONS: [], POSSIBLE: [], MAJORITY: []}
    for run in sorted(runs, key=lambda r: abs(r.params["delta"])):
        prof = string_profile(run)
        rows[DELTA].append(abs(run.params["delta"]))
        rows[PATTERN].append(pattern_text(prof["signs"]))
        rows[ALTERNATIONS].append(alternations(prof["signs"]))
        rows[POSSIBLE].append(max(len(prof["signs"]) - 1, 0))
        rows[MAJORITY].append(majority_fraction(prof["signs"]))
    return rows


def checks_delta(m: dict) -> list[Check]:
    last = len(m[DELTA]) - 1
    shadowed = m[POSSIBLE][last] + 1
    uniform = m[MAJORITY][last] >= (shadowed - 1) / shadowed if shadowed > 1 else False
    between = [k for k in range(1, last)]
    waves = [k for k in between if m[POSSIBLE][k] > 0 and m[ALTERNATIONS][k] >= m[POSSIBLE][k] / 2]
    return [
        Check(
            f"at the largest delta ({m[DELTA][last]:g} deg) near-uniform: all shadowed posts but one to one side",
            uniform,
            f"{m[PATTERN][last]}",
        ),
        Check(
            "between the extremes the string undulates (at least half of the neighbours on opposite sides)",
            bool(waves),
            "at " + (", ".join(f"{m[DELTA][k]:g}" for k in waves) + " deg" if waves else "no delta"),
        ),
    ]


# -- Supp. Fig. 30: oblique strings ---------------------------------------------------------

DIFF, TWIST_DIFF = "rear posts' difference from the first (max |tip| units)", "rear posts' twist difference (max units)"


def measure_oblique(runs) -> dict:
    rows = {SPACING: [], DIFF: [], TWIST_DIFF: []}
    for run in sorted(runs, key=lambda r: r.params["spacing"]):
        order = order_along(run.rest_centers, string_axes(run.params)[0])
        if len(order) < 2:
            raise MeasureError(f"run {run.name} has one post")
        tip, twist = run.tip[:, order], run.twist[:, order]
        first, turn = np.nanmax(magnitude(tip[:, 0])), np.nanmax(np.abs(twist[:, 0]))
        diff = [np.nanmax(magnitude(tip[:, k] - tip[:, 0])) for k in range(1, len(order))]
        twist_diff = [np.nanmax(np.abs(twist[:, k] - twist[:, 0])) for k in range(1, len(order))]
        rows[SPACING].append(run.params["spacing"])
        rows[DIFF].append(float(np.mean(diff) / first) if first > 0 else math.nan)
        rows[TWIST_DIFF].append(float(np.mean(twist_diff) / turn) if turn > 0 else math.nan)
    return rows


def checks_oblique(m: dict) -> list[Check]:
    fades, fades_text = falls(m[SPACING], m[DIFF])
    twist, twist_text = falls(m[SPACING], m[TWIST_DIFF])
    return [
        Check(
            f"at {m[SPACING][0]:g} um the shadowed posts respond differently from the first",
            m[DIFF][0] >= SIGNIFICANT,
            f"{m[DIFF][0]:.3g} max |tip|",
        ),
        Check("the difference fades with the spacing", fades, fades_text),
        Check("so does the difference of twist", twist, twist_text, core=False),
    ]


# -- Fig. 4c: square lattices ---------------------------------------------------------------

LATTICE, ROWS_ALT, SEEKING = (
    "lattice",
    "row alternation (fraction of neighbours on opposite sides)",
    "posts seeking light",
)


def lattice_response(run) -> dict:
    """Rows along the light: the mean alternation fraction of their shadowed posts (rows of 3
    posts or more), and the fraction of posts bending towards the light at their largest |tip|."""
    d = -toward_light(run.params)
    across = np.array([-d[1], d[0]])
    tip = run.tip[:, :, :2]
    size = magnitude(run.tip)
    scale = float(np.nanmax(size))
    fractions = []
    for line in lines_along(run.rest_centers, d):
        if len(line) >= 3:
            signs = [sign(v, scale) for v in _signed_peaks(tip[:, line[1:]] @ across)]
            fractions.append(alternations(signs) / (len(signs) - 1))
    k = np.nanargmax(np.where(np.isfinite(size), size, -np.inf), axis=0)
    toward = np.einsum("pc,c->p", tip[k, np.arange(tip.shape[1])], -d)
    seeking = np.mean([sign(v, scale) > 0 for v in toward])
    return {"rows": float(np.mean(fractions)) if fractions else math.nan, "seeking": float(seeking)}


def measure_lattices(runs) -> dict:
    near = lattice_response(one_run(runs, "fig4c-square-nearest.toml"))
    diagonal = lattice_response(one_run(runs, "fig4c-square-diagonal.toml"))
    return {
        LATTICE: ["nearest neighbour", "diagonal"],
        ROWS_ALT: [near["rows"], diagonal["rows"]],
        SEEKING: [near["seeking"], diagonal["seeking"]],
    }


def checks_lattices(m: dict) -> list[Check]:
    (near, diagonal), (_, seeking) = m[ROWS_ALT], m[SEEKING]
    return [
        Check("along the nearest neighbour: coupled undulation down each row (>= half)", near >= 0.5, f"{near:.2f}"),
        Check("along the diagonal: every post seeks the light", seeking == 1.0, f"{seeking:.2f} of the posts"),
        Check(
            "the diagonal rows alternate less than the nearest-neighbour rows",
            diagonal < near,
            f"{diagonal:.2f} vs {near:.2f}",
            core=False,
        ),
    ]


# -- Fig. 4d: the radial array --------------------------------------------------------------

LIT, LIT_SEEK, LIT_SIZE = "posts lit directly", "of them bending towards the light", "mean max |tip|, lit directly (um)"
SHADED_SIZE, SHADED_RESPOND = "mean max |tip|, shadowed (um)", "shadowed posts responding (fraction)"


def unshadowed(centers: np.ndarray, toward: np.ndarray, width: float) -> np.ndarray:
    """(P,) whether no other post stands between a post and the light within a corridor of the
    post's width (um) along the light."""
    rel = centers[None, :, :] - centers[:, None, :]  # [i, j]: from post i to post j
    ahead = rel @ toward
    side = np.abs(rel @ np.array([-toward[1], toward[0]]))
    blocks = (ahead > 1e-9) & (side < width)
    return ~blocks.any(axis=1)


def measure_radial(runs) -> dict:
    run = one_run(runs)
    toward = toward_light(run.params)
    lit = unshadowed(run.rest_centers, toward, run.params.get("size", 30.0))
    size = magnitude(run.tip)
    k = np.nanargmax(np.where(np.isfinite(size), size, -np.inf), axis=0)
    peak_tip = run.tip[k, np.arange(size.shape[1]), :2]
    biggest = np.nanmax(size, axis=0)
    scale = float(np.nanmax(biggest))
    seeking = [sign(v, scale) > 0 for v in peak_tip[lit] @ toward]
    lit_size = float(np.mean(biggest[lit]))
    shaded = biggest[~lit]
    return {
        "posts": int(len(lit)),
        LIT: int(lit.sum()),
        LIT_SEEK: int(sum(seeking)),
        LIT_SIZE: lit_size,
        SHADED_SIZE: float(np.mean(shaded)) if len(shaded) else math.nan,
        SHADED_RESPOND: float(np.mean([significant(v, lit_size) for v in shaded])) if len(shaded) else math.nan,
    }


def checks_radial(m: dict) -> list[Check]:
    return [
        Check(
            "the posts lit directly bend towards the light",
            m[LIT] > 0 and m[LIT_SEEK] == m[LIT],
            f"{m[LIT_SEEK]} of {m[LIT]}",
        ),
        Check(
            "the shadowed posts respond less than those lit directly",
            m[SHADED_SIZE] < m[LIT_SIZE],
            f"{m[SHADED_SIZE]:.3g} vs {m[LIT_SIZE]:.3g} um",
            core=False,
        ),
        Check(
            "the shadowed posts respond to the light reaching them past their neighbours (at least half)",
            m[SHADED_RESPOND] >= 0.5,
            f"{m[SHADED_RESPOND]:.2f}",
            core=False,
        ),
    ]


# -- Fig. 4e: defects -----------------------------------------------------------------------

N_FIRST, N_BEHIND, N_SHADOWED = "first posts", "posts behind a missing one", "shadowed posts"
TO_FIRST, TO_SHADOWED = "behind-missing to first (um)", "behind-missing to shadowed (um)"
FIRST_SHADOWED = "first to shadowed (um)"


def defect_classes(centers: np.ndarray, direction) -> np.ndarray:
    """(P,) 0: a first post (at the front of the array), 1: behind a missing post (the first of
    its row behind the front, or after a gap), 2: shadowed by the post before it."""
    along = centers @ np.asarray(direction, dtype=np.float64)
    lines = lines_along(centers, direction)
    gaps = np.concatenate([np.diff(along[line]) for line in lines if len(line) > 1] or [np.array([np.inf])])
    step = float(np.min(gaps))
    front = float(along.min())
    kind = np.full(len(centers), 2)
    for line in lines:
        kind[line[0]] = 0 if along[line[0]] - front < 0.5 * step else 1
        for a, b in zip(line, line[1:]):
            if along[b] - along[a] > 1.5 * step:
                kind[b] = 1
    return kind


def measure_defects(runs) -> dict:
    run = one_run(runs)
    kind = defect_classes(run.rest_centers, -toward_light(run.params))
    size = magnitude(run.tip)
    k = np.nanargmax(np.where(np.isfinite(size), size, -np.inf), axis=0)
    peak_tip = run.tip[k, np.arange(size.shape[1]), :2]
    mean = {c: peak_tip[kind == c].mean(axis=0) if (kind == c).any() else np.full(2, np.nan) for c in (0, 1, 2)}
    return {
        N_FIRST: int((kind == 0).sum()),
        N_BEHIND: int((kind == 1).sum()),
        N_SHADOWED: int((kind == 2).sum()),
        TO_FIRST: float(np.linalg.norm(mean[1] - mean[0])),
        TO_SHADOWED: float(np.linalg.norm(mean[1] - mean[2])),
        FIRST_SHADOWED: float(np.linalg.norm(mean[0] - mean[2])),
        SCALE: float(np.nanmax(size)),
    }


def checks_defects(m: dict) -> list[Check]:
    return [
        Check(
            "a post behind a missing one responds like a first post (its mean tip nearer the first posts')",
            m[N_BEHIND] > 0 and m[TO_FIRST] < m[TO_SHADOWED],
            f"{m[N_BEHIND]} post(s): {m[TO_FIRST]:.3g} um from the first, {m[TO_SHADOWED]:.3g} um from the shadowed",
        ),
        Check(
            "the shadows shape the pattern: first and shadowed posts respond differently",
            significant(m[FIRST_SHADOWED], m[SCALE]),
            f"{m[FIRST_SHADOWED]:.3g} um apart",
            core=False,
        ),
    ]


# -- the panels -----------------------------------------------------------------------------


def _string_plot(label, title, pick=None):
    def plot(runs, path):
        shown = pick(runs) if pick is not None else None
        return figures.string_figure(runs, path, label, title, shown)

    return plot


def _array_plot(label, title):
    return lambda runs, path: figures.arrays_figure(runs, path, label, title)


def _largest_delta(runs):
    done = [r for r in runs if r.result is not None]
    return max(done, key=lambda r: abs(r.params["delta"])) if done else None


def _lattice_label(run):
    return "nearest neighbour" if "nearest" in run.scene else "diagonal" if "diagonal" in run.scene else run.name


PANELS = [
    Panel(
        "fig4a",
        "Fig. 4a",
        ("fig4a-pairs.toml",),
        "The rear post is shadowed: at small spacing the shadowed post bends out of the pair's plane (sideways, to "
        "the side the small angle delta opens); at 130 um it responds almost like a lone post.",
        measure_pairs,
        checks_pairs,
        _string_plot(lambda r: f"{r.params['spacing']:g} um", "Fig. 4a: pairs (delta 3 deg)"),
    ),
    Panel(
        "fig4b",
        "Fig. 4b",
        ("fig4b-string.toml",),
        "The first post bends towards the light; the shadowed posts deflect out of the string's plane, each next one "
        "to the opposite side: an undulating line.",
        measure_string,
        checks_string,
        _string_plot(lambda r: "delta 0", "Fig. 4b: a string of z posts at 78 um"),
    ),
    Panel(
        "fig4b-seeded",
        "Fig. 4b, seeded",
        ("fig4b-string-seeded.toml",),
        "The string of Fig. 4b with its first shadowed post 2 um off the axis: the paper's undulating line, each "
        "shadowed post deflected out of the string's plane to the side opposite the one before it.",
        measure_string,
        checks_string,
        _string_plot(lambda r: "post 1 seeded 2 um off the axis", "Fig. 4b: the string with a seed"),
    ),
    Panel(
        "supp29",
        "Supp. Fig. 29",
        ("supp29-delta.toml",),
        "Near-uniform out-of-plane bending (all posts to one side) at the extreme angles; undulating waves between "
        "them.",
        measure_delta,
        checks_delta,
        _string_plot(
            lambda r: f"delta {r.params['delta']:g} deg", "Supp. Fig. 29: the lamp pair's angle", _largest_delta
        ),
    ),
    Panel(
        "fig4c",
        "Fig. 4c",
        ("fig4c-square-nearest.toml", "fig4c-square-diagonal.toml"),
        "Along the nearest neighbour: coupled undulation down each row; along the diagonal: decoupled, uniform "
        "light-seeking of every post.",
        measure_lattices,
        checks_lattices,
        _array_plot(_lattice_label, "Fig. 4c: 6 x 6 posts at 75 um"),
    ),
    Panel(
        "fig4d",
        "Fig. 4d",
        ("fig4d-radial.toml",),
        "A pattern set by the shadows: posts on the lit side bend towards the light, shadowed ones respond to the "
        "light reaching them past their neighbours.",
        measure_radial,
        checks_radial,
        _array_plot(lambda r: "radial array", "Fig. 4d: a radial array"),
    ),
    Panel(
        "fig4e",
        "Fig. 4e",
        ("fig4e-defects.toml",),
        "A post behind a missing one is lit directly and bends like a first post: defects change the pattern locally.",
        measure_defects,
        checks_defects,
        _array_plot(lambda r: "missing posts", "Fig. 4e: defects"),
    ),
    Panel(
        "supp30",
        "Supp. Fig. 30",
        ("supp30-oblique-strings.toml",),
        "Closely spaced oblique posts interact: shadowing changes the twist and bend of the rear posts; the effect "
        "fades with spacing.",
        measure_oblique,
        checks_oblique,
        _string_plot(lambda r: f"{r.params['spacing']:g} um", "Supp. Fig. 30: strings of oblique posts"),
    ),
]
