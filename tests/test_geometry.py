"""Voxel meshes: counts, shared nodes, clamps, outward boundary faces, several structures."""

import numpy as np
import pytest

from lcewarp.geometry import build_hex_mesh, post_cells, post_structure


def test_square_post_counts_and_clamp():
    mesh = build_hex_mesh([post_structure("square", 30.0, 150.0, 3.0)])
    assert mesh.element_count == 10 * 10 * 50
    assert mesh.node_count == 11 * 11 * 51
    assert mesh.clamped.sum() == 11 * 11
    assert np.allclose(mesh.rest_positions[mesh.clamped, 2], 0.0)
    lo, hi = mesh.rest_positions.min(axis=0), mesh.rest_positions.max(axis=0)
    assert np.allclose(lo, [-15, -15, 0]) and np.allclose(hi, [15, 15, 150])
    # Boundary quads of a box: 2 (10x10) + 4 (10x50).
    assert len(mesh.boundary_quads) == 2 * 100 + 4 * 500


def _quad_normals(mesh):
    p = mesh.rest_positions[mesh.boundary_quads]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    centre = p.mean(axis=1)
    cell_centre = mesh.rest_positions[mesh.hexes[mesh.boundary_element]].mean(axis=1)
    return n, centre - cell_centre


@pytest.mark.parametrize("shape,sides", [("square", 0), ("circle", 0), ("polygon", 5), ("polygon", 3)])
def test_boundary_faces_point_outward_and_close_the_surface(shape, sides):
    mesh = build_hex_mesh([post_structure(shape, 30.0, 12.0, 3.0, sides=sides)])
    n, outward = _quad_normals(mesh)
    assert np.all(np.einsum("ij,ij->i", n, outward) > 0)
    # A closed oriented surface has zero total vector area, and every edge is used twice in opposite directions.
    assert np.allclose(n.sum(axis=0), 0.0, atol=1e-9)
    q = mesh.boundary_quads
    edges = np.stack([q, np.roll(q, -1, axis=1)], axis=2).reshape(-1, 2)
    fwd = {tuple(e) for e in edges}
    assert len(fwd) == len(edges) and all((b, a) in fwd for a, b in edges)
    # Divergence theorem: the enclosed volume from the oriented faces equals the voxel volume.
    p = mesh.rest_positions[q]
    vol = sum(
        np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, k] - p[:, 0], p[:, k + 1] - p[:, 0])).sum() / 6 for k in (1, 2)
    )
    assert vol == pytest.approx(mesh.element_count * 27.0, rel=1e-12)


def test_circle_and_polygon_cross_sections():
    circle, _ = post_cells("circle", 30.0, 3.0, 3.0)
    # Cells whose centre is inside a circle of radius 15 on a 10x10 grid of 3 um cells.
    c = (np.arange(10) - 4.5) * 3.0
    expected = (c[:, None] ** 2 + c[None, :] ** 2 < 225.0).sum()
    assert circle[:, :, 0].sum() == expected
    tri, _ = post_cells("polygon", 30.0, 3.0, 1.0, sides=3)
    area_tri = 3 * np.sqrt(3) / 4 * 15.0**2
    assert tri[:, :, 0].sum() == pytest.approx(area_tri, rel=0.05)
    with pytest.raises(ValueError, match="sides"):
        post_cells("polygon", 30.0, 3.0, 3.0, sides=2)
    with pytest.raises(ValueError, match="too coarse"):
        post_cells("circle", 3.0, 3.0, 6.0)


def test_several_structures_keep_separate_nodes_and_offsets():
    a = post_structure("square", 6.0, 9.0, 3.0, center=(0.0, 0.0), name="a")
    b = post_structure("circle", 12.0, 6.0, 3.0, center=(30.0, 0.0), theta=55.0, phi=90.0, name="b")
    mesh = build_hex_mesh([a, b])
    assert mesh.structure_count == 2 and mesh.names == ("a", "b")
    for s in range(2):
        nodes = slice(mesh.node_offsets[s], mesh.node_offsets[s + 1])
        elems = slice(mesh.element_offsets[s], mesh.element_offsets[s + 1])
        assert np.all(mesh.structure_of_node[nodes] == s)
        assert np.all(mesh.structure_of_element[elems] == s)
        h = mesh.hexes[elems]
        assert h.min() >= mesh.node_offsets[s] and h.max() < mesh.node_offsets[s + 1]
    assert np.allclose(np.linalg.norm(mesh.director, axis=1), 1.0)
    assert np.allclose(mesh.director[mesh.element_offsets[1]], [0, np.sin(np.radians(55)), np.cos(np.radians(55))])


