"""Measurements shared by the panels: peaks, signs, alternations, trends, loops and lines of posts,
from a run's time (T,) s, tip (T, P, 3) um and twist (T, P) deg.

Two fixed conventions make the criteria checkable without tuning them to a result:

- SIGNIFICANT: a deflection (or a difference) below this fraction of the panel's scale (its
  largest tip displacement) counts as none: its sign is not read;
- TREND: "rises" / "falls" means a rank correlation (Spearman) above TREND / below -TREND and
  the last value beyond the first.
"""

from __future__ import annotations

import math

import numpy as np

from lcewarp.reproduce.panel import MeasureError

SIGNIFICANT = 0.05
TREND = 0.5


def magnitude(tip: np.ndarray) -> np.ndarray:
    """|tip| (um) over the last axis, NaN where a frame is missing."""
    return np.linalg.norm(np.asarray(tip, dtype=np.float64), axis=-1)


def peak(values: np.ndarray) -> int:
    """Index of the largest finite value (0 when there is none)."""
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    return int(np.argmax(np.where(finite, v, -np.inf))) if finite.any() else 0


def signed_at_peak(values: np.ndarray) -> float:
    """The value of largest magnitude, with its sign."""
    v = np.asarray(values, dtype=np.float64)
    return float(v[peak(np.abs(v))]) if v.size else math.nan


def tip_at_peak(tip: np.ndarray) -> np.ndarray:
    """tip (T, 3) um at the frame of largest horizontal |tip|."""
    tip = np.asarray(tip, dtype=np.float64)
    return tip[peak(magnitude(tip[:, :2]))]


def sign(value: float, scale: float) -> int:
    """+1 / -1, or 0 where |value| is below SIGNIFICANT * scale (or not finite)."""
    if not (math.isfinite(value) and math.isfinite(scale)) or abs(value) < SIGNIFICANT * abs(scale):
        return 0
    return 1 if value > 0 else -1


def significant(value: float, scale: float) -> bool:
    return sign(value, scale) != 0


def pattern_text(signs) -> str:
    """Signs as '+', '-', '0' characters, e.g. "+-+-0"."""
    return "".join("+" if s > 0 else "-" if s < 0 else "0" for s in signs)


def alternations(signs) -> int:
    """Neighbours on opposite sides: pairs (k, k + 1) with non-zero, opposite signs."""
    s = list(signs)
    return sum(1 for a, b in zip(s, s[1:]) if a * b < 0)


def majority_fraction(signs) -> float:
    """Fraction of the entries on the more common side (0 counts on neither)."""
    s = np.asarray(list(signs))
    if not len(s):
        return math.nan
    return float(max(np.sum(s > 0), np.sum(s < 0)) / len(s))


