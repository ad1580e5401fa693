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
from lcewarp.kernels.common import BoundarySurface, HexTopology
from lcewarp.material import Material
from lcewarp.topology import block_sparsity, boundary_triangles, element_colors, face_neighbors, node_elements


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
                self.external_force = wp.array(
                    np.asarray(external_force, dtype=np.float64).reshape(n, 3), dtype=wp.vec3d
                )
            row_length, columns, element_blocks, diag_index = block_sparsity(mesh)
            self.row_length = wp.array(row_length, dtype=wp.int32)
            self.columns = wp.array(columns, dtype=wp.int32)
            self.element_blocks = wp.array(element_blocks, dtype=wp.int32)
            self.diag_index = wp.array(diag_index, dtype=wp.int32)
            # Optics topology: ray marching from hex to hex and from surfaces into the BVH.
            self.face_neighbors = wp.array(face_neighbors(mesh), dtype=wp.int32)
            ne_offsets, ne_elements, ne_corners = node_elements(mesh)
            self.node_element_offsets = wp.array(ne_offsets, dtype=wp.int32)
            self.node_elements = wp.array(ne_elements, dtype=wp.int32)
            self.node_element_corner = wp.array(ne_corners, dtype=wp.int32)
            triangles, triangle_element = boundary_triangles(mesh)
            self.boundary_triangles = wp.array(triangles.reshape(-1), dtype=wp.int32)
            self.triangle_element = wp.array(triangle_element, dtype=wp.int32)
            self.triangle_structure = wp.array(mesh.structure_of_element[triangle_element], dtype=wp.int32)
            self.structure_of_node = wp.array(mesh.structure_of_node, dtype=wp.int32)
            # The same tables as the ray kernels take them (kernels/common.py).
            self.topology = HexTopology()
            self.topology.hexes = self.hexes
            self.topology.face_neighbors = self.face_neighbors
            self.topology.node_element_offsets = self.node_element_offsets
            self.topology.node_elements = self.node_elements
            self.topology.node_element_corner = self.node_element_corner
            self.surface = BoundarySurface()
            self.surface.triangles = self.boundary_triangles
            self.surface.triangle_element = self.triangle_element
            self.surface.triangle_structure = self.triangle_structure
            self.surface.node_structure = self.structure_of_node
            self.elements = wp.array(np.arange(mesh.element_count, dtype=np.int32))  # for kernels over an element list
            # CPU only: element groups without shared nodes, whose launches threads can run at once.
            self.element_groups = (
                [wp.array(g, dtype=wp.int32) for g in element_colors(mesh)] if self.device == "cpu" else None
            )
        self.material_params = self.material.kernel_params()

    @property
    def node_count(self) -> int:
        return self.mesh.node_count

    @property
    def element_count(self) -> int:
        return self.mesh.element_count

    @property
    def block_count(self) -> int:
        """Stored 3x3 blocks of the stiffness, padding slots included (see topology.block_sparsity)."""
        return self.columns.shape[0]

    @property
    def free_dof_count(self) -> int:
        return int((~self.fixed_mask).sum())
