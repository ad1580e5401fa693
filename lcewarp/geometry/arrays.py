"""Layouts of post arrays: the base centres of every post, in the order results store them.

Every generator returns a :class:`Layout`: the (x, y) base centres in um of all lattice sites,
their lattice labels (row, col) or (ring, k), and the lattice index of each site. Lattice
indices run 0..n-1 in the documented order (row-major for square arrays, along the axis for
strings, ring by ring for radial arrays, file order for custom lists); ``missing`` removes sites
(defects) but never renumbers the others, so post 17 of a 20 x 20 array is the same post
whether or not post 3 is missing. The HDF5 ``tip`` / ``twist`` columns follow this order with
the missing posts left out, and the result stores each post's rest centre.

Conventions (lengths um, angles deg):

- ``string``: ``count`` posts ``spacing`` apart on an axis at ``angle`` from +x, the string's
  midpoint at ``center``; post 0 is the first along the axis (lowest coordinate along it).
- ``gradient``: a string whose gaps grow linearly from ``spacing`` (between posts 0 and 1) to
  ``spacing_end`` (between the last two posts); midpoint (between the end posts) at ``center``.
- ``square``: ``rows`` x ``cols`` posts, ``spacing`` apart, centred on ``center``; columns run
  along the lattice axis at ``angle`` from +x (default: x), rows along the perpendicular (y);
  post (row, col) has index row * cols + col, row 0 and col 0 at the lowest y and x.
- ``radial``: optionally a post at ``center`` (ring 0), then ``rings`` rings of radius
  k * ``spacing`` (k = 1..rings); ring k holds ``per_ring`` posts (an int for every ring or a list,
  one per ring) or, by default, round(2 pi r_k / ``arc_spacing``) posts (arc_spacing defaults to
  spacing, which keeps the density nearly uniform). Within a ring posts are equally spaced
  counter-clockwise (seen from +z) from the ring's first post at ``angle`` from +x.
- ``custom``: an explicit list of centres (or a CSV file of x, y in um), offset by ``center``.

Only the base centres are laid out here; the cross-section of each post stays aligned with the
voxel grid (a square post of a lattice at angle 30 deg is not rotated), because the voxel mesh is
axis-aligned.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

LAYOUTS = ("string", "square", "radial", "gradient", "custom")


@dataclass(frozen=True)
class Layout:
    """Lattice sites of an array.

    centers: (n, 2) um base centres; index: (n,) int lattice indices (0..n-1 before defects are
    removed, increasing); labels: (n, 2) int (row, col) for square, (ring, k) for radial, (0, i)
    otherwise; kind: the layout name.
    """

    centers: np.ndarray
    index: np.ndarray
    labels: np.ndarray
    kind: str

    def __len__(self) -> int:
        return len(self.index)


def _rotate(xy: np.ndarray, angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return xy @ rot.T


def _layout(centers, labels, kind, center) -> Layout:
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2) + np.asarray(center, dtype=np.float64)[None, :]
    labels = np.asarray(labels, dtype=np.int64).reshape(-1, 2)
    return Layout(centers, np.arange(len(centers), dtype=np.int64), labels, kind)


def string_layout(count: int, spacing: float, angle: float = 0.0, center=(0.0, 0.0)) -> Layout:
    """``count`` posts ``spacing`` um apart along an axis at ``angle`` deg from +x, midpoint at center."""
    if count < 1 or not spacing > 0:
        raise ValueError(f"a string needs count >= 1 and spacing > 0 um (got {count}, {spacing})")
    s = (np.arange(count) - (count - 1) / 2.0) * spacing
    xy = _rotate(np.stack([s, np.zeros(count)], axis=1), angle)
    return _layout(xy, np.stack([np.zeros(count), np.arange(count)], axis=1), "string", center)


def gradient_layout(count: int, spacing: float, spacing_end: float, angle: float = 0.0, center=(0.0, 0.0)) -> Layout:
    """A string whose gaps grow linearly from ``spacing`` to ``spacing_end`` (um) along the axis."""
    if count < 2 or not (spacing > 0 and spacing_end > 0):
        raise ValueError(
            f"a gradient string needs count >= 2 and positive spacings (got {count}, {spacing}, {spacing_end})"
        )
    gaps = np.linspace(spacing, spacing_end, count - 1)
    s = np.concatenate([[0.0], np.cumsum(gaps)])
    s -= 0.5 * s[-1]
    xy = _rotate(np.stack([s, np.zeros(count)], axis=1), angle)
    return _layout(xy, np.stack([np.zeros(count), np.arange(count)], axis=1), "gradient", center)


def square_layout(rows: int, cols: int, spacing: float, angle: float = 0.0, center=(0.0, 0.0)) -> Layout:
    """rows x cols posts ``spacing`` um apart, numbered row-major (index = row * cols + col)."""
    if rows < 1 or cols < 1 or not spacing > 0:
        raise ValueError(f"a square array needs rows, cols >= 1 and spacing > 0 um (got {rows}, {cols}, {spacing})")
    r, c = np.divmod(np.arange(rows * cols), cols)
    xy = np.stack([(c - (cols - 1) / 2.0) * spacing, (r - (rows - 1) / 2.0) * spacing], axis=1)
    return _layout(_rotate(xy, angle), np.stack([r, c], axis=1), "square", center)


def ring_counts(rings: int, spacing: float, per_ring=None, arc_spacing: float | None = None) -> np.ndarray:
    """Posts on rings 1..rings (radius k * spacing um): per_ring (int or one per ring) or
    round(2 pi r_k / arc_spacing), at least 1."""
    if per_ring is not None:
        counts = np.asarray(per_ring, dtype=np.int64)
        if counts.ndim == 0:  # one count for every ring
            counts = np.full(rings, int(counts), dtype=np.int64)
        if len(counts) != rings:
            raise ValueError(f"per_ring lists {len(counts)} rings, but rings = {rings}")
    else:
        arc = spacing if arc_spacing is None else arc_spacing
        radii = spacing * np.arange(1, rings + 1)
        counts = np.maximum(1, np.rint(2.0 * np.pi * radii / arc)).astype(np.int64)
    if np.any(counts < 1):
        raise ValueError("every ring needs at least one post")
    return counts


def radial_layout(
    rings: int,
    spacing: float,
    per_ring=None,
    arc_spacing: float | None = None,
    center_post: bool = True,
    angle: float = 0.0,
    center=(0.0, 0.0),
) -> Layout:
    """Rings of posts around ``center``: ring k (1..rings) at radius k * spacing um (see module)."""
    if rings < 0 or not spacing > 0 or (rings == 0 and not center_post):
        raise ValueError(
            f"a radial array needs rings >= 1 (or a centre post) and spacing > 0 um (got {rings}, {spacing})"
        )
    counts = ring_counts(rings, spacing, per_ring, arc_spacing) if rings else np.zeros(0, dtype=np.int64)
    ring = np.repeat(np.arange(1, rings + 1), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.arange(len(ring)) - start
    phase = np.radians(angle) + 2.0 * np.pi * k / counts[ring - 1] if len(ring) else np.zeros(0)
    radius = spacing * ring
    xy = np.stack([radius * np.cos(phase), radius * np.sin(phase)], axis=1)
    labels = np.stack([ring, k], axis=1)
    if center_post:
        xy = np.concatenate([np.zeros((1, 2)), xy])
        labels = np.concatenate([np.zeros((1, 2), dtype=np.int64), labels])
    return _layout(xy, labels, "radial", center)


def read_centers_csv(path) -> np.ndarray:
    """(n, 2) um post centres from a CSV file of x, y columns (one post a line; an optional
    header line and '#' comments are skipped; further columns are ignored)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"centres file {str(path)!r} does not exist")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [f.strip() for f in text.replace(";", ",").split(",")]
        try:
            x, y = float(fields[0]), float(fields[1])
        except (ValueError, IndexError):
            if not rows and number == 1:
                continue  # a header line such as "x_um, y_um"
            raise ValueError(f"{path}:{number}: expected two numbers x, y (um), got {line.strip()!r}") from None
        rows.append((x, y))
    if not rows:
        raise ValueError(f"centres file {str(path)!r} lists no post")
    xy = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(xy)):
        raise ValueError(f"centres file {str(path)!r} holds a non-finite coordinate")
    return xy