def test_topology_tables_of_several_structures_match_a_direct_build():
    from lcewarp.topology import (
        _block_sparsity,
        _face_neighbors,
        _node_elements,
        block_sparsity,
        face_neighbors,
        node_elements,
        surface_numbering,
    )

    mesh = build_hex_mesh(
        [
            post_structure("square", 6.0, 9.0, 3.0, center=(0, 0)),
            post_structure("circle", 12.0, 6.0, 3.0, center=(30, 0)),
            post_structure("square", 6.0, 9.0, 3.0, center=(60, 0)),
        ]
    )
    n = mesh.node_count
    for got, want in zip(block_sparsity(mesh), slot_major(*_block_sparsity(mesh.hexes, n))):
        assert np.array_equal(got, want)
    direct = _face_neighbors(mesh.hexes, n)
    assert np.array_equal(face_neighbors(mesh), direct)
    # Boundary faces are exactly the faces without a neighbour.
    assert (direct < 0).sum() == len(mesh.boundary_quads)
    for got, want in zip(node_elements(mesh), _node_elements(mesh.hexes, n)):
        assert np.array_equal(got, want)
    nodes, quads = surface_numbering(mesh)
    unique, inverse = np.unique(mesh.boundary_quads, return_inverse=True)
    assert np.array_equal(nodes, unique) and np.array_equal(quads, inverse.reshape(-1, 4))


def slot_major(row_offsets, columns, element_blocks, diag_index):
    """Reference: the CSR pattern (row_offsets, columns) and block indices into it, re-indexed slot-major
    (see block_sparsity): (row_length, columns, element_blocks, diag_index), int32."""
    n = len(row_offsets) - 1
    row_length = np.diff(row_offsets)
    width = int(row_length.max()) if n else 0
    rows = np.repeat(np.arange(n), row_length)
    new_index = (np.arange(len(columns)) - row_offsets[rows]) * n + rows
    slot_columns = np.tile(np.arange(n), width)
    slot_columns[new_index] = columns
    return tuple(
        a.astype(np.int32) for a in (row_length, slot_columns, new_index[element_blocks], new_index[diag_index])
    )


def test_slot_major_stiffness_pattern_addresses_every_node_pair_once():
    """Block s of row i at s * N + i: every (node a, node b) of an element maps to one block of
    row a, column b; columns ascend along a row; padding slots are never addressed."""
    from lcewarp.topology import block_sparsity, stored_blocks

    mesh = build_hex_mesh(
        [
            post_structure("circle", 12.0, 9.0, 3.0, center=(0, 0)),
            post_structure("square", 6.0, 6.0, 3.0, center=(30, 0)),
        ]
    )
    n = mesh.node_count
    row_length, columns, element_blocks, diag_index = block_sparsity(mesh)
    width = len(columns) // n
    assert len(columns) == width * n and row_length.max() == width == 27
    rows_of_pair = np.repeat(mesh.hexes, 8, axis=1)
    cols_of_pair = np.tile(mesh.hexes, (1, 8))
    assert np.array_equal(element_blocks % n, rows_of_pair)
    assert np.array_equal(columns[element_blocks], cols_of_pair)
    assert np.all(element_blocks // n < row_length[rows_of_pair])
    stored, rows = stored_blocks(row_length)
    assert np.array_equal(np.unique(element_blocks), np.sort(stored))  # every stored block is some node pair
    pairs = rows.astype(np.int64) * n + columns[stored]
    assert len(np.unique(pairs)) == len(pairs)
    assert np.all(np.diff(pairs) > 0)  # row by row, columns ascending
    assert np.array_equal(diag_index % n, np.arange(n)) and np.array_equal(columns[diag_index], np.arange(n))
    padding = np.setdiff1d(np.arange(len(columns)), stored)
    assert np.array_equal(columns[padding], padding % n)


def test_element_colors_partition_the_hexes_into_groups_sharing_no_node():
    """The CPU's threads add the blocks of one group at once: every hex in exactly one group, and
    no node twice in a group (identical posts are checked once, so they are repeated here)."""
    from lcewarp.topology import element_colors

    mesh = build_hex_mesh(
        [
            post_structure("circle", 12.0, 9.0, 3.0, center=(0, 0)),
            post_structure("circle", 12.0, 9.0, 3.0, center=(30, 0)),
            post_structure("square", 6.0, 6.0, 3.0, center=(60, 0)),
        ]
    )
    groups = element_colors(mesh)
    assert np.array_equal(np.sort(np.concatenate(groups)), np.arange(mesh.element_count))
    for g in groups:
        nodes = mesh.hexes[g].ravel()
        assert len(np.unique(nodes)) == len(nodes)
