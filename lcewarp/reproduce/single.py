"""Single posts, Fig. 2 and Fig. 3: facets, the dance, its mirror image, intensity, tilt, edge,
temperature and the refractory period.

Square posts tilted into the yz plane: the tilt plane is yz, so x is out of the tilt plane
("out-of-plane") and y within it. Tip components are read at the frame of largest |tip|.
"""

from __future__ import annotations

import math

import numpy as np

from lcewarp.reproduce import figures
from lcewarp.reproduce.measures import (
    SIGNIFICANT,
    by_param,
    falls,
    frame_at,
    half_return_time,
    loop_area,
    magnitude,
    on_intervals,
    peak,
    rises,
    runs_of,
    sign,
    toward_light,
    window,
)
from lcewarp.reproduce.panel import Check, MeasureError, Panel

SIDES = ("+x", "-x", "+y", "-y")
FROM = "light from"
X, Y = "tip x at max |tip| (um)", "tip y at max |tip| (um)"
SIZE, TWIST = "max |tip| (um)", "twist at max |twist| (deg)"
LOOP = "loop area / max |tip|^2"


def post_summary(run) -> dict:
    """Of structure 0: tip x, y (um) at the frame of largest |tip|, that |tip|, its time (s), the
    twist of largest magnitude (deg) and its time, and the xy loop's area over |tip|^2."""
    tip, twist, time = run.tip[:, 0], run.twist[:, 0], run.time
    size = magnitude(tip)
    k, j = peak(size), peak(np.abs(twist))
    scale = size[k] ** 2
    return {
        "x": float(tip[k, 0]),
        "y": float(tip[k, 1]),
        "size": float(size[k]),
        "t_tip": float(time[k]),
        "twist": float(twist[j]),
        "t_twist": float(time[j]),
        "loop": float(loop_area(tip[:, :2]) / scale) if scale > 0 else 0.0,
    }


def _columns(rows: list[dict], names: dict) -> dict:
    """{measure name: [row[key] for each row]} for names {key: measure name}."""
    return {name: [row[key] for row in rows] for key, name in names.items()}


def _side_label(run) -> str:
    return f"light from {run.params.get('light_from')}"


# -- Fig. 2: the four facets ------------------------------------------------------------------


def measure_facets(runs) -> dict:
    by = by_param(runs, "light_from", need=SIDES)
    rows = [post_summary(by[s]) for s in SIDES]
    return {FROM: list(SIDES), **_columns(rows, {"x": X, "y": Y, "size": SIZE, "twist": TWIST})}


def checks_facets(m: dict) -> list[Check]:
    i = {s: m[FROM].index(s) for s in SIDES}
    x, y, tw = m[X], m[Y], m[TWIST]
    scale, turn = max(m[SIZE]), max(abs(t) for t in tw)
    px, mx, py, my = (i[s] for s in SIDES)
    return [
        Check("+x: bends towards the light (tip x > 0)", sign(x[px], scale) > 0, f"tip x {x[px]:+.3g} um"),
        Check("-x: bends towards the light (tip x < 0)", sign(x[mx], scale) < 0, f"tip x {x[mx]:+.3g} um"),
        Check(
            "+x and -x twist in opposite senses (a mirror pair)",
            sign(tw[px], turn) * sign(tw[mx], turn) < 0,
            f"twist {tw[px]:+.3g} / {tw[mx]:+.3g} deg",
        ),
        Check(
            "+y and -y bend within the tilt plane (|tip y| > |tip x|)",
            abs(y[py]) > abs(x[py]) and abs(y[my]) > abs(x[my]),
            f"+y: ({x[py]:+.3g}, {y[py]:+.3g}) um, -y: ({x[my]:+.3g}, {y[my]:+.3g}) um",
            core=False,
        ),
        Check(
            "of +y and -y one bends towards the light, the other away (tip y of one sign)",
            sign(y[py], scale) * sign(y[my], scale) > 0,
            f"tip y {y[py]:+.3g} / {y[my]:+.3g} um",
            core=False,
        ),
    ]


