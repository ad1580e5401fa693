"""Estimates of what a scene will cost, made from its numbers alone before any work."""

from __future__ import annotations

import os

from lcewarp.scene import Scene, SceneError

# Device memory per hex and per node of the model and solver (bytes), measured from the arrays
# they allocate (float64 mechanics): stiffness blocks and the per-Gauss-point stiffness factors
# (8 x 280 bytes, EquilibriumSolver.gauss_terms) dominate.
BYTES_PER_HEX = 64 * 4 + 8 * 4 + 24 + 8 * 4 + 8 * 280
BYTES_PER_NODE = 27 * 72 + 20 * 24 + 72 + 64


def estimated_hexes(scene: Scene) -> int:
    """Hexes the scene will voxelize into, from its dimensions alone (no voxelization)."""
    total = 0.0
    for st in scene.structures:
        v = getattr(st, "voxel", None) or scene.simulation.voxel
        if st.type == "post":
            total += (st.size / v) ** 2 * st.height / v
        elif st.type == "array":
            total += sum((p.size / v) ** 2 * p.height / v for p in st.expand()[1])
        elif st.type == "jointed":
            arms = {"T": 2, "L": 2, "V": 2, "X": 4}.get(st.shape, getattr(st, "fronds", 5) + 1)
            total += arms * st.arm_length * st.width * st.thickness / v**3
    return int(total)


def check_memory(hexes: int, device: str) -> None:
    """Refuse a mesh that would not fit the device, before any heavy work."""
    import warp as wp

    need = hexes * (BYTES_PER_HEX + BYTES_PER_NODE)  # about one node per hex in voxel solids
    d = wp.get_device(device)
    available = d.total_memory if d.is_cuda else os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > 0.8 * available:
        raise SceneError(
            f"the scene needs about {need / 2**30:.1f} GiB for {hexes:,} hexes, more than 80% of the "
            f"{available / 2**30:.1f} GiB of {device}; use a larger simulation.voxel or fewer structures"
        )
