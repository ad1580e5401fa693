"""The combined figure of a sweep: |tip|(t) and the x-y tip paths of every run, coloured by the
first swept value and styled by the second."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lcewarp.record.hdf5 import open_for_reading
from lcewarp.sweep.naming import param_text

KEY_UNITS = {
    "intensity": "mW/cm^2",
    "theta": "deg",
    "phi": "deg",
    "half_angle": "deg",
    "temperature": "degC",
    "size": "um",
    "height": "um",
    "voxel": "um",
    "center": "um",
    "beer_length": "um",
    "duration": "s",
    "dt": "s",
    "tau": "s",
    "tau_reference": "s",
    "frame_every": "s",
    "kappa": "MPa",
    "mu": "MPa",
}


def key_label(key: str) -> str:
    """A swept key with its units, e.g. 'lights.0.intensity (mW/cm^2)'."""
    units = KEY_UNITS.get(key.rsplit(".", 1)[-1])
    return f"{key} ({units})" if units else key


class _Colouring:
    """Colours of the runs by their first swept value: a colour map (log scaled when the values
    span a factor of 10 or more) with a colour bar for numbers, ten distinct colours with a
    legend otherwise."""

    def __init__(self, values: list):
        from matplotlib import colormaps
        from matplotlib.colors import LogNorm, Normalize

        self.numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)
        if self.numeric:
            lo, hi = min(values), max(values)
            self.norm = LogNorm(lo, hi) if lo > 0 and hi >= 10 * lo else Normalize(lo, hi if hi > lo else lo + 1)
            self.cmap = colormaps["viridis"]
        else:
            self.distinct = list(dict.fromkeys(json.dumps(x) for x in values))
            self.cmap = colormaps["tab10"]

    def __call__(self, value):
        if self.numeric:
            return self.cmap(self.norm(value))
        return self.cmap(self.distinct.index(json.dumps(value)) % 10)

    def order(self, value):
        """Sort key of the drawing order: numbers by size, other values by their JSON text."""
        return value if self.numeric else json.dumps(value)

    def show(self, fig, ax_t, ax_xy, label: str) -> None:
        """The colour bar beside both panels, or a legend in the time panel."""
        from matplotlib.lines import Line2D

        if self.numeric:
            from matplotlib.cm import ScalarMappable

            fig.colorbar(ScalarMappable(norm=self.norm, cmap=self.cmap), ax=[ax_t, ax_xy], label=label, shrink=0.9)
        else:
            handles = [
                Line2D([], [], color=self.cmap(k % 10), label=json.loads(s)) for k, s in enumerate(self.distinct)
            ]
            ax_t.legend(handles=handles, title=label, fontsize=8)


def _read_trajectories(summary_h5: Path) -> tuple[str, list, list]:
    """(sweep name, swept keys, [(values, time (T,) s, tip (T, P, 3) um) per finished run])."""
    with open_for_reading(summary_h5) as f:
        name = f.attrs["sweep"]
        keys = json.loads(f.attrs["parameters"])
        runs = []
        for run_name in f["trajectories"]:
            g = f["trajectories"][run_name]
            runs.append((json.loads(g.attrs["values"]), g["time"][...], g["tip"][...]))
    return name, keys, runs


def _label_axes(ax_t, ax_xy) -> None:
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("|tip displacement| (um)")
    ax_t.grid(alpha=0.3)
    ax_xy.set_xlabel("tip x (um)")
    ax_xy.set_ylabel("tip y (um)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.axhline(0, color="0.8", lw=0.6)
    ax_xy.axvline(0, color="0.8", lw=0.6)
    ax_xy.grid(alpha=0.3)
    ax_xy.set_title("tip paths, top view (dot: last frame)", fontsize=9)


def plot_sweep(summary_h5: str | Path, out_path: str | Path | None = None) -> Path | None:
    """The combined figure of a sweep summary: |tip|(t) of every run in one panel and the x-y tip
    paths (top view) beside it, coloured by the first swept value (a colour bar for numbers, log
    scaled when they span a factor of 10 or more; a legend otherwise); a second swept key sets the
    line style. Returns the PNG path, or None when no run has a trajectory."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    summary_h5 = Path(summary_h5)
    name, keys, runs = _read_trajectories(summary_h5)
    if not runs:
        return None
    out_path = Path(out_path) if out_path else summary_h5.with_name(f"{name}_trajectories.png")
    colour_key = keys[0]
    colour = _Colouring([v[colour_key] for v, _, _ in runs])
    styles = ("-", "--", ":", "-.")
    style_key = keys[1] if len(keys) > 1 else None
    style_values = list(dict.fromkeys(json.dumps(v[style_key]) for v, _, _ in runs)) if style_key else []

    fig = Figure(figsize=(12.0, 5.0), layout="constrained")
    ax_t, ax_xy = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1.0]})
    for values, time, tip in sorted(runs, key=lambda r: colour.order(r[0][colour_key])):
        c = colour(values[colour_key])
        ls = styles[style_values.index(json.dumps(values[style_key])) % len(styles)] if style_key else "-"
        for p in range(tip.shape[1]):
            ax_t.plot(time, np.linalg.norm(tip[:, p], axis=1), color=c, ls=ls, lw=1.4)
            ax_xy.plot(tip[:, p, 0], tip[:, p, 1], color=c, ls=ls, lw=1.2)
            ax_xy.plot(tip[-1:, p, 0], tip[-1:, p, 1], "o", color=c, ms=3)
    _label_axes(ax_t, ax_xy)
    colour.show(fig, ax_t, ax_xy, key_label(colour_key))
    if style_key:
        handles = [
            Line2D([], [], color="0.3", ls=styles[k % len(styles)], label=param_text(json.loads(s)))
            for k, s in enumerate(style_values)
        ]
        ax_xy.legend(handles=handles, title=key_label(style_key), fontsize=8)
    fig.suptitle(f"sweep {name}: {len(runs)} run(s)")
    fig.savefig(out_path, dpi=150)
    return out_path