# -- Fig. 3a-b: the dance -------------------------------------------------------------------

LIT_TIP, T_TIP = "max |tip| while lit (um)", "time of max |tip| (s)"
LIT_TWIST, T_TWIST = "max |twist| while lit (deg)", "time of max |twist| (s)"
PUSH, PUSH_OFF = "largest push towards the light (um)", "push towards the light at light-off (um)"
SHARE_PUSH, SHARE_OFF = "tilt-plane share |y|/|xy| at the largest push", "tilt-plane share |y|/|xy| at light-off"
AT_OFF, AT_END, T_OFF = "|tip| at light-off (um)", "|tip| at the end (um)", "light off at (s)"


def measure_dance(runs) -> dict:
    if len(runs) != 1:
        raise MeasureError(f"expected one run, have {len(runs)}")
    run = runs[0]
    time, tip, twist = run.time, run.tip[:, 0], run.twist[:, 0]
    on = on_intervals(run.params, time)
    if not on:
        raise MeasureError("the run has no light on")
    t_on, t_off = on[0]
    lit = window(time, t_on, t_off)
    size = magnitude(tip)
    push = tip[:, :2] @ toward_light(run.params)
    k, j, p = (int(np.flatnonzero(lit)[peak(v[lit])]) for v in (size, np.abs(twist), push))
    off = frame_at(time, t_off)

    def share(i):
        h = np.linalg.norm(tip[i, :2])
        return float(abs(tip[i, 1]) / h) if h > 0 else 0.0

    return {
        LIT_TIP: float(size[k]),
        T_TIP: float(time[k]),
        LIT_TWIST: float(abs(twist[j])),
        T_TWIST: float(time[j]),
        "loop area in the xy plane (um^2)": loop_area(tip[:, :2]),
        LOOP: float(loop_area(tip[:, :2]) / size[k] ** 2) if size[k] > 0 else 0.0,
        PUSH: float(push[p]),
        PUSH_OFF: float(push[off]),
        SHARE_PUSH: share(p),
        SHARE_OFF: share(off),
        T_OFF: float(time[off]),
        AT_OFF: float(size[off]),
        AT_END: float(size[-1]),
        "end of the run (s)": float(time[-1]),
    }


def checks_dance(m: dict) -> list[Check]:
    scale = m[LIT_TIP]
    dark = m["end of the run (s)"] > m[T_OFF]
    return [
        Check(
            "twist first: |twist| peaks before |tip|",
            m[T_TWIST] < m[T_TIP],
            f"twist at {m[T_TWIST]:g} s, tip at {m[T_TIP]:g} s",
        ),
        Check(
            f"non-reciprocal: the xy loop encloses at least {SIGNIFICANT:g} max|tip|^2",
            m[LOOP] >= SIGNIFICANT,
            f"{m[LOOP]:.3g} max|tip|^2",
        ),
        Check(
            "backwards bending: the push towards the light recedes, the tilt plane takes over, before light-off",
            m[PUSH] - m[PUSH_OFF] >= SIGNIFICANT * scale and m[SHARE_OFF] > m[SHARE_PUSH],
            f"push {m[PUSH]:.3g} -> {m[PUSH_OFF]:.3g} um, tilt-plane share {m[SHARE_PUSH]:.2f} -> {m[SHARE_OFF]:.2f}",
            core=False,
        ),
        Check(
            "a return in the dark (|tip| at the end below |tip| at light-off)",
            dark and m[AT_END] < m[AT_OFF],
            f"{m[AT_OFF]:.3g} -> {m[AT_END]:.3g} um" if dark else "the run has no dark phase",
            core=False,
        ),
    ]


# -- Fig. 3c: the mirror image ----------------------------------------------------------------

MIRROR = "mirror mismatch / max |tip|"


