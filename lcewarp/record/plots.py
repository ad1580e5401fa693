"""Figures of a result file: tip trajectories, observables over time, top-view cis patterns.

Everything renders off screen with matplotlib's Agg canvas (``matplotlib.figure.Figure``, no
pyplot), so plotting never opens a window nor changes the caller's matplotlib backend. Lengths in
um, time in s, twist in deg. NaN entries (frames where a structure was lost) leave gaps.

The colour map of the trans/cis state is the study's: blue where the liquid crystal is fully trans
(n_t = 1), yellow where it is fully cis (n_t = 0), linear in between; the USD animation uses the
same map (:func:`cis_rgb`).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import h5py
import numpy as np

from lcewarp.geometry.voxel import quad_normals

TRANS_RGB = (0.0, 0.0, 1.0)  # blue: n_t = 1, all trans (ordered)
CIS_RGB = (1.0, 1.0, 0.0)  # yellow: n_t = 0, all cis

# Up to this many structures the figures draw each one in its own colour; more are an array.
MAX_INDIVIDUAL = 8

# Shading of light-on intervals, one colour per light (cycled).
LIGHT_COLOURS = ("tab:purple", "tab:cyan", "tab:orange", "tab:olive", "tab:pink", "tab:brown")


def cis_rgb(trans_fraction, out: np.ndarray | None = None) -> np.ndarray:
    """(..., 3) float32 RGB of trans fractions n_t (...): blue at n_t = 1, yellow at n_t = 0,
    linear in the cis fraction 1 - n_t (clipped to [0, 1]); NaN stays NaN. ``out``: optional
    float32 (..., 3) array to fill (saves the allocation per USD frame)."""
    n_t = np.asarray(trans_fraction, dtype=np.float32)
    cis = np.subtract(np.float32(1.0), n_t, dtype=np.float32)
    np.clip(cis, 0.0, 1.0, out=cis)
    if out is None:
        out = np.empty(n_t.shape + (3,), dtype=np.float32)
    elif out.shape != n_t.shape + (3,) or out.dtype != np.float32:
        raise ValueError(f"out must be float32 {n_t.shape + (3,)}, got {out.dtype} {out.shape}")
    # One channel at a time: ~4x faster than broadcasting (S, 1) x (3,) for large S (USD frames).
    for k, (trans_k, cis_k) in enumerate(zip(TRANS_RGB, CIS_RGB)):
        channel = out[..., k]
        np.multiply(cis, np.float32(cis_k - trans_k), out=channel)
        channel += np.float32(trans_k)
    return out


def cis_colormap():
    """Matplotlib colormap of the cis fraction 1 - n_t on [0, 1], identical to :func:`cis_rgb`."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("lcewarp_cis", [TRANS_RGB, CIS_RGB])


def read_strings(dataset) -> list[str]:
    """A string dataset (fixed or variable length, bytes or str) as a list of str."""
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in np.atleast_1d(dataset[()])]


def read_attr_str(attrs, key: str, default: str = "") -> str:
    v = attrs.get(key, default)
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def frame_count(f: h5py.File) -> int:
    """Frames usable in a result file: ``frames_written`` when present (datasets of a run still
    being written may be longer), bounded by the length of ``time``."""
    T = len(f["time"])
    if "frames_written" in f.attrs:
        T = min(T, int(f.attrs["frames_written"]))
    return T


def _select(structures, names: list[str]) -> np.ndarray:
    """Structure indices from None (all), or an iterable of indices and/or names."""
    if structures is None:
        return np.arange(len(names))
    if isinstance(structures, (str, int, np.integer)):
        structures = [structures]
    out = []
    for s in structures:
        if isinstance(s, str):
            if s not in names:
                raise ValueError(
                    f"no structure named {s!r} (have {', '.join(names[:10])}{' ...' if len(names) > 10 else ''})"
                )
            out.append(names.index(s))
        else:
            if not 0 <= int(s) < len(names):
                raise ValueError(f"structure index {s} outside 0..{len(names) - 1}")
            out.append(int(s))
    if not out:
        raise ValueError("no structures selected")
    return np.asarray(out, dtype=np.int64)


