"""Figures of the panels (matplotlib's Agg canvas, no window): tip paths in the top view, tip and
twist against time, per-post out-of-plane deflection along a string, arrays and shapes from above.
Lengths um, time s, twist deg."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcewarp.reproduce.measures import magnitude, on_intervals, order_along, string_axes, toward_light, unit

DPI = 110


def _figure(columns: int, rows: int = 1, width: float = 4.2, height: float = 3.6):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * columns, height * rows), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    return fig, axes


def _save(fig, path: Path, title: str) -> Path:
    fig.suptitle(title, fontsize="medium")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _shade_light(ax, run) -> None:
    for a, b in on_intervals(run.params, run.time):
        ax.axvspan(a, b, color="tab:purple", alpha=0.10, linewidth=0)


def _runs_with_results(runs) -> list:
    return [r for r in runs if r.result is not None and len(r.time)]


def posts_figure(runs, path: Path, label, title: str, structure: int = 0) -> Path:
    """Top-view tip paths (x, y), |tip| and twist against time, one colour per run."""
    fig, axes = _figure(3)
    ax_xy, ax_tip, ax_twist = axes[0]
    shown = _runs_with_results(runs)
    for k, run in enumerate(shown):
        colour = f"C{k % 10}"
        tip, twist = run.tip[:, structure], run.twist[:, structure]
        ax_xy.plot(tip[:, 0], tip[:, 1], "-", color=colour, lw=1.2, label=label(run))
        ax_xy.plot(tip[-1, 0], tip[-1, 1], "s", color=colour, ms=4)
        ax_tip.plot(run.time, magnitude(tip), "-", color=colour, lw=1.2)
        ax_twist.plot(run.time, twist, "-", color=colour, lw=1.2)
    if shown:
        _shade_light(ax_tip, shown[0])
        _shade_light(ax_twist, shown[0])
    ax_xy.plot([0], [0], "o", mfc="none", mec="k", ms=6)
    ax_xy.set(xlabel="tip x (um)", ylabel="tip y (um)", title="tip path, top view (square: end)", aspect="equal")
    ax_xy.set_adjustable("datalim")
    ax_tip.set(xlabel="time (s)", ylabel="|tip| (um)", title="tip displacement (shaded: light on)")
    ax_twist.set(xlabel="time (s)", ylabel="twist (deg)", title="twist of the top face")
    if shown and len(shown) <= 12:
        ax_xy.legend(fontsize="x-small", loc="best")
    return _save(fig, path, title)


def string_figure(runs, path: Path, label, title: str, shown_run=None) -> Path:
    """Out-of-plane deflection (across the string axis) of every post at its largest, along the string
    (post 0 lit first), one line per run; and the top view of one run with its tip paths."""
    fig, axes = _figure(2, width=5.0)
    ax_line, ax_top = axes[0]
    shown = _runs_with_results(runs)
    for k, run in enumerate(shown):
        along, across_axis = string_axes(run.params)
        order = order_along(run.rest_centers, along)
        across = run.tip[:, order, :2] @ across_axis
        at_peak = across[np.nanargmax(np.abs(across), axis=0), np.arange(len(order))]
        ax_line.plot(np.arange(len(order)), at_peak, "o-", color=f"C{k % 10}", lw=1.0, ms=4, label=label(run))
    ax_line.axhline(0.0, color="0.5", lw=0.6)
    ax_line.set(xlabel="post (0: lit first)", ylabel="out-of-plane deflection at its largest (um)")
    ax_line.set_title("deflection out of the string's plane", fontsize="small")
    if shown and len(shown) <= 12:
        ax_line.legend(fontsize="x-small", loc="best")
    if shown:
        _top_view(ax_top, shown_run if shown_run is not None else shown[0], label)
    return _save(fig, path, title)


def _top_view(ax, run, label) -> None:
    """Rest centres and the tip paths (magnified to a third of the spacing) of one run."""
    centers = run.rest_centers
    tip = run.tip[:, :, :2]
    spacing = _spacing(centers)
    largest = np.nanmax(magnitude(tip)) if tip.size else 0.0
    gain = 0.35 * spacing / largest if largest > 0 else 1.0
    ax.plot(centers[:, 0], centers[:, 1], "o", mfc="none", mec="0.4", ms=5)
    for p in range(len(centers)):
        trail = centers[p] + gain * tip[:, p]
        ax.plot(trail[:, 0], trail[:, 1], "-", color="C3", lw=0.9)
    d = -toward_light(run.params) if run.params.get("light_direction") is not None else None
    if d is not None:
        start = centers.min(axis=0) - 0.8 * spacing
        ax.annotate("", xy=start + 0.6 * spacing * d, xytext=start, arrowprops={"arrowstyle": "->", "color": "C4"})
    ax.set(xlabel="x (um)", ylabel="y (um)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{label(run)}: tip paths x {gain:.3g} (arrow: light)", fontsize="small")


def _spacing(centers: np.ndarray) -> float:
    if len(centers) < 2:
        return 30.0
    d = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    d[np.arange(len(d)), np.arange(len(d))] = np.inf
    return float(np.min(d))


def _grid(count: int, width: float, height: float):
    """A figure of count panels, at most four to a row; the unused axes hidden."""
    columns = max(1, min(4, count))
    rows = max(1, -(-count // columns))
    fig, axes = _figure(columns, rows, width, height)
    flat = list(axes.ravel())
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat[:count]


def arrays_figure(runs, path: Path, label, title: str) -> Path:
    """One top view per run: rest centres and tip paths (magnified)."""
    shown = _runs_with_results(runs)
    fig, axes = _grid(len(shown), 4.6, 4.2)
    for ax, run in zip(axes, shown):
        _top_view(ax, run, label)
    return _save(fig, path, title)


def shapes_figure(runs, path: Path, label, title: str) -> Path:
    """One top view per run: a jointed shape's joint and arm ends with their paths (magnified),
    or a post's tip path."""
    shown = _runs_with_results(runs)
    fig, axes = _grid(len(shown), 3.8, 3.8)
    for ax, run in zip(axes, shown):
        if run.arms is None:
            tip = run.tip[:, 0]
            ax.plot(tip[:, 0], tip[:, 1], "-", color="C0")
            ax.plot([0], [0], "o", mfc="none", mec="k")
            ax.set(xlabel="tip x (um)", ylabel="tip y (um)", aspect="equal")
            ax.set_title(f"{label(run)}: tip path", fontsize="small")
            continue
        arms = run.arms
        joint, ends = np.asarray(arms["rest_joint"]), np.asarray(arms["rest_ends"])
        reach = np.max(np.linalg.norm(ends - joint, axis=1))
        largest = np.nanmax(magnitude(arms["ends"][..., :2])) if np.size(arms["ends"]) else 0.0
        gain = 0.3 * reach / largest if largest > 0 else 1.0
        for a, end in enumerate(ends):
            ax.plot([joint[0], end[0]], [joint[1], end[1]], "-", color="0.6", lw=4, solid_capstyle="round")
            trail = end + gain * arms["ends"][:, a, :2]
            ax.plot(trail[:, 0], trail[:, 1], "-", color="C3", lw=1.0)
        d = unit(np.asarray(arms["director"])[:2])
        if np.linalg.norm(d) > 0:
            ax.annotate("", xy=joint + 0.5 * reach * d, xytext=joint, arrowprops={"arrowstyle": "<->", "color": "C2"})
        ax.set(xlabel="x (um)", ylabel="y (um)", aspect="equal")
        ax.set_title(f"{label(run)}: arm ends x {gain:.3g} (green: director)", fontsize="small")
    return _save(fig, path, title)


def time_figure(series: list[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str, ylabel: str, extra=None):
    """Curves (label, time s, values) on one axis; ``extra``: (label, x, y, xlabel, ylabel) of a
    second axis of points."""
    fig, axes = _figure(2 if extra else 1, width=5.0)
    ax = axes[0][0]
    for k, (name, t, v) in enumerate(series):
        ax.plot(t, v, "-", color=f"C{k % 10}", lw=1.0, label=name)
    ax.set(xlabel="time (s)", ylabel=ylabel)
    if series and len(series) <= 12:
        ax.legend(fontsize="x-small", loc="best")
    if extra:
        name, x, y, xlabel, ylab = extra
        ax2 = axes[0][1]
        ax2.plot(x, y, "o-", color="C3", ms=3, lw=0.8)
        ax2.set(xlabel=xlabel, ylabel=ylab, title=name)
    return _save(fig, path, title)
