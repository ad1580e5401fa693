"""Geometry: voxel hexahedral meshes of posts, post arrays, jointed shapes and mesh files, and the
combination of every structure of a scene into one mesh (``structures_from_scene``)."""

from .arrays import Layout, custom_layout, gradient_layout, make_layout, radial_layout, square_layout, string_layout
from .build import structures_from_scene
from .jointed import JointedShape, jointed_structure
from .meshfile import load_mesh, mesh_structure, voxelize_mesh
from .posts import director_from_angles, post_cells, post_structure
from .voxel import HexMesh, StructureCells, build_hex_mesh

__all__ = [
    "HexMesh",
    "JointedShape",
    "Layout",
    "StructureCells",
    "build_hex_mesh",
    "custom_layout",
    "director_from_angles",
    "gradient_layout",
    "jointed_structure",
    "load_mesh",
    "make_layout",
    "mesh_structure",
    "post_cells",
    "post_structure",
    "radial_layout",
    "square_layout",
    "string_layout",
    "structures_from_scene",
    "voxelize_mesh",
]