def _light_intervals(time: np.ndarray, on: np.ndarray, frame_every: float) -> list[tuple[float, float]]:
    """(start, width) in s of the runs of frames where ``on`` (T,) is set: a light seen on at
    frame i is drawn on from t_i to t_{i+1} (the last frame to t_i + frame_every)."""
    on = np.asarray(on) != 0
    if not on.any():
        return []
    edges = np.diff(np.concatenate([[False], on, [False]]).astype(np.int8))
    first, after = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    t_after = np.append(time, time[-1] + frame_every)[after]
    return list(zip(time[first].tolist(), (t_after - time[first]).tolist()))


def _nearest_neighbour_distance(xy: np.ndarray) -> float:
    """Median distance (um) from each point to its nearest neighbour (blocks of rows keep the
    pairwise matrix small for large arrays)."""
    nearest = np.empty(len(xy))
    for a in range(0, len(xy), 1024):
        d = np.linalg.norm(xy[a : a + 1024, None, :] - xy[None, :, :], axis=2)
        d[np.arange(len(d)), np.arange(a, a + len(d))] = np.inf
        nearest[a : a + 1024] = d.min(axis=1)
    return float(np.median(nearest))


def _nice(x: float) -> float:
    """Largest of 1, 2, 5 times a power of ten not above x > 0."""
    e = np.floor(np.log10(x))
    m = x / 10.0**e
    return float((5 if m >= 5 else 2 if m >= 2 else 1) * 10.0**e)


def _read_observables(h5_path: Path) -> dict:
    with h5py.File(h5_path, "r", swmr=True) as f:
        T = frame_count(f)
        out = {
            "time": np.asarray(f["time"][:T], dtype=np.float64),
            "tip": np.asarray(f["tip"][:T], dtype=np.float64),
            "twist": np.asarray(f["twist"][:T], dtype=np.float64),
            "names": read_strings(f["structure_names"]),
            "scene": read_attr_str(f.attrs, "name", h5_path.stem) or h5_path.stem,
            "frame_every": float(f.attrs.get("frame_every", 0.0)),
        }
        P = out["tip"].shape[1]
        out["rest_centers"] = (
            np.asarray(f["rest_centers"][()], dtype=np.float64) if "rest_centers" in f else np.zeros((P, 2))
        )
        out["light_on"] = np.asarray(f["light_on"][:T]) if "light_on" in f else np.zeros((T, 0), dtype=np.int8)
        g = f.get("lights")
        L = out["light_on"].shape[1]
        out["light_names"] = (
            read_strings(g["names"]) if g is not None and "names" in g else [f"light {k}" for k in range(L)]
        )
    if not out["frame_every"] > 0.0:
        out["frame_every"] = float(np.median(np.diff(out["time"]))) if len(out["time"]) > 1 else 1.0
    return out


def _first_last_finite(xy: np.ndarray):
    """(T, P, 2) -> indices (P,) of the first and last frame with finite x and y, and (P,) has-any."""
    finite = np.isfinite(xy).all(axis=2)
    has = finite.any(axis=0)
    first = np.argmax(finite, axis=0)
    last = len(finite) - 1 - np.argmax(finite[::-1], axis=0)
    return first, last, has


def _shade_lights(ax, r: dict, legend: bool) -> None:
    for k in range(r["light_on"].shape[1]):
        spans = _light_intervals(r["time"], r["light_on"][:, k], r["frame_every"])
        if spans:
            ax.broken_barh(
                spans,
                (0.0, 1.0),
                transform=ax.get_xaxis_transform(),
                facecolors=LIGHT_COLOURS[k % len(LIGHT_COLOURS)],
                alpha=0.18,
                linewidth=0,
                label=f"{r['light_names'][k]} on" if legend else None,
            )