def measure_mirror(runs) -> dict:
    by = by_param(runs, "light_from", need=("+x", "-x"))
    plus, minus = by["+x"], by["-x"]
    rows = [post_summary(plus), post_summary(minus)]
    mirrored = np.stack([np.interp(plus.time, minus.time, minus.tip[:, 0, c]) for c in range(3)], axis=1)
    mirrored[:, 0] *= -1.0
    mismatch = np.nanmax(magnitude(plus.tip[:, 0] - mirrored)) / max(rows[0]["size"], 1e-30)
    return {FROM: ["+x", "-x"], **_columns(rows, {"x": X, "y": Y, "size": SIZE, "twist": TWIST}), MIRROR: mismatch}


def checks_mirror(m: dict) -> list[Check]:
    x, y, tw = m[X], m[Y], m[TWIST]
    scale, turn = max(m[SIZE]), max(abs(t) for t in tw)
    sy = (sign(y[0], scale), sign(y[1], scale))
    return [
        Check(
            "tip x mirrored (opposite signs)",
            sign(x[0], scale) * sign(x[1], scale) < 0,
            f"{x[0]:+.3g} / {x[1]:+.3g} um",
        ),
        Check("opposite twist", sign(tw[0], turn) * sign(tw[1], turn) < 0, f"{tw[0]:+.3g} / {tw[1]:+.3g} deg"),
        Check("tip y on the same side", sy[0] == sy[1], f"{y[0]:+.3g} / {y[1]:+.3g} um", core=False),
        Check(
            f"the -x path mirrored onto the +x path within {SIGNIFICANT:g} max |tip|",
            m[MIRROR] <= SIGNIFICANT,
            f"mismatch {m[MIRROR]:.3g} max |tip|",
            core=False,
        ),
    ]


# -- Fig. 3d: intensity -----------------------------------------------------------------------

INTENSITY, MAX_TWIST, RATIO = "intensity (mW/cm^2)", "max |twist| (deg)", "twist / tip (deg/um)"


def measure_intensity(runs) -> dict:
    runs = sorted(runs, key=lambda r: r.params["intensity"])
    rows = [post_summary(r) for r in runs]
    for row in rows:
        row["turn"] = abs(row["twist"])
        row["ratio"] = row["turn"] / row["size"] if row["size"] > 0 else math.nan
    out = {INTENSITY: [r.params["intensity"] for r in runs]}
    return out | _columns(rows, {"size": SIZE, "turn": MAX_TWIST, "ratio": RATIO, "loop": LOOP})


def checks_intensity(m: dict) -> list[Check]:
    grows, grows_text = rises(m[INTENSITY], m[SIZE])
    twisting, twisting_text = falls(m[INTENSITY], m[RATIO])
    loop = m[LOOP]
    return [
        Check("the amplitude grows with intensity", grows, grows_text),
        Check(
            "twisting dominates at low intensity: twist/tip falls with intensity", twisting, twisting_text, core=False
        ),
        Check(
            f"the stroke-like dance at high intensity: an xy loop (>= {SIGNIFICANT:g} max|tip|^2) beyond the lowest's",
            loop[-1] >= SIGNIFICANT and loop[-1] > loop[0],
            f"loop {loop[0]:.3g} -> {loop[-1]:.3g} max|tip|^2",
            core=False,
        ),
    ]


# -- Fig. 3e: either side of the magic angle --------------------------------------------------

THETA, TOWARD = "theta (deg)", "towards the light at max |tip| (um)"


def measure_tilts(runs) -> dict:
    table = {(round(r.params["theta"], 6), r.params["light_from"]): r for r in runs}
    thetas = sorted({t for t, _ in table})
    if len(thetas) < 2:
        raise MeasureError(f"expected two director tilts, have {thetas}")
    keys = [(t, s) for t in (thetas[0], thetas[-1]) for s in SIDES if (t, s) in table]
    rows = []
    for key in keys:
        run = table[key]
        row = post_summary(run)
        row["toward"] = float(np.array([row["x"], row["y"]]) @ toward_light(run.params))
        rows.append(row)
    return {THETA: [k[0] for k in keys], FROM: [k[1] for k in keys]} | _columns(
        rows, {"x": X, "y": Y, "toward": TOWARD, "size": SIZE}
    )


