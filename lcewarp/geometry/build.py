"""Scene structures -> voxel structures: one :class:`StructureCells` per post or shape.

``structures_from_scene`` expands every ``[[structures]]`` entry of a validated scene in order:
a ``post`` is one structure, an ``array`` one structure per post present (lattice order, missing
posts left out), a ``jointed`` shape or a ``mesh`` one structure each. All of them end up in one
hex mesh, one BVH and one solve per step (lcewarp.model); structures never share nodes, so posts
that do not touch interact only through light. The names match ``Scene.structure_names()``
("post0", "array1[17]", ...) and the rest centres (um) are what the results store per structure:
a post's base centre, a jointed shape's joint, a mesh's bounding-box centre in x, y.
"""

from __future__ import annotations

import numpy as np

from .jointed import jointed_structure
from .meshfile import mesh_cells, mesh_structure
from .posts import post_cells
from .voxel import StructureCells


def _post(section, voxel: float, name: str) -> StructureCells:
    cells, origin = post_cells(section.shape, section.size, section.height, voxel, tuple(section.center), section.sides)
    return StructureCells(cells, origin, voxel, section.director_vector(), clamp="base", name=name)


def structures_from_scene(scene) -> tuple[list[StructureCells], list[str], np.ndarray]:
    """(structures, names, rest_centers (P, 2) um) of a validated :class:`lcewarp.scene.Scene`."""
    default_voxel = scene.simulation.voxel
    names = scene.structure_names()
    structures: list[StructureCells] = []
    centers: list[np.ndarray] = []
    for s in scene.structures:
        voxel = s.voxel or default_voxel
        if s.type == "post":
            structures.append(_post(s, voxel, names[len(structures)]))
            centers.append(np.asarray(s.center, dtype=np.float64)[None, :])
        elif s.type == "array":
            layout, posts = s.expand()
            for post in posts:  # one voxel grid per post (a few thousand cells each)
                structures.append(_post(post, voxel, names[len(structures)]))
            centers.append(layout.centers)
        elif s.type == "jointed":
            shape = s.geometry()
            structures.append(
                jointed_structure(
                    shape, voxel, s.director_vector(), s.anchor, s.anchor_radius, s.anchor_arm, names[len(structures)]
                )
            )
            centers.append(np.asarray(s.center, dtype=np.float64)[None, :])
        elif s.type == "mesh":
            anchor = None if s.anchor is None else tuple(s.anchor)
            structures.append(
                mesh_structure(
                    s.file,
                    voxel,
                    s.director_vector(),
                    s.scale,
                    tuple(s.rotate),
                    tuple(s.center),
                    s.placement,
                    s.clamp,
                    anchor,
                    s.anchor_radius or 0.0,
                    names[len(structures)],
                )
            )
            _, _, bounds = mesh_cells(s.file, voxel, s.scale, tuple(s.rotate), tuple(s.center), s.placement)
            centers.append(0.5 * (bounds[0, :2] + bounds[1, :2])[None, :])
        else:
            raise ValueError(f"unknown structure type {s.type!r}")
    if len(structures) != len(names):
        raise AssertionError(
            f"{len(structures)} structures but {len(names)} names: Scene.structure_names() is out of step"
        )
    return structures, names, np.concatenate(centers).astype(np.float64)
