"""Comparison of simulated and tracked tip trajectories: the time scale k (sim time * k =
experiment time), given or fitted by least squares, and the RMS tip distance (um)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lcewarp.tracking.errors import TrackingInputError
from lcewarp.tracking.hdf5 import Trajectory, read_trajectory_h5
from lcewarp.tracking.plots import new_figure


def _sim_at(sim: Trajectory, sim_post: int, times_s: np.ndarray) -> np.ndarray:
    """Simulated tip (um) of one post, linearly interpolated at simulated times (s); NaN outside."""
    valid = ~sim.lost[:, sim_post]
    t = sim.time[valid]
    out = np.full((times_s.size, 2), np.nan)
    if t.size < 2:
        return out
    inside = (times_s >= t[0]) & (times_s <= t[-1])
    for axis in range(2):
        out[inside, axis] = np.interp(times_s[inside], t, sim.tip_xy[valid, sim_post, axis])
    return out


def _residuals(sim: Trajectory, exp: Trajectory, pairs, time_scale: float):
    """Per pair: (sim minus experiment tip (T_exp, 2) um, mask of the compared samples).

    Experiment time t matches simulated time t / k (sim time * k = experiment time).
    """
    out = []
    for sim_post, exp_post in pairs:
        sim_tip = _sim_at(sim, sim_post, exp.time / time_scale)
        difference = sim_tip - exp.tip_xy[:, exp_post]
        mask = np.all(np.isfinite(difference), axis=1) & ~exp.lost[:, exp_post]
        out.append((difference, mask))
    return out


def _rms_and_overlap(sim, exp, pairs, time_scale):
    """RMS tip distance (um) over all compared samples, and the fraction of usable
    experiment samples that were compared."""
    parts = _residuals(sim, exp, pairs, time_scale)
    squared = np.concatenate([np.sum(d[m] ** 2, axis=1) for d, m in parts]) if parts else np.zeros(0)
    usable = sum(int(np.sum(~exp.lost[:, e] & np.all(np.isfinite(exp.tip_xy[:, e]), axis=1))) for _, e in pairs)
    overlap = squared.size / usable if usable else 0.0
    rms = float(np.sqrt(np.mean(squared))) if squared.size else math.inf
    return rms, overlap


def golden_section_minimize(
    function: Callable[[float], float], low: float, high: float, tolerance: float = 1e-8, max_iterations: int = 200
) -> float:
    """Minimise a unimodal scalar function on [low, high] by golden-section search (no scipy needed)."""
    inverse_phi = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = low, high
    c = b - inverse_phi * (b - a)
    d = a + inverse_phi * (b - a)
    fc, fd = function(c), function(d)
    for _ in range(max_iterations):
        if abs(b - a) <= tolerance * max(1.0, abs(a) + abs(b)):
            break
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - inverse_phi * (b - a)
            fc = function(c)
        else:
            a, c, fc = c, d, fd
            d = a + inverse_phi * (b - a)
            fd = function(d)
    return 0.5 * (a + b)


def fit_time_scale(
    sim: Trajectory,
    exp: Trajectory,
    pairs: Sequence[tuple[int, int]],
    bracket: tuple[float, float] | None = None,
    min_overlap: float = 0.5,
    grid_points: int = 81,
) -> float:
    """Least-squares time scale k (dimensionless) with sim time * k = experiment time.

    Minimises the RMS tip distance over k in ``bracket`` (default: the ratio of the two
    durations times 1/10 .. 10). A coarse log-spaced scan first finds the right valley (the
    RMS need not be unimodal over a wide bracket), then golden-section search in log k
    polishes it. A k at which less than ``min_overlap`` of the experiment samples fall inside
    the simulated time span is not admissible: otherwise squeezing the comparison onto a
    few early samples would win.
    """
    if bracket is None:
        sim_span = float(sim.time[-1] - sim.time[0]) if sim.time.size > 1 else 1.0
        exp_span = float(exp.time[-1] - exp.time[0]) if exp.time.size > 1 else 1.0
        ratio = exp_span / sim_span if sim_span > 0 and exp_span > 0 else 1.0
        bracket = (ratio / 10.0, ratio * 10.0)
    low, high = bracket
    if not (0 < low < high):
        raise TrackingInputError(f"time-scale bracket must satisfy 0 < low < high, got {bracket}")

    def objective(log_k: float) -> float:
        rms, overlap = _rms_and_overlap(sim, exp, pairs, math.exp(log_k))
        return rms if overlap >= min_overlap else math.inf

    grid = np.linspace(math.log(low), math.log(high), grid_points)
    values = np.array([objective(u) for u in grid])
    if not np.isfinite(values).any():
        raise TrackingInputError(
            f"no time scale in [{low:g}, {high:g}] overlaps {min_overlap:.0%} of the experiment with the simulation"
        )
    best = int(np.argmin(values))
    lo_u = grid[max(best - 1, 0)]
    hi_u = grid[min(best + 1, grid_points - 1)]
    return math.exp(golden_section_minimize(objective, lo_u, hi_u, tolerance=1e-10))


@dataclass
class ComparisonResult:
    """Outcome of :func:`compare_trajectories`.

    ``time_scale`` k (sim time * k = experiment time), ``time_scale_fitted``,
    ``rms_um`` (RMS tip distance over all compared samples, um), ``per_pair``: list of
    dicts ``{"sim_post", "track_post", "rms_um", "n_samples", "twist_rms_deg"}``
    (twist RMS is NaN when either side has no twist), ``n_samples``, ``overlap`` (fraction
    of usable experiment samples inside the simulated time span).
    """

    time_scale: float
    time_scale_fitted: bool
    rms_um: float
    n_samples: int
    overlap: float
    per_pair: list[dict]
    pairs: list[tuple[int, int]]

    def as_dict(self) -> dict:
        return asdict(self)

    def report(self) -> str:
        how = "fitted by least squares" if self.time_scale_fitted else "given"
        lines = [
            f"time scale k = {self.time_scale:.6g} ({how}; simulated time * k = experiment time)",
            f"RMS tip distance = {self.rms_um:.4g} um over {self.n_samples} samples "
            f"({self.overlap:.0%} of the experiment inside the simulated span)",
        ]
        for entry in self.per_pair:
            line = (
                f"  sim post {entry['sim_post']} vs tracked post {entry['track_post']}: "
                f"RMS {entry['rms_um']:.4g} um ({entry['n_samples']} samples)"
            )
            if math.isfinite(entry["twist_rms_deg"]):
                line += f", twist RMS {entry['twist_rms_deg']:.3g} deg"
            lines.append(line)
        return "\n".join(lines)


def _check_pairs(sim: Trajectory, exp: Trajectory, pairs) -> list[tuple[int, int]]:
    if pairs is None:
        count = min(sim.n_posts, exp.n_posts)
        if count == 0:
            raise TrackingInputError("nothing to compare: one of the files has no post")
        return [(i, i) for i in range(count)]
    checked = []
    for sim_post, exp_post in pairs:
        if not 0 <= sim_post < sim.n_posts:
            raise TrackingInputError(f"sim post {sim_post} out of range 0..{sim.n_posts - 1}")
        if not 0 <= exp_post < exp.n_posts:
            raise TrackingInputError(f"tracked post {exp_post} out of range 0..{exp.n_posts - 1}")
        checked.append((int(sim_post), int(exp_post)))
    return checked


def compare_trajectories(
    sim: Trajectory,
    exp: Trajectory,
    time_scale: float | str | None = None,
    pairs: Sequence[tuple[int, int]] | None = None,
    bracket: tuple[float, float] | None = None,
    min_overlap: float = 0.5,
) -> ComparisonResult:
    """Compare simulated and tracked tip trajectories (x, y only; z is not seen from above).

    ``time_scale``: k with sim time * k = experiment time; a number, ``"fit"`` (least squares,
    see :func:`fit_time_scale`) or ``None`` (k = 1). ``pairs``: (sim post, tracked post)
    indices to compare (default: post i with post i). Experiment samples that are lost or
    fall outside the simulated time span are left out.
    """
    pairs = _check_pairs(sim, exp, pairs)
    fitted = isinstance(time_scale, str)
    if fitted:
        if time_scale != "fit":
            raise TrackingInputError(f"time_scale must be a number > 0 or 'fit', got '{time_scale}'")
        k = fit_time_scale(sim, exp, pairs, bracket=bracket, min_overlap=min_overlap)
    else:
        k = 1.0 if time_scale is None else float(time_scale)
        if not k > 0:
            raise TrackingInputError(f"time scale must be > 0, got {k}")
    rms, overlap = _rms_and_overlap(sim, exp, pairs, k)
    per_pair = []
    total = 0
    for (sim_post, exp_post), (difference, mask) in zip(pairs, _residuals(sim, exp, pairs, k)):
        n = int(mask.sum())
        total += n
        sim_twist = np.interp(exp.time / k, sim.time, sim.twist[:, sim_post], left=np.nan, right=np.nan)
        twist_difference = sim_twist - exp.twist[:, exp_post]
        twist_ok = mask & np.isfinite(twist_difference)
        per_pair.append(
            {
                "sim_post": sim_post,
                "track_post": exp_post,
                "rms_um": float(np.sqrt(np.mean(np.sum(difference[mask] ** 2, axis=1)))) if n else math.inf,
                "n_samples": n,
                "twist_rms_deg": float(np.sqrt(np.mean(twist_difference[twist_ok] ** 2)))
                if twist_ok.any()
                else math.nan,
            }
        )
    return ComparisonResult(
        time_scale=float(k),
        time_scale_fitted=fitted,
        rms_um=rms,
        n_samples=total,
        overlap=overlap,
        per_pair=per_pair,
        pairs=pairs,
    )


def compare_files(
    sim_path: str | Path,
    track_path: str | Path,
    time_scale: float | str | None = None,
    pairs: Sequence[tuple[int, int]] | None = None,
    bracket: tuple[float, float] | None = None,
    min_overlap: float = 0.5,
    plot_path: str | Path | None = None,
) -> ComparisonResult:
    """Read a simulation and a tracking HDF5, compare them (:func:`compare_trajectories`)
    and, if ``plot_path`` is given, save the overlay plot there."""
    sim = read_trajectory_h5(sim_path)
    exp = read_trajectory_h5(track_path)
    result = compare_trajectories(
        sim, exp, time_scale=time_scale, pairs=pairs, bracket=bracket, min_overlap=min_overlap
    )
    if plot_path is not None:
        plot_comparison(sim, exp, result, plot_path)
    return result


def plot_comparison(sim: Trajectory, exp: Trajectory, result: ComparisonResult, path: str | Path) -> Path:
    """Overlay simulated (lines, time rescaled by k) and tracked (dots) tips vs experiment time (s)."""
    path = Path(path)
    n_pairs = len(result.pairs)
    figure = new_figure(11, 3.2 * n_pairs)
    axes = np.atleast_2d(figure.subplots(n_pairs, 2, squeeze=False))
    k = result.time_scale
    for row, ((sim_post, exp_post), entry) in enumerate(zip(result.pairs, result.per_pair)):
        ax_time, ax_path = axes[row]
        sim_time_as_exp = sim.time * k
        for axis_index, name in enumerate("xy"):
            colour = f"C{axis_index}"
            ax_time.plot(
                sim_time_as_exp, sim.tip_xy[:, sim_post, axis_index], "-", color=colour, lw=1.2, label=f"sim {name}"
            )
            ax_time.plot(exp.time, exp.tip_xy[:, exp_post, axis_index], ".", color=colour, ms=3, label=f"track {name}")
        ax_time.set(
            xlabel=f"experiment time (s)  [sim time x {k:.4g}]",
            ylabel="tip (um)",
            title=f"sim post {sim_post} vs tracked post {exp_post}: RMS {entry['rms_um']:.3g} um",
        )
        ax_path.plot(sim.tip_xy[:, sim_post, 0], sim.tip_xy[:, sim_post, 1], "-", color="C3", lw=1.2, label="sim")
        ax_path.plot(exp.tip_xy[:, exp_post, 0], exp.tip_xy[:, exp_post, 1], ".", color="k", ms=3, label="track")
        ax_path.set(xlabel="tip x (um)", ylabel="tip y (um)", title="tip path (top view)")
        ax_path.set_aspect("equal", adjustable="datalim")
        for axis in (ax_time, ax_path):
            axis.grid(True, alpha=0.3)
            axis.legend(fontsize=7)
    figure.savefig(path)
    return path