def checks_tilts(m: dict) -> list[Check]:
    scale = max(m[SIZE])
    low, high = min(m[THETA]), max(m[THETA])
    where = {(t, s): k for k, (t, s) in enumerate(zip(m[THETA], m[FROM]))}
    checks = []
    for side in ("+y", "-y"):
        if (low, side) not in where or (high, side) not in where:
            checks.append(
                Check(f"light from {side}: theta {low:g} and {high:g} bend to opposite sides", False, "no run")
            )
            continue
        a, b = m[TOWARD][where[low, side]], m[TOWARD][where[high, side]]
        checks.append(
            Check(
                f"light from {side}: theta {low:g} and {high:g} bend to opposite sides (light-seeking vs -avoiding)",
                sign(a, scale) * sign(b, scale) < 0,
                f"towards the light {a:+.3g} / {b:+.3g} um",
            )
        )
    return checks


# -- Fig. 3f: the edge ----------------------------------------------------------------------

EDGE, OUT = "edge (um)", "max |tip x| (um)"


def measure_edges(runs) -> dict:
    runs = sorted(runs, key=lambda r: r.params["size"])
    rows = [post_summary(r) for r in runs]
    return {EDGE: [r.params["size"] for r in runs], SIZE: [row["size"] for row in rows], OUT: [_out(r) for r in runs]}


def _out(run, mask=None) -> float:
    x = np.abs(run.tip[:, 0, 0])
    return float(np.nanmax(x if mask is None else x[mask]))


def checks_edges(m: dict) -> list[Check]:
    amplitude, amplitude_text = falls(m[EDGE], m[SIZE])
    out, out_text = falls(m[EDGE], m[OUT])
    return [
        Check("thinner posts bend more: max |tip| falls with the edge", amplitude, amplitude_text),
        Check("and move more out of plane: max |tip x| falls with the edge", out, out_text),
    ]


# -- Fig. 3g: temperature -------------------------------------------------------------------

TEMPERATURE, FIRST = "stage (degC)", "max |tip| over the first 20 s (um)"
RETURN = "half-return time after light-off (s)"


def measure_temperature(runs) -> dict:
    runs = sorted(runs, key=lambda r: (r.params["theta"], r.params["temperature"]))
    rows = {TEMPERATURE: [], THETA: [], FIRST: [], OUT: [], RETURN: []}
    for run in runs:
        time, size = run.time, magnitude(run.tip[:, 0])
        on = on_intervals(run.params, time)
        if not on:
            raise MeasureError(f"run {run.name} has no light on")
        t_on, t_off = on[0]
        rows[TEMPERATURE].append(run.params["temperature"])
        rows[THETA].append(run.params["theta"])
        rows[FIRST].append(float(np.nanmax(size[window(time, t_on, t_on + 20.0)])))
        rows[OUT].append(_out(run, window(time, t_on, t_off)))
        rows[RETURN].append(half_return_time(time, size, t_off) if t_off < time[-1] else math.inf)
    return rows


def checks_temperature(m: dict) -> list[Check]:
    checks = []
    for theta in sorted(set(m[THETA])):
        rows = [k for k, t in enumerate(m[THETA]) if t == theta]
        cold = min(rows, key=lambda k: m[TEMPERATURE][k])
        hot = max(rows, key=lambda k: m[TEMPERATURE][k])
        tc, th = m[TEMPERATURE][cold], m[TEMPERATURE][hot]
        if cold == hot:
            checks.append(Check(f"theta {theta:g}: two stage temperatures", False, "one run"))
            continue
        for what, key, hotter in (
            ("a larger initial amplitude", FIRST, lambda a, b: a > b),
            ("larger out-of-plane motion", OUT, lambda a, b: a > b),
            ("a faster return", RETURN, lambda a, b: a < b),
        ):
            a, b = m[key][hot], m[key][cold]
            checks.append(
                Check(
                    f"theta {theta:g}: {th:g} C gives {what} than {tc:g} C", bool(hotter(a, b)), f"{a:.3g} vs {b:.3g}"
                )
            )
    return checks