def _plot_trajectories(r: dict, sel: np.ndarray, path: Path) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    xy = r["tip"][:, sel, :2]  # (T, P, 2) um
    first, last, has = _first_last_finite(xy)
    idx = np.arange(len(sel))
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.subplots()
    if len(sel) <= MAX_INDIVIDUAL:
        for j, s in enumerate(sel):
            colour = f"C{j % 10}"
            ax.plot(xy[:, j, 0], xy[:, j, 1], "-", color=colour, lw=1.2, label=r["names"][s])
            if has[j]:
                ax.plot(*xy[first[j], j], "o", mfc="none", mec=colour, ms=7)
                ax.plot(*xy[last[j], j], "s", color=colour, ms=6)
        ax.plot([], [], "o", mfc="none", mec="k", label="start")
        ax.plot([], [], "s", color="k", label="end")
        ax.legend(fontsize="small", loc="best")
        ax.set_title(f"{r['scene']}: tip trajectories, top view (um)")
        ax.set_xlabel("tip displacement x (um)")
        ax.set_ylabel("tip displacement y (um)")
    else:
        # Array view: each trajectory drawn at its post's rest centre, magnified so that the
        # largest excursion spans 32-80 % of the post pitch (a factor 1, 2 or 5 x 10^k, in the title).
        centers = r["rest_centers"][sel]
        extent = np.nanmax(np.linalg.norm(xy, axis=2)) if np.isfinite(xy).any() else 0.0
        pitch = _nearest_neighbour_distance(centers)
        gain = _nice(0.8 * pitch / extent) if extent > 0.0 and pitch > 0.0 else 1.0
        pts = centers[None, :, :] + gain * xy  # (T, P, 2)
        segments = np.stack([pts[:-1], pts[1:]], axis=2).transpose(1, 0, 2, 3).reshape(-1, 2, 2)
        t_mid = np.tile(0.5 * (r["time"][:-1] + r["time"][1:]), len(sel))
        keep = np.isfinite(segments).all(axis=(1, 2))
        lines = LineCollection(segments[keep], cmap="viridis", norm=Normalize(r["time"][0], r["time"][-1]), lw=1.0)
        lines.set_array(t_mid[keep])
        ax.add_collection(lines)
        ax.plot(centers[:, 0], centers[:, 1], "+", color="0.6", ms=4, label="rest centre")
        ax.plot(
            pts[first[has], idx[has], 0], pts[first[has], idx[has], 1], "o", mfc="none", mec="k", ms=3, label="start"
        )
        ax.plot(pts[last[has], idx[has], 0], pts[last[has], idx[has], 1], "s", color="k", ms=2.5, label="end")
        ax.autoscale_view()
        fig.colorbar(lines, ax=ax, label="time (s)")
        ax.legend(fontsize="small", loc="upper right")
        ax.set_title(f"{r['scene']}: tip trajectories of {len(sel)} posts\ntop view, displacement x{gain:g}")
        ax.set_xlabel("x (um)")
        ax.set_ylabel("y (um)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.savefig(path, dpi=150)


def _plot_time(r: dict, sel: np.ndarray, path: Path) -> None:
    from matplotlib.figure import Figure

    time = r["time"]
    tip = r["tip"][:, sel]  # (T, P, 3) um
    twist = r["twist"][:, sel]  # (T, P) deg
    magnitude = np.linalg.norm(tip, axis=2)
    fig = Figure(figsize=(7.5, 8.0), layout="constrained")
    ax_mag, ax_xyz, ax_twist = fig.subplots(3, 1, sharex=True)
    for ax in (ax_mag, ax_xyz, ax_twist):
        _shade_lights(ax, r, legend=ax is ax_mag)
    styles = ("-", "--", ":")
    if len(sel) <= MAX_INDIVIDUAL:
        for j, s in enumerate(sel):
            colour = f"C{j % 10}"
            ax_mag.plot(time, magnitude[:, j], "-", color=colour, lw=1.2, label=r["names"][s])
            for c, axis_name in enumerate("xyz"):
                ax_xyz.plot(time, tip[:, j, c], styles[c], color=colour, lw=1.0, label=f"{axis_name}, {r['names'][s]}")
            ax_twist.plot(time, twist[:, j], "-", color=colour, lw=1.2)
    else:
        # Arrays: the median over posts and the band between the smallest and largest value.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames (every post lost)

            def band(ax, v, colour, label):
                ax.fill_between(time, np.nanmin(v, axis=1), np.nanmax(v, axis=1), color=colour, alpha=0.25, lw=0)
                ax.plot(time, np.nanmedian(v, axis=1), "-", color=colour, lw=1.2, label=label)

            band(ax_mag, magnitude, "C0", f"median of {len(sel)} posts (band: min to max)")
            for c, axis_name in enumerate("xyz"):
                band(ax_xyz, tip[:, :, c], f"C{c}", axis_name)
            band(ax_twist, twist, "C3", "twist")
    ax_mag.set_ylabel("|tip displacement| (um)")
    ax_xyz.set_ylabel("tip displacement (um)")
    ax_twist.set_ylabel("twist (deg)")
    ax_twist.set_xlabel("time (s)")
    ax_mag.legend(fontsize="small", loc="best")
    ax_xyz.legend(fontsize="x-small", loc="best", ncol=3 if len(sel) > 1 else 1)
    for ax in (ax_mag, ax_xyz, ax_twist):
        ax.grid(True, lw=0.3, alpha=0.5)
    ax_xyz.set_title(
        "components (x solid, y dashed, z dotted)" if len(sel) <= MAX_INDIVIDUAL else "components", fontsize="small"
    )
    fig.suptitle(
        f"{r['scene']}: tip displacement (um) and twist (deg) vs time (s)\n"
        "twist counter-clockwise seen from +z; shaded: light on"
    )
    fig.savefig(path, dpi=150)


def plot_result(h5_path, out_prefix=None, structures=None) -> list[Path]:
    """Trajectory and time-series figures of a result file; returns the PNG paths.

    ``<prefix>_trajectory.png``: top view (x-y, um) of the tip trajectories, start o, end s; up to
    :data:`MAX_INDIVIDUAL` structures overlaid in their own colours, more drawn as an array view
    (each magnified trajectory at its post's rest centre, coloured by time).
    ``<prefix>_time.png``: |tip| (um), tip components (um) and twist (deg) versus time (s), with
    the light-on intervals of each light shaded. Arrays show the median and the min-max band.
    out_prefix: default the h5 path without its suffix. structures: indices and/or names (default all).
    """
    h5_path = Path(h5_path)
    prefix = Path(out_prefix) if out_prefix is not None else h5_path.with_suffix("")
    prefix.parent.mkdir(parents=True, exist_ok=True)
    r = _read_observables(h5_path)
    if len(r["time"]) == 0:
        raise ValueError(f"{h5_path} holds no frames")
    sel = _select(structures, r["names"])
    paths = [prefix.with_name(prefix.name + "_trajectory.png"), prefix.with_name(prefix.name + "_time.png")]
    _plot_trajectories(r, sel, paths[0])
    _plot_time(r, sel, paths[1])
    return paths


def plot_pattern(h5_path, times_s, out_path) -> Path:
    """Top view of the upward-facing surface quads at the frames nearest ``times_s`` (s), each
    quad drawn at its deformed x-y position (um) and coloured by the cis fraction 1 - n_t of its
    corners (blue trans, yellow cis): the light-written pattern over an array. Returns out_path."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    h5_path, out_path = Path(h5_path), Path(out_path)
    times = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
    if times.size == 0:
        raise ValueError("plot_pattern needs at least one time")
    with h5py.File(h5_path, "r", swmr=True) as f:
        T = frame_count(f)
        if T == 0:
            raise ValueError(f"{h5_path} holds no frames")
        time = np.asarray(f["time"][:T], dtype=np.float64)
        scene = read_attr_str(f.attrs, "name", h5_path.stem) or h5_path.stem
        nodes = np.asarray(f["surface_nodes"][()], dtype=np.int64)
        quads = np.asarray(f["surface_quads"][()], dtype=np.int64)
        rest = np.asarray(f["rest_positions"][()], dtype=np.float64)[nodes]
        frames = np.abs(time[None, :] - times[:, None]).argmin(axis=1)
        unique_frames, where = np.unique(frames, return_inverse=True)
        positions = np.asarray(f["surface_positions"][unique_frames], dtype=np.float64)[where]  # (K, S, 3)
        trans = np.asarray(f["surface_trans_fraction"][unique_frames], dtype=np.float64)[where]  # (K, S)

    # Upward-facing quads at rest: normal (diagonal cross product) within ~45 deg of +z.
    normal = quad_normals(rest, quads)
    up = normal[:, 2] > 0.7 * np.linalg.norm(normal, axis=1)
    quads = quads[up]

    K = len(frames)
    ncols = min(K, 4)
    nrows = -(-K // ncols)
    fig = Figure(figsize=(3.6 * ncols + 1.0, 3.4 * nrows + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False)).ravel()
    cmap, norm = cis_colormap(), Normalize(0.0, 1.0)
    # Common limits over all panels (the axes are shared, so aspect is fixed by the box).
    xy = positions[:, np.unique(quads), :2].reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy):
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = 0.05 * max(float((hi - lo).max()), 1e-6)
        axes[0].set_xlim(lo[0] - pad, hi[0] + pad)
        axes[0].set_ylim(lo[1] - pad, hi[1] + pad)
    for k, ax in enumerate(axes):
        if k >= K:
            ax.set_visible(False)
            continue
        poly = positions[k][quads]  # (Q, 4, 3) um
        cis = 1.0 - trans[k][quads].mean(axis=1)
        keep = np.isfinite(poly).all(axis=(1, 2)) & np.isfinite(cis)
        # Painter's order: lower faces first, so raised tops cover what lies beneath them.
        order = np.argsort(poly[keep][:, :, 2].mean(axis=1), kind="stable")
        faces = PolyCollection(poly[keep][order][:, :, :2], cmap=cmap, norm=norm, edgecolors="none")
        faces.set_array(cis[keep][order])
        ax.add_collection(faces)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"t = {time[frames[k]]:.3g} s", fontsize="small")
        ax.set_xlabel("x (um)")
        ax.set_ylabel("y (um)")
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes[:K].tolist(), label="cis fraction 1 - n_t")
    fig.suptitle(f"{scene}: top surfaces coloured by cis fraction (blue trans, yellow cis)")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=150)
    return out_path


def plot_snapshot(
    h5_path,
    time_s: float,
    out_path,
    max_quads: int = 200_000,
    elevation: float = 22.0,
    azimuth: float = -60.0,
    region=None,
) -> Path:
    """A 3D picture of the deformed surfaces at the frame nearest time_s (s), coloured by cis
    fraction (blue trans, yellow cis), with the light directions drawn as arrows. Quads facing
    away from the viewer are dropped; beyond max_quads the picture keeps every k-th quad.
    region: (x_min, x_max, y_min, y_max) in um, to show only the quads whose rest centroid lies
    inside (a corner of a large array)."""
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    h5_path = Path(h5_path)
    with h5py.File(h5_path, "r", libver="latest", swmr=True) as f:
        T = frame_count(f)
        times = f["time"][:T]
        k = int(np.argmin(np.abs(times - time_s)))
        quads = f["surface_quads"][...]
        points = f["surface_positions"][k].astype(np.float64)
        trans = f["surface_trans_fraction"][k].astype(np.float64)
        directions = f["lights/direction"][...] if "lights/direction" in f else np.zeros((0, 3))
        name = read_attr_str(f.attrs, "name", h5_path.stem)
        rest = f["rest_positions"][...][f["surface_nodes"][...]] if region is not None else None
    if region is not None:
        centroid = rest[quads].mean(axis=1)
        x0, x1, y0, y1 = region
        quads = quads[(centroid[:, 0] >= x0) & (centroid[:, 0] <= x1) & (centroid[:, 1] >= y0) & (centroid[:, 1] <= y1)]
        if len(quads) == 0:
            raise ValueError(f"plot_snapshot: region {tuple(region)} um holds no surface of {h5_path.name}")
    view = np.array(
        [
            np.cos(np.radians(elevation)) * np.cos(np.radians(azimuth)),
            np.cos(np.radians(elevation)) * np.sin(np.radians(azimuth)),
            np.sin(np.radians(elevation)),
        ]
    )
    normal = quad_normals(points, quads)
    keep = np.nonzero(normal @ view > 0)[0]
    if len(keep) > max_quads:
        keep = keep[:: int(np.ceil(len(keep) / max_quads))]
    colours = cis_rgb(trans[quads[keep]].mean(axis=1))
    fig = Figure(figsize=(7, 7), dpi=130)
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # the quads sort among themselves; the light arrows are drawn over them
    ax.add_collection3d(
        Poly3DCollection(points[quads[keep]], facecolors=colours, edgecolors=(0, 0, 0, 0.08), linewidths=0.2)
    )
    shown = points[np.unique(quads)]
    lo, hi = shown.min(axis=0), shown.max(axis=0)
    span = (hi - lo).max()
    centre = 0.5 * (lo + hi)
    for d in directions:  # arrows coming from the light, above the structures, inside the axes
        start = centre - 0.45 * span * d
        start[2] = max(start[2], hi[2] + 0.05 * span)
        ax.quiver(*start, *(0.3 * span * d), color="violet", arrow_length_ratio=0.2, linewidth=1.5, zorder=5)
    for axis, c in zip("xyz", centre):
        getattr(ax, f"set_{axis}lim")(c - span / 2, c + span / 2)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elevation, azim=azimuth)
    ax.set_xlabel("x (um)")
    ax.set_ylabel("y (um)")
    ax.set_zlabel("z (um)")
    ax.set_title(f"{name} at t = {times[k]:.0f} s (blue: trans, yellow: cis; arrows: light)", fontsize=9)
    out_path = Path(out_path)
    fig.savefig(out_path)
    return out_path
