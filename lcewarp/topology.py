"""Mesh topology tables built once per model (numpy): face neighbours, node-to-element lists,
stiffness sparsity. Structures share no nodes, so every table is computed per structure and
offset; identical structures (the posts of an array) are computed once.
"""

from __future__ import annotations

import numpy as np

from lcewarp.geometry.voxel import HEX_FACES, HexMesh


def per_structure(mesh: HexMesh, build, element_data=None):
    """[(structure index, node offset, element offset, build(local_hexes, node_count))] with one
    call of ``build`` per distinct structure topology. element_data: an (E, ...) array whose
    slice of each structure is part of what makes it distinct and goes to ``build`` third."""
    cache: dict = {}
    out = []
    for s in range(mesh.structure_count):
        n0, n1 = int(mesh.node_offsets[s]), int(mesh.node_offsets[s + 1])
        e0, e1 = int(mesh.element_offsets[s]), int(mesh.element_offsets[s + 1])
        local = mesh.hexes[e0:e1] - n0
        extra = () if element_data is None else (element_data[e0:e1],)
        key = (n1 - n0, local.shape, hash(local.tobytes()), *(hash(x.tobytes()) for x in extra))
        if key not in cache:
            cache[key] = build(local, n1 - n0, *extra)
        out.append((s, n0, e0, cache[key]))
    return out


def _face_neighbors(hexes: np.ndarray, node_count: int) -> np.ndarray:
    """(E, 6) index of the hex across each face (order of HEX_FACES), -1 on the boundary."""
    E = len(hexes)
    faces = np.sort(hexes[:, HEX_FACES].reshape(E * 6, 4), axis=1).astype(np.int64)
    keys = ((faces[:, 0] * node_count + faces[:, 1]) * node_count + faces[:, 2]) * node_count + faces[:, 3]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    neighbors = np.full(E * 6, -1, dtype=np.int64)
    same = np.nonzero(sorted_keys[1:] == sorted_keys[:-1])[0]
    a, b = order[same], order[same + 1]
    neighbors[a] = b // 6
    neighbors[b] = a // 6
    return neighbors.reshape(E, 6)


def face_neighbors(mesh: HexMesh) -> np.ndarray:
    out = np.empty((mesh.element_count, 6), dtype=np.int32)
    for _, _, e0, local in per_structure(mesh, _face_neighbors):
        out[e0 : e0 + len(local)] = np.where(local >= 0, local + e0, -1)
    return out


def _node_elements(hexes: np.ndarray, node_count: int):
    flat_nodes = hexes.reshape(-1)
    order = np.argsort(flat_nodes, kind="stable")
    offsets = np.searchsorted(flat_nodes[order], np.arange(node_count + 1))
    return offsets, order // 8, order % 8


def node_elements(mesh: HexMesh):
    """CSR of the hexes around each node: offsets (N+1,), elements, local corner index; int32."""
    offsets, elements, corners = [np.zeros(1, dtype=np.int64)], [], []
    total = 0
    for _, _, e0, (off, el, co) in per_structure(mesh, _node_elements):
        offsets.append(off[1:] + total)
        elements.append(el + e0)
        corners.append(co)
        total += len(el)
    return (
        np.concatenate(offsets).astype(np.int32),
        np.concatenate(elements).astype(np.int32),
        np.concatenate(corners).astype(np.int32),
    )