# -- Fig. 3h: the refractory period ---------------------------------------------------------

OFF, FIRST_R, SECOND_R, SECOND = "dark period (s)", "first response (um)", "second response (um)", "second / first"
DRIFT, CYCLES = "drift of the cycle peaks (last 5 / cycles 2-6 - 1)", "cycles"


def responses(run) -> list[float]:
    """Per on-interval: the rise of |tip| (um) from the interval's start to its largest."""
    time, size = run.time, magnitude(run.tip[:, 0])
    out = []
    for a, b in on_intervals(run.params, time):
        lit = window(time, a, b)
        if lit.sum() >= 2:
            out.append(float(np.nanmax(size[lit]) - size[frame_at(time, a)]))
    return out


def measure_refractory(runs, cycling_scene: str = "fig3h-cycling-100x.toml") -> dict:
    onoff = [r for r in runs if r.scene != cycling_scene]
    rows = {OFF: [], FIRST_R: [], SECOND_R: [], SECOND: []}
    for run in sorted(onoff, key=lambda r: _dark(r)):
        res = responses(run)
        if len(res) < 2:
            raise MeasureError(f"run {run.name} has fewer than two lit periods")
        rows[OFF].append(_dark(run))
        rows[FIRST_R].append(res[0])
        rows[SECOND_R].append(res[1])
        rows[SECOND].append(res[1] / res[0] if res[0] > 0 else math.nan)
    cycling = runs_of(runs, cycling_scene)
    if cycling:
        run = cycling[0]
        size = magnitude(run.tip[:, 0])
        peaks = [float(np.nanmax(size[window(run.time, a, b)])) for a, b in on_intervals(run.params, run.time)]
        rows[CYCLES] = len(peaks)
        early, late = peaks[1:6], peaks[-5:]
        rows[DRIFT] = float(np.mean(late) / np.mean(early) - 1.0) if len(peaks) >= 7 else math.nan
    return rows


def _dark(run) -> float:
    on = run.params.get("light_on") or []
    return float(on[1][0] - on[0][1]) if len(on) >= 2 else math.nan


def checks_refractory(m: dict) -> list[Check]:
    recovers, recovers_text = rises(m[OFF], m[SECOND])
    shortest = m[SECOND][int(np.argmin(m[OFF]))]
    checks = [
        Check("the second response recovers with the dark period: second/first rises", recovers, recovers_text),
        Check(
            "after the shortest dark period the second response is smaller than the first",
            shortest < 1.0,
            f"second / first {shortest:.3g}",
        ),
    ]
    if DRIFT in m:
        drift = m[DRIFT]
        checks.append(
            Check(
                f"cycling repeats without drift (|drift| < {SIGNIFICANT:g})",
                math.isfinite(drift) and abs(drift) < SIGNIFICANT,
                f"drift {drift:+.3g} over {m[CYCLES]} cycles",
            )
        )
    return checks


def plot_refractory(runs, path):
    curves = [(r.name, r.time, magnitude(r.tip[:, 0])) for r in runs if r.result is not None]
    cycling = [r for r in runs if r.scene.startswith("fig3h-cycling") and r.result is not None]
    extra = None
    if cycling:
        run = cycling[0]
        size = magnitude(run.tip[:, 0])
        peaks = [np.nanmax(size[window(run.time, a, b)]) for a, b in on_intervals(run.params, run.time)]
        extra = ("peak |tip| per cycle", np.arange(1, len(peaks) + 1), peaks, "cycle", "peak |tip| (um)")
        curves = [c for c in curves if c[0] != run.name]
    return figures.time_figure(curves, path, "Fig. 3h: tip displacement, on/off", "|tip| (um)", extra)


