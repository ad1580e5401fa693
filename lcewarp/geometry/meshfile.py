"""Structures from triangle-mesh files (STL, OBJ, PLY, ... via trimesh), voxelized into hexes.

The file's surface must be closed (watertight): the voxelization asks, for every cell centre,
whether it lies inside, and only a closed surface has an inside. Placement, in this order:

1. ``scale``: file units -> um (a number, or one factor per axis);
2. ``rotate``: (rx, ry, rz) deg, about the file's x, then y, then z axis (through the file origin);
3. ``placement = "base"``: the bounding box's xy centre moved to ``center`` (x, y) um and its
   lowest point to z = 0 (the substrate); ``placement = "file"``: the file's coordinates kept,
   shifted by (center x, center y, 0).

Voxelization: cubic cells of edge ``voxel`` um on a grid centred on the bounding box in x and y
and starting at its lowest point in z (so the lowest cell layer is the clamp plane), n =
ceil(extent / voxel) cells per axis; a cell belongs to the structure when its centre is inside
the surface (winding number of a vertical ray through the cell centres, so a box of 30 x 30 x 150
um at 3 um voxels gives the same 10 x 10 x 50 cells as the built-in square post). The rays are
shifted by ~1e-6 voxel off the grid so that they never run exactly through a mesh edge or vertex
(cell centres on a face's diagonal would otherwise be counted twice).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

# Ray offsets off the cell-centre grid, in voxels: irrational ratios, far below any feature.
_RAY_SHIFT = np.array([1.0e-6 * np.sqrt(2.0), 1.0e-6 * np.sqrt(3.0)])


def _rotation_xyz(degrees) -> np.ndarray:
    rx, ry, rz = np.radians(np.asarray(degrees, dtype=np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx  # x first, then y, then z


def load_mesh(path, scale=1.0, rotate=(0.0, 0.0, 0.0), center=(0.0, 0.0), placement: str = "base"):
    """The closed triangle mesh of a file, scaled (to um), rotated and placed (see the module).

    Returns a ``trimesh.Trimesh`` with outward-oriented faces. Raises ValueError for a missing or
    unreadable file, an empty mesh or an open (non-watertight) surface.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"mesh file {str(path)!r} does not exist")
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ValueError(f"mesh file {str(path)!r} cannot be read as a triangle mesh: {err}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {str(path)!r} holds no triangles")
    if not mesh.is_watertight:
        open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))
        raise ValueError(
            f"mesh file {str(path)!r} is not watertight: {open_edges} edge(s) bound a single triangle (holes) or "
            "edges are shared by more than two; a closed surface is needed to tell inside from outside "
            "(repair it, e.g. trimesh.repair.fill_holes, or close it in a CAD tool)"
        )
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"scale must be positive, got {np.asarray(scale).tolist()}")
    vertices = (np.asarray(mesh.vertices, dtype=np.float64) * s) @ _rotation_xyz(rotate).T
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces), process=False)
    if mesh.volume < 0:  # inside-out file (or a mirroring scale): make the normals point outwards
        mesh.invert()
    lo, hi = mesh.bounds
    if placement == "base":
        shift = np.array([center[0] - 0.5 * (lo[0] + hi[0]), center[1] - 0.5 * (lo[1] + hi[1]), -lo[2]])
    elif placement == "file":
        shift = np.array([center[0], center[1], 0.0])
    else:
        raise ValueError(f"placement must be 'base' or 'file', got {placement!r}")
    mesh.apply_translation(shift)
    return mesh


def _inside_cells(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, voxel: float, shape) -> np.ndarray:
    """(nx, ny, nz) bool: winding number > 0 at every cell centre, from vertical rays (+z)."""
    nx, ny, nz = shape
    tri = vertices[faces]  # (F, 3, 3)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    # Vertical faces project to segments: a vertical ray never crosses them.
    keep = np.abs(area2) > 1e-12 * voxel * voxel
    a, b, c, area2 = a[keep], b[keep], c[keep], area2[keep]
    # Ray (column) xy positions: cell centres shifted off the grid.
    gx0 = origin[0] + (0.5 + _RAY_SHIFT[0]) * voxel
    gy0 = origin[1] + (0.5 + _RAY_SHIFT[1]) * voxel
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    i0 = np.clip(np.ceil((lo[:, 0] - gx0) / voxel), 0, nx).astype(np.int64)
    i1 = np.clip(np.floor((hi[:, 0] - gx0) / voxel), -1, nx - 1).astype(np.int64)
    j0 = np.clip(np.ceil((lo[:, 1] - gy0) / voxel), 0, ny).astype(np.int64)
    j1 = np.clip(np.floor((hi[:, 1] - gy0) / voxel), -1, ny - 1).astype(np.int64)
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    count = ni * nj
    winding = np.zeros((nx * ny, nz + 1), dtype=np.int64)
    # Chunks of triangles keep the (triangle, column) candidate pairs to a few million.
    chunk = 4_000_000
    cum = np.cumsum(count)
    start = 0
    while start < len(count):
        done = int(cum[start - 1]) if start else 0
        stop = max(start + 1, int(np.searchsorted(cum, done + chunk, side="right")))
        sl = slice(start, stop)
        t = np.repeat(np.arange(start, stop), count[sl])
        first = np.repeat(np.cumsum(count[sl]) - count[sl], count[sl])
        local = np.arange(len(t)) - first
        ci = i0[t] + local // np.maximum(nj[t], 1)
        cj = j0[t] + local % np.maximum(nj[t], 1)
        px, py = gx0 + ci * voxel, gy0 + cj * voxel
        ta, tb, tc, A = a[t], b[t], c[t], area2[t]
        # Edge functions: each is A times the barycentric weight of the opposite vertex.
        wa = (tc[:, 0] - tb[:, 0]) * (py - tb[:, 1]) - (tc[:, 1] - tb[:, 1]) * (px - tb[:, 0])
        wb = (ta[:, 0] - tc[:, 0]) * (py - tc[:, 1]) - (ta[:, 1] - tc[:, 1]) * (px - tc[:, 0])
        wc = (tb[:, 0] - ta[:, 0]) * (py - ta[:, 1]) - (tb[:, 1] - ta[:, 1]) * (px - ta[:, 0])
        sign = np.sign(A)
        hit = (wa * sign > 0) & (wb * sign > 0) & (wc * sign > 0)
        z = (wa * ta[:, 2] + wb * tb[:, 2] + wc * tc[:, 2])[hit] / A[hit]
        column = (ci * ny + cj)[hit]
        # The ray upwards from a cell centre leaves the solid through faces facing up (+1) and
        # enters through faces facing down (-1); the sum over crossings above it is 1 inside.
        below = np.clip(np.ceil((z - origin[2]) / voxel - 0.5), 0, nz).astype(np.int64)  # centres under z
        s = sign[hit].astype(np.int64)
        np.add.at(winding, (column, np.zeros_like(column)), s)
        np.add.at(winding, (column, below), -s)
        start = stop
    inside = np.cumsum(winding, axis=1)[:, :nz] > 0
    return inside.reshape(nx, ny, nz)


