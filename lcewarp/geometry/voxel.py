"""Voxel hexahedral meshes: from occupancy grids to nodes, hexes and boundary quads.

A structure is a boolean occupancy grid of cubic cells (voxels) with an origin and a voxel
size. Cells that share corners share nodes; different structures never share nodes (they are
mechanically independent and may only interact through light). All lengths in micrometres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Corner offsets (i, j, k) of the local hex nodes; see kernels/common.py for the convention.
HEX_CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int64
)

# Outward-oriented (counter-clockwise seen from outside) local node lists of the six faces,
# with the neighbour-cell offset across each face.
HEX_FACES = np.array(
    [[0, 4, 7, 3], [1, 2, 6, 5], [0, 1, 5, 4], [3, 7, 6, 2], [0, 3, 2, 1], [4, 5, 6, 7]], dtype=np.int64
)
FACE_NEIGHBOUR = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], dtype=np.int64)


@dataclass(frozen=True)
class StructureCells:
    """One structure as voxels.

    cells: (nx, ny, nz) bool occupancy; origin: (3,) um, the corner of cell (0, 0, 0);
    voxel: cell edge, um; director: (3,) unit vector in the lab frame (one per structure for now);
    clamp: "base" fixes the nodes on the lowest node layer (z = origin z), "none" fixes nothing,
    "anchor" fixes exactly the nodes within ``anchor_radius`` (um) of ``anchor_point`` ((3,) um, lab
    frame): a free-standing shape held at one point;
    name: label used in messages and results.
    """

    cells: np.ndarray
    origin: np.ndarray
    voxel: float
    director: np.ndarray
    clamp: str = "base"
    name: str = "structure"
    anchor_point: np.ndarray | None = None
    anchor_radius: float = 0.0


def quad_normals(points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(B, 3) normals of quads (B, 4) of node indices into points (N, 3): the cross product of the
    diagonals, twice the area of a planar quad (um^2) along its normal, outward for boundary_quads'
    winding (counter-clockwise seen from outside). Not normalized: callers compare directions."""
    corners = points[quads]
    return np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 1])


@dataclass(frozen=True)
class HexMesh:
    """Host-side (numpy) hex mesh of all structures of a scene. Immutable once built.

    rest_positions (N, 3) float64 um; hexes (E, 8) int32; boundary_quads (B, 4) int32 node indices,
    outward, counter-clockwise seen from outside; boundary_element (B,) int32 owning hex;
    structure_of_node (N,), structure_of_element (E,) int32; node_offsets, element_offsets (S+1,)
    per-structure ranges (structures are stored contiguously); director (E, 3) unit vectors;
    clamped (N,) bool: nodes fixed in all three components; names: structure names.
    """

    rest_positions: np.ndarray
    hexes: np.ndarray
    boundary_quads: np.ndarray
    boundary_element: np.ndarray
    structure_of_node: np.ndarray
    structure_of_element: np.ndarray
    node_offsets: np.ndarray
    element_offsets: np.ndarray
    director: np.ndarray
    clamped: np.ndarray
    voxel_sizes: np.ndarray
    names: tuple[str, ...] = field(default_factory=tuple)

    @property
    def node_count(self) -> int:
        return len(self.rest_positions)

    @property
    def element_count(self) -> int:
        return len(self.hexes)

    @property
    def structure_count(self) -> int:
        return len(self.node_offsets) - 1


def _voxelize(cells: np.ndarray, origin: np.ndarray, voxel: float, grids: dict | None = None):
    """Nodes, hexes and boundary quads of one occupancy grid. grids: the topology of the grids
    voxelized before, by content (the posts of an array share their grid; only the origin differs)."""
    cells = np.asarray(cells, dtype=bool)
    if cells.ndim != 3 or not cells.any():
        raise ValueError("a structure needs a non-empty 3D occupancy grid")
    grids = {} if grids is None else grids
    key = (cells.shape, cells.tobytes())
    if key not in grids:
        grids[key] = _grid_topology(cells)
    hexes, boundary_quads, boundary_element, node_ijk = grids[key]
    positions = np.asarray(origin, dtype=np.float64)[None, :] + voxel * node_ijk.astype(np.float64)
    return positions, hexes, boundary_quads, boundary_element, node_ijk


def _grid_topology(cells: np.ndarray):
    """(hexes, boundary quads, their hexes, node grid indices) of a non-empty occupancy grid."""
    nx, ny, nz = cells.shape
    cell_ijk = np.argwhere(cells)  # (E, 3), C order: x slowest
    corner_ijk = cell_ijk[:, None, :] + HEX_CORNERS[None, :, :]  # (E, 8, 3)
    node_grid_shape = (nx + 1, ny + 1, nz + 1)
    flat = np.ravel_multi_index(corner_ijk.reshape(-1, 3).T, node_grid_shape)
    used, inverse = np.unique(flat, return_inverse=True)
    hexes = inverse.reshape(-1, 8).astype(np.int32)
    node_ijk = np.stack(np.unravel_index(used, node_grid_shape), axis=1)

    # A face is on the boundary where the neighbouring cell is empty or outside the grid.
    padded = np.pad(cells, 1, constant_values=False)
    quads, owners = [], []
    for f in range(6):
        nb = cell_ijk + FACE_NEIGHBOUR[f] + 1
        open_face = ~padded[nb[:, 0], nb[:, 1], nb[:, 2]]
        idx = np.nonzero(open_face)[0]
        quads.append(hexes[idx][:, HEX_FACES[f]])
        owners.append(idx)
    boundary_quads = np.concatenate(quads).astype(np.int32)
    boundary_element = np.concatenate(owners).astype(np.int32)
    return hexes, boundary_quads, boundary_element, node_ijk


