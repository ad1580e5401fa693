"""Shared pieces of the benchmark scripts: device facts, timing, tables."""

from __future__ import annotations

import statistics
import time

import numpy as np
import warp as wp

from lcewarp.device import device_description, init_warp, resolve_device
from lcewarp.geometry import build_hex_mesh, post_structure


def setup(device: str) -> str:
    init_warp()
    return resolve_device(device)


def timed(fn, device: str, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of fn() in seconds, synchronizing the device around each call."""
    for _ in range(warmup):
        fn()
    wp.synchronize_device(device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def copy_bandwidth(device: str, megabytes: int = 1024) -> float:
    """Device-to-device copy bandwidth, bytes read + written per second."""
    n = megabytes * 1024 * 1024 // 8
    src = wp.zeros(n, dtype=wp.float64, device=device)
    dst = wp.zeros_like(src)
    t = timed(lambda: wp.copy(dst, src), device, repeats=10)
    return 2 * n * 8 / t


def post_array_mesh(
    count: int,
    voxel: float = 3.0,
    spacing: float = 45.0,
    size: float = 30.0,
    height: float = 150.0,
    shape: str = "square",
):
    """`count` identical posts (square or circle) on a square grid (row-major), clamped bases."""
    cols = int(np.ceil(np.sqrt(count)))
    structures = [
        post_structure(
            shape, size, height, voxel, center=((k % cols) * spacing, (k // cols) * spacing), name=f"post{k}"
        )
        for k in range(count)
    ]
    return build_hex_mesh(structures)


def print_table(title: str, rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r[k])) for r in rows)) for k in keys}
    print(f"\n{title}")
    print(" | ".join(k.ljust(widths[k]) for k in keys))
    print("-|-".join("-" * widths[k] for k in keys))
    for r in rows:
        print(" | ".join(str(r[k]).ljust(widths[k]) for k in keys))


def device_line(device: str) -> str:
    return f"device: {device_description(device)} ({device}), warp {wp.__version__}"
