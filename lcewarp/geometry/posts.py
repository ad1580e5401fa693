"""Voxelized microposts: square, circular and regular-polygon cross-sections.

A cell belongs to the post when its centre lies inside the cross-section (strictly, with a
small tolerance, so a 30 um square at 3 um voxels is exactly 10 x 10 cells). The grid of
round(width / voxel) cells per side is centred on the post axis, so cell boundaries coincide
with the faces of a square post whose edge is a multiple of the voxel.
"""

from __future__ import annotations

import numpy as np

SHAPES = ("square", "circle", "polygon")


def director_from_angles(theta_deg: float, phi_deg: float) -> np.ndarray:
    """Unit director from its polar angle theta from +z and azimuth phi from +x (degrees).

    phi = 90 tilts the director into the yz plane, as in the study's oblique posts.
    """
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _inside(shape: str, size: float, sides: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    eps = 1e-9 * size
    if shape == "square":
        return (np.abs(x) < size / 2 - eps) & (np.abs(y) < size / 2 - eps)
    if shape == "circle":
        return x * x + y * y < (size / 2 - eps) ** 2
    if shape == "polygon":
        # Regular polygon with circumscribed diameter `size`, one vertex on +y; inside = on the
        # inner side of every edge (distance to the centre along each edge normal < apothem).
        r = size / 2
        apothem = r * np.cos(np.pi / sides)
        inside = np.ones_like(x, dtype=bool)
        for k in range(sides):
            ang = np.pi / 2 + (2 * k + 1) * np.pi / sides  # edge normal direction
            inside &= x * np.cos(ang) + y * np.sin(ang) < apothem - eps
        return inside
    raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")


def post_cells(
    shape: str,
    size: float,
    height: float,
    voxel: float,
    center: tuple[float, float] = (0.0, 0.0),
    sides: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy grid and origin of a vertical post standing on z = 0.

    shape: square (edge = size) | circle (diameter = size) | polygon (``sides`` >= 3, diameter of
    the circumscribed circle = size); size, height, voxel in um; center: base centre (x, y) um.
    Returns (cells (nx, ny, nz) bool, origin (3,) um).
    """
    if voxel <= 0 or size <= 0 or height <= 0:
        raise ValueError("size, height and voxel must be positive")
    if voxel > size:
        raise ValueError(f"voxel {voxel} um is too coarse for a {shape} post of size {size} um (voxel <= size)")
    if shape == "polygon" and sides < 3:
        raise ValueError("a polygon post needs sides >= 3")
    n = max(1, int(round(size / voxel)))
    nz = max(1, int(round(height / voxel)))
    centres = (np.arange(n) - (n - 1) / 2.0) * voxel
    xx, yy = np.meshgrid(centres, centres, indexing="ij")
    section = _inside(shape, size, sides, xx, yy)
    if not section.any():
        raise ValueError(f"voxel {voxel} um is too coarse for a {shape} post of size {size} um")
    cells = np.repeat(section[:, :, None], nz, axis=2)
    origin = np.array([center[0] - n * voxel / 2.0, center[1] - n * voxel / 2.0, 0.0])
    return cells, origin


def post_structure(
    shape: str = "square",
    size: float = 30.0,
    height: float = 150.0,
    voxel: float = 3.0,
    theta: float = 0.0,
    phi: float = 0.0,
    center: tuple[float, float] = (0.0, 0.0),
    sides: int = 0,
    name: str = "post",
):
    """A clamped-base post as a :class:`StructureCells` (director from theta, phi in degrees)."""
    from .voxel import StructureCells

    cells, origin = post_cells(shape, size, height, voxel, center, sides)
    return StructureCells(cells, origin, voxel, director_from_angles(theta, phi), clamp="base", name=name)
