"""The Model: everything about a scene that does not change while it runs.

Mesh (rest positions, hexes, boundary), per-element director, material, constraints, dead
loads and the block-sparsity pattern of the stiffness matrix, on one Warp device. Built once;
the per-step arrays live in :class:`lcewarp.state.State`, the algorithms in the solvers.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from lcewarp.device import init_warp, resolve_device
from lcewarp.geometry.voxel import HexMesh
from lcewarp.material import Material


def block_sparsity(hexes: np.ndarray, node_count: int):
    """CSR pattern of 3x3 blocks coupling nodes that share an element.

    Returns row_offsets (N+1,), columns (nnzb,), element_blocks (E, 64) with the block index of
    (local a, local b) at 8 a + b, and diag_index (N,) the block index of (i, i). All int32.
    """
    E = len(hexes)
    rows = np.repeat(hexes, 8, axis=1).reshape(-1).astype(np.int64)
    cols = np.tile(hexes, (1, 8)).reshape(-1).astype(np.int64)
    keys = rows * node_count + cols
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    block_rows = unique_keys // node_count
    columns = (unique_keys % node_count).astype(np.int32)
    row_offsets = np.searchsorted(block_rows, np.arange(node_count + 1)).astype(np.int32)
    diag_keys = np.arange(node_count, dtype=np.int64) * (node_count + 1)
    diag_index = np.searchsorted(unique_keys, diag_keys).astype(np.int32)
    return row_offsets, columns, inverse.reshape(E, 64).astype(np.int32), diag_index


class Model:
    """Immutable simulation model on a device.

    mesh: the scene's :class:`HexMesh`; material: :class:`Material`; device: 'auto' | 'cpu' | 'cuda:N'.
    fixed: optional (N, 3) mask of constrained components (default: the mesh's clamped nodes in
    all components); external_force: optional (N, 3) dead nodal loads, uN.
    """

    def __init__(
        self,
        mesh: HexMesh,
        material: Material | None = None,
        device: str = "auto",
        fixed: np.ndarray | None = None,
        external_force: np.ndarray | None = None,
    ):
        init_warp()
        self.mesh = mesh
        self.material = material or Material()
        self.device = resolve_device(device)
        n = mesh.node_count
        if fixed is None:
            fixed = np.repeat(mesh.clamped[:, None], 3, axis=1)
        fixed = np.asarray(fixed, dtype=np.float64).reshape(n, 3)
        self.fixed_mask = fixed > 0.5
        with wp.ScopedDevice(self.device):
            self.rest_positions = wp.array(mesh.rest_positions, dtype=wp.vec3d)
            self.hexes = wp.array(mesh.hexes, dtype=wp.int32)
            self.director = wp.array(mesh.director, dtype=wp.vec3d)
            self.fixed = wp.array(self.fixed_mask.astype(np.float64), dtype=wp.vec3d)
            self.external_force = None
            if external_force is not None:
                self.external_force = wp.array(np.asarray(external_force, dtype=np.float64).reshape(n, 3), dtype=wp.vec3d)
            row_offsets, columns, element_blocks, diag_index = block_sparsity(mesh.hexes, n)
            self.row_offsets = wp.array(row_offsets, dtype=wp.int32)
            self.columns = wp.array(columns, dtype=wp.int32)
            self.element_blocks = wp.array(element_blocks, dtype=wp.int32)
            self.diag_index = wp.array(diag_index, dtype=wp.int32)
        self.material_params = self.material.kernel_params()

    @property
    def node_count(self) -> int:
        return self.mesh.node_count

    @property
    def element_count(self) -> int:
        return self.mesh.element_count

    @property
    def block_count(self) -> int:
        return self.columns.shape[0]

    @property
    def free_dof_count(self) -> int:
        return int((~self.fixed_mask).sum())