def _block_sparsity(hexes: np.ndarray, node_count: int):
    E = len(hexes)
    rows = np.repeat(hexes, 8, axis=1).reshape(-1).astype(np.int64)
    cols = np.tile(hexes, (1, 8)).reshape(-1).astype(np.int64)
    unique_keys, inverse = np.unique(rows * node_count + cols, return_inverse=True)
    columns = unique_keys % node_count
    row_offsets = np.searchsorted(unique_keys // node_count, np.arange(node_count + 1))
    diag_index = np.searchsorted(unique_keys, np.arange(node_count, dtype=np.int64) * (node_count + 1))
    return row_offsets, columns, inverse.reshape(E, 64), diag_index


def block_sparsity(mesh: HexMesh):
    """Pattern of 3x3 blocks coupling nodes that share an element (block diagonal by structure),
    stored slot-major (ELLPACK): block s of row i lives at index s * N + i, so the threads of a
    warp, one per row, read consecutive blocks at every slot (coalesced on a GPU); the columns of
    a row ascend with s.

    Returns row_length (N,), columns (W * N,) with W the longest row (27 on a voxel lattice; a
    padding slot holds its own row and is never written), element_blocks (E, 64) with the block
    index of (local a, local b) at 8 a + b, and diag_index (N,) the block index of (i, i). All int32.

    Each distinct structure topology is worked out once in its own numbering, as slot tables
    that a structure's node and element ranges take whole: an array of 400 identical posts costs
    one post and the copies.
    """
    N, E = mesh.node_count, mesh.element_count
    placed = per_structure(mesh, _block_sparsity)  # identical structures share one pattern object
    patterns = {id(p): p for *_, p in placed}
    width = max((int(np.diff(p[0]).max()) for p in patterns.values() if len(p[0]) > 1), default=0)
    if width * N >= 2**31:
        raise ValueError(f"a mesh of {N:,} nodes has more stiffness blocks than int32 indices reach")
    tables = {key: _slot_tables(*p, width, N) for key, p in patterns.items()}
    row_length = np.empty(N, dtype=np.int32)
    columns = np.empty((width, N), dtype=np.int32)
    element_blocks = np.empty((E, 64), dtype=np.int32)
    diag_index = np.empty(N, dtype=np.int32)
    for _, n0, e0, p in placed:
        lengths, by_slot, blocks, diag = tables[id(p)]
        n1, e1 = n0 + len(lengths), e0 + len(blocks)
        row_length[n0:n1] = lengths
        np.add(by_slot, n0, out=columns[:, n0:n1])
        np.add(blocks, n0, out=element_blocks[e0:e1])
        np.add(diag, n0, out=diag_index[n0:n1])
    return row_length, columns.reshape(-1), element_blocks, diag_index


def _slot_tables(row_offsets, columns, element_blocks, diag, width: int, N: int):
    """One structure's CSR pattern (local numbering) as slot tables for a mesh of N nodes: its
    row lengths, its columns by slot (width, n) (a padding slot holds its own row), and the block
    indices of its element pairs and diagonal less its node offset (slot * N + local row)."""
    n = len(row_offsets) - 1
    row_length = np.diff(row_offsets)
    row = np.repeat(np.arange(n), row_length)
    slot = np.arange(len(columns)) - row_offsets[row]
    by_slot = np.tile(np.arange(n), (width, 1))
    by_slot[slot, row] = columns
    block = (slot * N + row).astype(np.int32)
    return row_length.astype(np.int32), by_slot.astype(np.int32), block[element_blocks], block[diag]


def stored_blocks(row_length):
    """(index, row) of every stored (non-padding) block of a slot-major pattern, row by row."""
    row_length = np.asarray(row_length)
    n = len(row_length)
    rows = np.repeat(np.arange(n), row_length)
    starts = np.concatenate([[0], np.cumsum(row_length)[:-1]])
    slots = np.arange(len(rows)) - starts[rows]
    return slots * n + rows, rows


def surface_numbering(mesh: HexMesh) -> tuple[np.ndarray, np.ndarray]:
    """(the boundary nodes ascending (S,), the boundary quads (B, 4) as indices into them): what
    np.unique(mesh.boundary_quads, return_inverse=True) gives, by a mark and a count instead of
    a sort."""
    on_surface = np.zeros(mesh.node_count, dtype=bool)
    on_surface[mesh.boundary_quads.reshape(-1)] = True
    local = np.cumsum(on_surface) - 1
    return np.nonzero(on_surface)[0], local[mesh.boundary_quads]


def boundary_triangles(mesh: HexMesh):
    """Boundary quads split along their 0-2 diagonal (outward, as the quads): (2B, 3) node
    indices and the owning hex of each triangle (2B,). The split matches the optics kernels."""
    q = mesh.boundary_quads
    tris = np.stack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
    return tris.astype(np.int32), np.repeat(mesh.boundary_element, 2).astype(np.int32)


def _check_colors(hexes: np.ndarray, node_count: int, color: np.ndarray) -> None:
    """Raise unless no two hexes of one color share a node (one structure, local numbering)."""
    pairs = color.astype(np.int64)[:, None] * node_count + hexes  # (color, node) of every corner
    if len(np.unique(pairs)) != pairs.size:
        raise ValueError("element_colors: a group has two hexes sharing a node (mesh not on a voxel lattice)")


def element_colors(mesh: HexMesh) -> list[np.ndarray]:
    """Element indices in 8 groups of which no two elements share a node: the parity of each
    hex's lattice cell in its structure's voxel grid (structures share no nodes). The CPU runs
    the elements of one group from several threads without write conflicts."""
    X = mesh.rest_positions
    corner = X[mesh.hexes[:, 0]]  # local node 0: the cell's lower corner
    s = mesh.structure_of_element
    lower = np.stack([np.minimum.reduceat(X[:, k], mesh.node_offsets[:-1]) for k in range(3)], axis=1)
    cell = np.rint((corner - lower[s]) / mesh.voxel_sizes[s][:, None]).astype(np.int64)
    color = (cell[:, 0] & 1) + 2 * (cell[:, 1] & 1) + 4 * (cell[:, 2] & 1)
    per_structure(mesh, _check_colors, color)  # the property the threads rely on
    groups = [np.flatnonzero(color == c).astype(np.int32) for c in range(8)]
    return [g for g in groups if len(g)]