def within_anchor(positions: np.ndarray, point, radius: float, voxel: float) -> np.ndarray:
    """Mask of the positions ((N, 3) um) within ``radius`` um of ``point`` (inclusive; the 1e-9
    voxel tolerance keeps nodes that lie exactly on the sphere, as grid nodes often do)."""
    d = np.linalg.norm(np.asarray(positions, dtype=np.float64) - np.asarray(point, dtype=np.float64)[None, :], axis=1)
    return d <= radius + 1e-9 * voxel


def node_grid(cells: np.ndarray) -> np.ndarray:
    """(nx+1, ny+1, nz+1) bool: the grid nodes that are a corner of at least one occupied cell."""
    cells = np.asarray(cells, dtype=bool)
    padded = np.pad(cells, 1, constant_values=False)
    nodes = np.zeros(tuple(n + 1 for n in cells.shape), dtype=bool)
    # Node (i, j, k) touches cells (i-1..i, j-1..j, k-1..k), i.e. padded cells (i..i+1, ...).
    for di, dj, dk in HEX_CORNERS:
        nodes |= padded[di : di + nodes.shape[0], dj : dj + nodes.shape[1], dk : dk + nodes.shape[2]]
    return nodes


def anchored_node_count(cells: np.ndarray, origin, voxel: float, point, radius: float) -> int:
    """How many mesh nodes of an occupancy grid lie within the anchor sphere (what a clamp =
    "anchor" structure fixes); checked before building so that an empty anchor fails early."""
    ijk = np.argwhere(node_grid(cells))
    return int(within_anchor(np.asarray(origin, dtype=np.float64) + voxel * ijk, point, radius, voxel).sum())


def build_hex_mesh(structures: list[StructureCells]) -> HexMesh:
    """Voxelize every structure and stack them into one mesh (structure s owns a contiguous range)."""
    if not structures:
        raise ValueError("a scene needs at least one structure")
    pos, hexes, quads, owners, s_node, s_elem, clamped, director = [], [], [], [], [], [], [], []
    node_offsets, element_offsets = [0], [0]
    grids: dict = {}
    for s, st in enumerate(structures):
        p, h, q, o, ijk = _voxelize(st.cells, st.origin, st.voxel, grids)
        n0, e0 = node_offsets[-1], element_offsets[-1]
        pos.append(p)
        hexes.append(h + n0)
        quads.append(q + n0)
        owners.append(o + e0)
        s_node.append(np.full(len(p), s, dtype=np.int32))
        s_elem.append(np.full(len(h), s, dtype=np.int32))
        if st.clamp == "base":
            clamped.append(ijk[:, 2] == ijk[:, 2].min())
        elif st.clamp == "none":
            clamped.append(np.zeros(len(p), dtype=bool))
        elif st.clamp == "anchor":
            if st.anchor_point is None or not st.anchor_radius > 0:
                raise ValueError(f"structure {st.name!r}: clamp = 'anchor' needs anchor_point and anchor_radius > 0 um")
            fixed = within_anchor(p, st.anchor_point, st.anchor_radius, st.voxel)
            if not fixed.any():
                raise ValueError(
                    f"structure {st.name!r}: no node lies within {st.anchor_radius} um of the anchor point "
                    f"{np.round(np.asarray(st.anchor_point, dtype=float), 3).tolist()} um "
                    "(nothing would hold the structure)"
                )
            clamped.append(fixed)
        else:
            raise ValueError(f"structure {st.name!r}: clamp must be 'base', 'none' or 'anchor', got {st.clamp!r}")
        d = np.asarray(st.director, dtype=np.float64)
        norm = np.linalg.norm(d)
        if not np.isfinite(norm) or norm == 0.0:
            raise ValueError(f"structure {st.name!r}: director must be a non-zero finite vector")
        director.append(np.repeat((d / norm)[None, :], len(h), axis=0))
        node_offsets.append(n0 + len(p))
        element_offsets.append(e0 + len(h))
    return HexMesh(
        rest_positions=np.concatenate(pos),
        hexes=np.concatenate(hexes),
        boundary_quads=np.concatenate(quads),
        boundary_element=np.concatenate(owners),
        structure_of_node=np.concatenate(s_node),
        structure_of_element=np.concatenate(s_elem),
        node_offsets=np.asarray(node_offsets, dtype=np.int64),
        element_offsets=np.asarray(element_offsets, dtype=np.int64),
        director=np.concatenate(director),
        clamped=np.concatenate(clamped),
        voxel_sizes=np.asarray([st.voxel for st in structures], dtype=np.float64),
        names=tuple(st.name for st in structures),
    )