def custom_layout(centers, center=(0.0, 0.0)) -> Layout:
    """Posts at the given (n, 2) centres (um), offset by ``center``, numbered in the given order."""
    xy = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        raise ValueError("a custom layout needs at least one centre")
    return _layout(xy, np.stack([np.zeros(len(xy)), np.arange(len(xy))], axis=1), "custom", center)


def site_indices(layout: Layout, sites, what: str = "missing") -> np.ndarray:
    """Lattice indices of ``sites``: ints are lattice indices, pairs are labels ((row, col) of a
    square array, (ring, k) of a radial one). Raises ValueError naming the first unknown site."""
    sites = list(sites)
    if not sites:
        return np.zeros(0, dtype=np.int64)
    n = len(layout.labels)
    out = np.empty(len(sites), dtype=np.int64)
    pairs = [j for j, s in enumerate(sites) if not np.isscalar(s)]
    singles = [j for j, s in enumerate(sites) if np.isscalar(s)]
    for j in singles:  # a handful of user-listed entries, not a per-node loop
        if not 0 <= int(sites[j]) < n:
            raise ValueError(f"{what}[{j}] = {sites[j]}: index outside 0..{n - 1}")
        out[j] = int(sites[j])
    if pairs:
        if layout.kind not in ("square", "radial"):
            raise ValueError(
                f"{what}[{pairs[0]}] = {list(sites[pairs[0]])}: (row, col) pairs are only for square "
                f"and radial layouts; use post indices for a {layout.kind} layout"
            )
        want = np.asarray([sites[j] for j in pairs], dtype=np.int64).reshape(-1, 2)
        # Labels are unique and sorted lexicographically in lattice order: search them.
        key = layout.labels[:, 0] * (layout.labels[:, 1].max() + 1) + layout.labels[:, 1]
        wkey = want[:, 0] * (layout.labels[:, 1].max() + 1) + want[:, 1]
        pos = np.clip(np.searchsorted(key, wkey), 0, n - 1)
        bad = (key[pos] != wkey) | (want[:, 1] > layout.labels[:, 1].max()) | (want < 0).any(axis=1)
        if bad.any():
            j = pairs[int(np.argmax(bad))]
            name = "(row, col)" if layout.kind == "square" else "(ring, k)"
            raise ValueError(
                f"{what}[{j}] = {list(sites[j])}: no post {name} = {tuple(int(v) for v in sites[j])} in this layout"
            )
        out[pairs] = pos
    return out


