"""Geometry: voxel hexahedral meshes of posts and the combination of structures into one mesh."""

from .posts import director_from_angles, post_cells, post_structure
from .voxel import HexMesh, StructureCells, build_hex_mesh

__all__ = ["HexMesh", "StructureCells", "build_hex_mesh", "director_from_angles", "post_cells", "post_structure"]