def voxelize_mesh(mesh, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """(cells (nx, ny, nz) bool, origin (3,) um) of a placed closed mesh (see the module).

    Raises ValueError when the mesh is thinner than a voxel along some axis or no cell centre
    falls inside it.
    """
    if not voxel > 0:
        raise ValueError("voxel must be positive (um)")
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    extent = hi - lo
    if np.any(extent < voxel):
        raise ValueError(
            f"the mesh ({np.round(extent, 3).tolist()} um) is smaller than a voxel ({voxel} um) along "
            f"{', '.join('xyz'[k] for k in np.nonzero(extent < voxel)[0])}: use a larger scale or a smaller voxel"
        )
    n = np.maximum(1, np.ceil(extent / voxel - 1e-9)).astype(np.int64)
    origin = np.array([0.5 * (lo[0] + hi[0]) - 0.5 * n[0] * voxel, 0.5 * (lo[1] + hi[1]) - 0.5 * n[1] * voxel, lo[2]])
    cells = _inside_cells(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), origin, voxel, tuple(n)
    )
    if not cells.any():
        raise ValueError(f"no voxel centre ({voxel} um) lies inside the mesh: it is too thin for this voxel size")
    return cells, origin


@functools.lru_cache(maxsize=16)
def _cached_cells(path: str, mtime_ns: int, size: int, scale, rotate, center, placement, voxel):
    mesh = load_mesh(path, scale, rotate, center, placement)
    cells, origin = voxelize_mesh(mesh, voxel)
    cells.flags.writeable = False
    origin.flags.writeable = False
    return cells, origin, np.asarray(mesh.bounds).copy()


def mesh_cells(path, voxel: float, scale=1.0, rotate=(0.0, 0.0, 0.0), center=(0.0, 0.0), placement: str = "base"):
    """(cells, origin, bounds (2, 3) um) of a mesh file, loaded, placed and voxelized; cached on
    the file's path, modification time and the placement, so that validating and then building a
    scene reads it once. The arrays are read-only."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"mesh file {str(p)!r} does not exist")
    st = p.stat()
    s = tuple(float(v) for v in np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)))
    return _cached_cells(
        str(p.resolve()),
        st.st_mtime_ns,
        st.st_size,
        s,
        tuple(float(v) for v in rotate),
        (float(center[0]), float(center[1])),
        placement,
        float(voxel),
    )


def mesh_structure(
    path,
    voxel: float,
    director,
    scale=1.0,
    rotate=(0.0, 0.0, 0.0),
    center=(0.0, 0.0),
    placement: str = "base",
    clamp: str = "base",
    anchor=None,
    anchor_radius: float = 0.0,
    name: str = "mesh",
):
    """A :class:`StructureCells` from a mesh file. clamp: "base" (lowest node layer), "none" or
    "anchor" (nodes within anchor_radius um of the lab point ``anchor`` (3,) um)."""
    from .voxel import StructureCells, hold_problem

    cells, origin, _ = mesh_cells(path, voxel, scale, rotate, center, placement)
    point = None if clamp != "anchor" else np.asarray(anchor, dtype=np.float64)
    problem = hold_problem(cells, origin, voxel, clamp, point, anchor_radius)
    if problem:
        raise ValueError(f"{name}: {problem}")
    return StructureCells(
        np.array(cells),
        np.array(origin),
        voxel,
        np.asarray(director, dtype=np.float64),
        clamp=clamp,
        name=name,
        anchor_point=point,
        anchor_radius=float(anchor_radius),
    )
