"""What users measure on each structure: tip displacement and twist of its top face.

tip (P, 3) um: displacement of the centroid of the structure's top face (its highest node
layer) from rest. twist (P,) deg: rotation of the top face about +z, counter-clockwise seen from
+z positive (least-squares rotation of the face's nodes about their centroid in the xy plane).
"""

from __future__ import annotations

import numpy as np


class TopFaces:
    """Top-face node sets of every structure of a mesh (computed once)."""

    def __init__(self, mesh):
        z = mesh.rest_positions[:, 2]
        s = mesh.structure_of_node
        zmax = np.full(mesh.structure_count, -np.inf)
        np.maximum.at(zmax, s, z)
        tol = 1e-6 * np.max(mesh.voxel_sizes)
        self.nodes = np.nonzero(z >= zmax[s] - tol)[0]
        self.structure = s[self.nodes]
        self.structure_count = mesh.structure_count
        self.count = np.bincount(self.structure, minlength=mesh.structure_count).astype(np.float64)
        rest = mesh.rest_positions[self.nodes]
        self.rest_centroid = self._mean(rest)
        self.rest_offsets = rest - self.rest_centroid[self.structure]

    def _mean(self, values):
        out = np.zeros((self.structure_count, values.shape[1]))
        for k in range(values.shape[1]):
            out[:, k] = np.bincount(self.structure, weights=values[:, k], minlength=len(out))
        return out / self.count[:, None]

    def measure(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tip (P, 3) um, twist (P,) deg) for node positions (N, 3) um."""
        return self.measure_top(positions[self.nodes])

    def measure_top(self, top: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """measure() from the positions (um) of the top-face nodes alone, in the order of ``nodes``."""
        centroid = self._mean(top)
        tip = centroid - self.rest_centroid
        q = top - centroid[self.structure]
        p = self.rest_offsets
        cross = np.bincount(
            self.structure, weights=p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0], minlength=self.structure_count
        )
        dot = np.bincount(self.structure, weights=p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1], minlength=self.structure_count)
        return tip, np.degrees(np.arctan2(cross, dot))
