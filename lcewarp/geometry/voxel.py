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
    clamp: "base" fixes the nodes on the lowest node layer (z = origin z), "none" fixes nothing;
    name: label used in messages and results.
    """

    cells: np.ndarray
    origin: np.ndarray
    voxel: float
    director: np.ndarray
    clamp: str = "base"
    name: str = "structure"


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


def _voxelize(cells: np.ndarray, origin: np.ndarray, voxel: float):
    """Nodes, hexes and boundary quads of one occupancy grid."""
    cells = np.asarray(cells, dtype=bool)
    if cells.ndim != 3 or not cells.any():
        raise ValueError("a structure needs a non-empty 3D occupancy grid")
    nx, ny, nz = cells.shape
    cell_ijk = np.argwhere(cells)  # (E, 3), C order: x slowest
    corner_ijk = cell_ijk[:, None, :] + HEX_CORNERS[None, :, :]  # (E, 8, 3)
    node_grid_shape = (nx + 1, ny + 1, nz + 1)
    flat = np.ravel_multi_index(corner_ijk.reshape(-1, 3).T, node_grid_shape)
    used, inverse = np.unique(flat, return_inverse=True)
    hexes = inverse.reshape(-1, 8).astype(np.int32)
    node_ijk = np.stack(np.unravel_index(used, node_grid_shape), axis=1)
    positions = np.asarray(origin, dtype=np.float64)[None, :] + voxel * node_ijk.astype(np.float64)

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
    return positions, hexes, boundary_quads, boundary_element, node_ijk


def build_hex_mesh(structures: list[StructureCells]) -> HexMesh:
    """Voxelize every structure and stack them into one mesh (structure s owns a contiguous range)."""
    if not structures:
        raise ValueError("a scene needs at least one structure")
    pos, hexes, quads, owners, s_node, s_elem, clamped, director = [], [], [], [], [], [], [], []
    node_offsets, element_offsets = [0], [0]
    for s, st in enumerate(structures):
        p, h, q, o, ijk = _voxelize(st.cells, st.origin, st.voxel)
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
        else:
            raise ValueError(f"structure {st.name!r}: clamp must be 'base' or 'none', got {st.clamp!r}")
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