def face_components(cells: np.ndarray) -> tuple[np.ndarray, int]:
    """Label the face-connected pieces of an occupancy grid: (labels (nx, ny, nz) int64, -1 where
    empty, pieces numbered 0..count-1; count). Cells that touch only along an edge or at a corner
    are different pieces: such a joint is a hinge the hex mesh cannot hold (zero stiffness)."""
    cells = np.asarray(cells, dtype=bool)
    n = cells.size
    flat_cells = cells.ravel()
    label = np.where(flat_cells, np.arange(n), n)  # n = "empty"; a piece's label = its smallest cell index
    strides = [cells.shape[1] * cells.shape[2], cells.shape[2], 1]
    ijk = np.stack(np.unravel_index(np.arange(n), cells.shape), axis=1)
    pairs = []
    for axis in range(3):  # face neighbours (+1 along each axis) that are both occupied
        ok = flat_cells & (ijk[:, axis] < cells.shape[axis] - 1)
        a = np.nonzero(ok)[0]
        b = a + strides[axis]
        keep = flat_cells[b]
        pairs.append((a[keep], b[keep]))
    a = np.concatenate([p[0] for p in pairs])
    b = np.concatenate([p[1] for p in pairs])
    occupied = np.nonzero(flat_cells)[0]
    while True:
        # Hook each cell onto the smaller label of its neighbours, then jump pointers to the root.
        low = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new[occupied] = new[new[occupied]]
        while True:
            jumped = new.copy()
            jumped[occupied] = new[new[occupied]]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, label):
            break
        label = new
    roots, numbered = np.unique(label[occupied], return_inverse=True)
    out = np.full(n, -1, dtype=np.int64)
    out[occupied] = numbered
    return out.reshape(cells.shape), len(roots)


def unheld_pieces(
    cells: np.ndarray, origin, voxel: float, clamp: str, anchor_point=None, anchor_radius: float = 0.0
) -> int:
    """How many face-connected pieces of a structure its constraint does not hold rigidly (each
    would be free to move or to turn about a point or a line: a singular stiffness). clamp "base":
    a piece must reach the lowest cell layer; "anchor": at least three non-collinear nodes of the
    piece must lie within anchor_radius um of anchor_point (um); "none": nothing is held."""
    labels, count = face_components(cells)
    if clamp == "none":
        return count
    held = np.zeros(count, dtype=bool)
    if clamp == "base":
        k0 = np.nonzero(np.asarray(cells).any(axis=(0, 1)))[0][0]
        held[np.unique(labels[:, :, k0][labels[:, :, k0] >= 0])] = True
        return int((~held).sum())
    ijk = np.argwhere(labels >= 0)
    corner = ijk[:, None, :] + HEX_CORNERS[None, :, :]  # (E, 8, 3) node indices of every cell
    piece = np.repeat(labels[tuple(ijk.T)], 8)
    corner = corner.reshape(-1, 3)
    fixed = within_anchor(np.asarray(origin, dtype=np.float64) + voxel * corner, anchor_point, anchor_radius, voxel)
    for k in np.unique(piece[fixed]):  # the few pieces touching the anchor
        nodes = np.unique(corner[fixed & (piece == k)], axis=0).astype(np.float64)
        if len(nodes) >= 3:
            spread = np.linalg.svd(nodes - nodes.mean(axis=0), compute_uv=False)
            held[k] = spread[1] > 1e-6  # in node-index units: not all on one line
    return int((~held).sum())


def hold_problem(
    cells: np.ndarray, origin, voxel: float, clamp: str, anchor_point=None, anchor_radius: float = 0.0
) -> str | None:
    """Why the constraint would not hold a structure (a message), or None when it does."""
    if clamp == "anchor" and anchored_node_count(cells, origin, voxel, anchor_point, anchor_radius) == 0:
        return (
            f"no node lies within anchor_radius = {anchor_radius} um of the anchor point "
            f"{np.round(np.asarray(anchor_point, dtype=float), 3).tolist()} um: nothing would hold the structure"
        )
    loose = unheld_pieces(cells, origin, voxel, clamp, anchor_point, anchor_radius)
    if not loose:
        return None
    if clamp == "anchor":
        return (
            f"{loose} face-connected piece(s) of the voxelized structure are not held by the anchor (each needs three "
            f"non-collinear nodes within anchor_radius = {anchor_radius} um; cells touching only along an edge or at "
            f"a corner are separate pieces): use a larger anchor_radius or a finer voxel than {voxel} um"
        )
    return (
        f"{loose} face-connected piece(s) of the voxelized structure do not reach the clamp plane (its lowest cell "
        f"layer) and would float free (cells touching only along an edge or at a corner are separate pieces): use a "
        f"finer voxel than {voxel} um or clamp = 'anchor'"
    )