def remove_missing(layout: Layout, missing) -> Layout:
    """The layout without the listed sites (indices or labels); the others keep their indices."""
    gone = site_indices(layout, missing, "missing")
    keep = np.ones(len(layout.index), dtype=bool)
    keep[gone] = False
    if not keep.any():
        raise ValueError("missing removes every post of the array")
    return Layout(layout.centers[keep], layout.index[keep], layout.labels[keep], layout.kind)


def make_layout(kind: str, **p) -> Layout:
    """Dispatch on the layout name with the scene's keys (see the module docstring)."""
    center = p.get("center", (0.0, 0.0))
    angle = p.get("angle", 0.0) or 0.0
    if kind == "string":
        return string_layout(p["count"], p["spacing"], angle, center)
    if kind == "gradient":
        return gradient_layout(p["count"], p["spacing"], p["spacing_end"], angle, center)
    if kind == "square":
        return square_layout(p["rows"], p["cols"], p["spacing"], angle, center)
    if kind == "radial":
        return radial_layout(
            p["rings"], p["spacing"], p.get("per_ring"), p.get("arc_spacing"), p.get("center_post", True), angle, center
        )
    if kind == "custom":
        xy = p.get("centers")
        if xy is None:
            xy = read_centers_csv(p["file"])
        return custom_layout(xy, center)
    raise ValueError(f"layout must be one of {LAYOUTS}, got {kind!r}")


def expand_array(layout: Layout, missing, template: dict, overrides=()) -> tuple[Layout, list[dict]]:
    """The posts of an array: (layout without the missing sites, one parameter dict per post).

    template: the post keys shared by every post (shape, size, height, director, ...);
    overrides: (site, dict) pairs, site a lattice index or label as in ``missing``; the dict's
    keys replace the template's for that post. An override of a missing post is an error (it
    would silently do nothing).
    """
    sites = [s for s, _ in overrides]
    where = site_indices(layout, sites, "overrides")
    kept = remove_missing(layout, missing)
    gone = np.setdiff1d(layout.index, kept.index)
    clash = np.isin(where, gone)
    if clash.any():
        j = int(np.argmax(clash))
        raise ValueError(f"overrides[{j}]: post {int(where[j])} is listed in missing")
    params = [dict(template) for _ in range(len(kept))]
    slot = np.searchsorted(kept.index, where)
    for (_, changes), s in zip(overrides, slot):  # one entry per user-listed override
        params[int(s)].update(changes)
    return kept, params


def overlapping_boxes(boxes) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j) of axis-aligned boxes (n, 4) = (xmin, xmax, ymin, ymax) um whose
    interiors overlap (touching boxes do not). Sort and sweep along the axis over which the boxes
    spread most, then compare the other axis: O(n log n + pairs) for the arrays of a scene."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    n = len(b)
    if n < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    along_x = np.ptp(b[:, 0] + b[:, 1]) >= np.ptp(b[:, 2] + b[:, 3])
    lo, hi, other_lo, other_hi = (
        (b[:, 0], b[:, 1], b[:, 2], b[:, 3]) if along_x else (b[:, 2], b[:, 3], b[:, 0], b[:, 1])
    )
    order = np.argsort(lo, kind="stable")
    sorted_lo = lo[order]
    # Box at sorted position p overlaps, along the sweep axis, the later boxes starting before it ends.
    end = np.searchsorted(sorted_lo, hi[order], side="left")
    count = np.maximum(end - np.arange(1, n + 1), 0)
    p = np.repeat(np.arange(n), count)
    q = p + 1 + (np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count))
    a, c = order[p], order[q]
    keep = (other_lo[a] < other_hi[c]) & (other_lo[c] < other_hi[a])
    a, c = a[keep], c[keep]
    return np.minimum(a, c), np.maximum(a, c)