def spearman(x, y) -> float:
    """Spearman's rank correlation of x and y (ties share their mean rank); NaN pairs dropped."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if len(x) < 2:
        return math.nan

    def ranks(v):
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v), dtype=np.float64)
        for value in np.unique(v):
            tied = v == value
            r[tied] = r[tied].mean()
        return r

    rx, ry = ranks(x), ranks(y)
    sx, sy = rx.std(), ry.std()
    if sx == 0 or sy == 0:
        return math.nan
    return float(np.mean((rx - rx.mean()) * (ry - ry.mean())) / (sx * sy))


def rises(x, y) -> tuple[bool, str]:
    """Whether y rises with x (see TREND), and the numbers behind it."""
    return _trend(x, y, +1)


def falls(x, y) -> tuple[bool, str]:
    """Whether y falls with x (see TREND), and the numbers behind it."""
    return _trend(x, y, -1)


def _trend(x, y, direction: int) -> tuple[bool, str]:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    order = np.argsort(x)
    x, y = x[order], y[order]
    rho = spearman(x, y)
    if not math.isfinite(rho):
        return False, "no trend can be read"
    ends = direction * (y[-1] - y[0]) > 0
    ok = direction * rho > TREND and ends
    return bool(ok), f"rank correlation {rho:+.2f}, {y[0]:.3g} -> {y[-1]:.3g}"


def loop_area(xy: np.ndarray) -> float:
    """Area (um^2) enclosed by a path in a plane, closed from its end back to its start
    (shoelace); a path that retraces itself encloses none."""
    xy = np.asarray(xy, dtype=np.float64)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) < 3:
        return 0.0
    x, y = xy[:, 0], xy[:, 1]
    return float(0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def toward_light(params: dict) -> np.ndarray:
    """Unit horizontal (x, y) vector pointing to where the light comes from."""
    d = params.get("light_direction")
    if d is None:
        raise MeasureError("the run has no light")
    return unit(-np.asarray(d, dtype=np.float64)[:2])


def string_axes(params: dict) -> tuple[np.ndarray, np.ndarray]:
    """(along, across): unit horizontal vectors along a string or lattice axis (params "angle"
    deg; the light's direction for a structure without one), pointed the way the light travels,
    and across it (along turned by +90 deg about +z)."""
    d = -toward_light(params)
    if params.get("angle") is None:
        along = d
    else:
        a = math.radians(params["angle"])
        along = np.array([math.cos(a), math.sin(a)])
        if along @ d < 0:
            along = -along
    return along, np.array([-along[1], along[0]])


def on_intervals(params: dict, time: np.ndarray) -> list[tuple[float, float]]:
    """The light's on-intervals (s) within the run's frames ([first frame, last frame] for an
    always-on light, none for a run without light)."""
    if params.get("light_direction") is None or not len(time):
        return []
    t0, t1 = float(time[0]), float(time[-1])
    on = params.get("light_on")
    if on is None:
        return [(t0, t1)]
    return [(max(a, t0), min(b, t1)) for a, b in on if a < t1 and b > t0]


def window(time: np.ndarray, start: float, end: float) -> np.ndarray:
    """Mask of the frames with start <= t <= end."""
    time = np.asarray(time)
    return (time >= start - 1e-9) & (time <= end + 1e-9)


def frame_at(time: np.ndarray, t: float) -> int:
    """Index of the frame nearest to t (s)."""
    return int(np.argmin(np.abs(np.asarray(time) - t)))


def half_return_time(time: np.ndarray, size: np.ndarray, t_off: float) -> float:
    """Seconds after t_off until |tip| falls to half its value at t_off; inf if it does not
    within the run (or there is nothing to return from)."""
    k = frame_at(time, t_off)
    start = size[k]
    if not start > 0:
        return math.inf
    after = np.nonzero((np.arange(len(time)) > k) & (size <= 0.5 * start))[0]
    return float(time[after[0]] - time[k]) if len(after) else math.inf


def lines_along(centers: np.ndarray, direction, tolerance: float = 0.5) -> list[np.ndarray]:
    """The posts (indices into centers (P, 2) um) grouped into lines along a horizontal
    direction: posts whose perpendicular offsets agree within ``tolerance`` um share a line;
    each line sorted in the direction (the first post first)."""
    centers = np.asarray(centers, dtype=np.float64)
    d = unit(direction)
    perp = centers @ np.array([-d[1], d[0]])
    along = centers @ d
    order = np.argsort(perp, kind="stable")
    lines, current = [], [order[0]] if len(order) else []
    for a, b in zip(order, order[1:]):
        if perp[b] - perp[a] > tolerance:
            lines.append(current)
            current = []
        current.append(b)
    if current:
        lines.append(current)
    return [np.asarray(sorted(line, key=lambda i: along[i])) for line in lines]


def order_along(centers: np.ndarray, direction) -> np.ndarray:
    """Post indices sorted along a horizontal direction (the first one the light reaches first)."""
    return np.argsort(np.asarray(centers, dtype=np.float64) @ unit(direction), kind="stable")


def by_param(runs: list, key: str, need=None) -> dict:
    """value of params[key] -> run; MeasureError naming the missing values of ``need``."""
    out = {}
    for run in runs:
        value = run.params.get(key)
        out[round(value, 9) if isinstance(value, float) else value] = run
    if need is not None:
        missing = [v for v in need if v not in out]
        if missing:
            raise MeasureError(f"no run with {key} = {', '.join(map(str, missing))} (have {sorted(map(str, out))})")
    return out


def runs_of(runs: list, scene: str) -> list:
    """The runs that come from one scene file."""
    return [r for r in runs if r.scene == scene]


def one_run(runs: list, scene: str | None = None):
    """The single run (of one scene file); MeasureError otherwise."""
    chosen = runs_of(runs, scene) if scene is not None else runs
    if len(chosen) != 1:
        raise MeasureError(f"expected one run{f' of {scene}' if scene else ''}, have {len(chosen)}")
    return chosen[0]