# -- the panels -----------------------------------------------------------------------------


def _plot(label, title):
    return lambda runs, path: figures.posts_figure(runs, path, label, title)


PANELS = [
    Panel(
        "fig2",
        "Fig. 2",
        ("fig2-facets.toml",),
        "Light on the facet out of the tilt plane (+-x) bends the post towards the light with a twist; on the "
        "facets in the tilt plane (+-y) it bends in that plane (towards or away from the light depending on the "
        "facet): four distinct responses, mirror pairs for +x/-x.",
        measure_facets,
        checks_facets,
        _plot(_side_label, "Fig. 2: the four facets (theta 55 deg, 15 mW/cm^2)"),
    ),
    Panel(
        "fig3ab",
        "Fig. 3a-b",
        ("fig3ab-dancing.toml",),
        "Twist first (exposing a second facet), then a diagonal push, then backwards bending towards the simply "
        "tilted state; when the light goes off a direct return: a non-reciprocal loop (out path != back path).",
        measure_dance,
        checks_dance,
        _plot(lambda r: "theta 52 deg, 115 mW/cm^2", "Fig. 3a-b: the dance"),
    ),
    Panel(
        "fig3c",
        "Fig. 3c",
        ("fig3c-mirrored.toml",),
        "Mirrored light gives the mirror-image trajectory (x -> -x) and the opposite twist.",
        measure_mirror,
        checks_mirror,
        _plot(_side_label, "Fig. 3c: mirrored light"),
    ),
    Panel(
        "fig3d",
        "Fig. 3d",
        ("fig3d-intensities.toml",),
        "Low intensity: twisting; medium: twisting to tilting; high: the stroke-like dance; the amplitude grows "
        "with intensity.",
        measure_intensity,
        checks_intensity,
        _plot(lambda r: f"{r.params['intensity']:g} mW/cm^2", "Fig. 3d: intensity"),
    ),
    Panel(
        "fig3e",
        "Fig. 3e",
        ("fig3e-tilts.toml",),
        "Theta 45 and 60 deg lie on either side of the magic angle (54.7 deg): light in the tilt plane bends them "
        "to opposite sides (light-seeking vs light-avoiding).",
        measure_tilts,
        checks_tilts,
        _plot(lambda r: f"theta {r.params['theta']:g}, from {r.params['light_from']}", "Fig. 3e: theta 45 and 60"),
    ),
    Panel(
        "fig3f",
        "Fig. 3f",
        ("fig3f-edges.toml",),
        "Thinner posts bend more: larger tip displacement and out-of-plane motion for a smaller edge.",
        measure_edges,
        checks_edges,
        _plot(lambda r: f"edge {r.params['size']:g} um", "Fig. 3f: edge (theta 60, 42 mW/cm^2)"),
    ),
    Panel(
        "fig3g",
        "Fig. 3g",
        ("fig3g-temperature.toml",),
        "A hotter stage: softer elastomer, faster relaxation; at 105 C a larger initial amplitude and larger "
        "out-of-plane motion than at 65 C, and a faster return.",
        measure_temperature,
        checks_temperature,
        _plot(lambda r: f"{r.params['temperature']:g} C, theta {r.params['theta']:g}", "Fig. 3g: stage temperature"),
    ),
    Panel(
        "fig3h",
        "Fig. 3h",
        ("fig3h-onoff.toml", "fig3h-cycling-100x.toml"),
        "Refractory period: short off times give a smaller second response (the post has not recovered); 100 "
        "cycles of 40 s on / 60 s off repeat without drift.",
        measure_refractory,
        checks_refractory,
        plot_refractory,
    ),
]
