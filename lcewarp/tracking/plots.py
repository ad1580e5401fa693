"""Plots of a tracking result (tip paths, tip and twist over time) and of its comparison with a
simulation. matplotlib draws on the Agg canvas: no GUI, no global pyplot state."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from lcewarp.tracking.result import TrackResult


def new_figure(width_in: float, height_in: float):
    """A matplotlib figure on the Agg canvas (no GUI, no global pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=120, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def plot_track(result: TrackResult, path: str | Path, title: str = "") -> Path:
    """Plot the tracked trajectories: tip path in the plane (um), tip vs time, twist vs time.

    Lost frames show as gaps (NaN), never as interpolated lines.
    """
    path = Path(path)
    figure = new_figure(12, 4)
    ax_path, ax_tip, ax_twist = figure.subplots(1, 3)
    for post in range(result.n_posts):
        colour = f"C{post % 10}"
        ax_path.plot(result.tip[:, post, 0], result.tip[:, post, 1], "-", color=colour, lw=1, label=f"post {post}")
        ax_tip.plot(result.time, result.tip[:, post, 0], "-", color=colour, lw=1, label=f"x, post {post}")
        ax_tip.plot(result.time, result.tip[:, post, 1], "--", color=colour, lw=1, label=f"y, post {post}")
        ax_twist.plot(result.time, result.twist[:, post], "-", color=colour, lw=1, label=f"post {post}")
        lost_frames = result.lost[:, post]
        if lost_frames.any():
            # A rug of ticks along the bottom of the time panels, one row per post.
            rug_height = 0.03 + 0.03 * (post % 10)
            for axis in (ax_tip, ax_twist):
                axis.plot(
                    result.time[lost_frames],
                    np.full(lost_frames.sum(), rug_height),
                    "|",
                    color=colour,
                    ms=6,
                    transform=axis.get_xaxis_transform(),
                )
    ax_path.set(xlabel="tip x (um)", ylabel="tip y (um)", title="tip path (top view)")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_tip.set(xlabel="time (s)", ylabel="tip displacement (um)", title="tip vs time (solid x, dashed y; | lost)")
    ax_twist.set(xlabel="time (s)", ylabel="twist (deg, CCW +)", title="twist vs time (| lost)")
    for axis in (ax_path, ax_tip, ax_twist):
        axis.grid(True, alpha=0.3)
    if result.n_posts:
        ax_path.legend(fontsize=7)
    if title:
        figure.suptitle(title)
    figure.savefig(path)
    return path
