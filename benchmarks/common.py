"""What the benchmark cases and the profilers share: the one place that imports lcewarp's internals,
device facts, timing, the benchmark scenes and tables.

Cases and profilers import lcewarp's classes and kernel modules from here, never from lcewarp
directly, so a rename inside lcewarp is one edit in this file.
"""

from __future__ import annotations

import functools
import logging
import statistics
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import warp as wp

import lcewarp
import lcewarp.chemistry
import lcewarp.device as lcewarp_device
import lcewarp.effects
import lcewarp.engine
import lcewarp.geometry.build
import lcewarp.model
import lcewarp.multigrid
import lcewarp.record.hdf5
import lcewarp.runner
import lcewarp.simulation
from lcewarp import multigrid
from lcewarp.device import cpu_chunks, device_description, init_warp, launch_rows, resolve_device
from lcewarp.engine import build
from lcewarp.geometry import build_hex_mesh, post_structure
from lcewarp.kernels import optics
from lcewarp.kernels.mechanics import hex8
from lcewarp.light import (
    BOUNDS_CHUNK,
    MIN_RAYS_PER_THREAD,
    DirectionalLight,
    LightTransport,
    lamp_pair,
    rest_unit_normals,
)
from lcewarp.material import Material
from lcewarp.mechanics import EquilibriumSolver, SolverOptions
from lcewarp.model import Model
from lcewarp.multigrid import MultigridPreconditioner
from lcewarp.reduced import PostArray
from lcewarp.reduced.discrete import DiscreteModel
from lcewarp.scene import SimulationSection, load_scene
from lcewarp.state import State

__all__ = [
    "BOUNDS_CHUNK",
    "MIN_RAYS_PER_THREAD",
    "DirectionalLight",
    "DiscreteModel",
    "EquilibriumSolver",
    "LightTransport",
    "Material",
    "Model",
    "MultigridPreconditioner",
    "PhaseTimer",
    "PostArray",
    "SolverOptions",
    "State",
    "activation",
    "array_scene",
    "build",
    "copy_bandwidth",
    "cpu_chunks",
    "default_light_transport",
    "device_line",
    "hex8",
    "instrument_stages",
    "kernel_modules",
    "lamp_pair",
    "launch_rows",
    "lcewarp_device",
    "load_scene",
    "multigrid",
    "optics",
    "peer_post",
    "post_array_mesh",
    "print_table",
    "quiet_warp",
    "rest_unit_normals",
    "samples",
    "setup",
    "timed",
]

ROOT = Path(__file__).resolve().parent.parent


# Device facts -------------------------------------------------------------------------------------


def quiet_warp() -> None:
    """Warp without its per-module load lines (they would interleave with the tables)."""
    if hasattr(wp.config, "log_level"):
        wp.config.log_level = logging.WARNING
    init_warp()


def setup(device: str) -> str:
    """Warp started quietly; device name resolved ('auto', 'cpu', 'cuda', 'cuda:N')."""
    quiet_warp()
    return resolve_device(device)


def device_line(device: str) -> str:
    return f"device: {device_description(device)} ({device}), warp {wp.__version__}"


def lcewarp_commit() -> str:
    """Short commit of this checkout (git rev-parse --short HEAD), '+changes' when tracked files
    differ from it; LCEWARP_COMMIT where the tree carries no .git (a copy on another machine)."""
    import os

    if os.environ.get("LCEWARP_COMMIT"):
        return os.environ["LCEWARP_COMMIT"]

    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=20)

    try:
        head = git("rev-parse", "--short", "HEAD")
        if head.returncode:
            return "unknown (no git checkout; set LCEWARP_COMMIT)"
        dirty = git("diff", "--quiet", "HEAD", "--").returncode != 0
        return head.stdout.strip() + ("+changes" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown (git not found; set LCEWARP_COMMIT)"


def lcewarp_source() -> str:
    """Where the imported lcewarp package lies, if not in this checkout (a baseline on PYTHONPATH)."""
    package = Path(lcewarp.__file__).resolve().parent
    return "" if package.is_relative_to(ROOT) else f" (package from {package})"


def kernel_modules(prefix: str = "lcewarp") -> dict:
    """The Warp modules holding kernels whose Python module name starts with `prefix`, by name,
    after importing every submodule of the lcewarp package (wherever its kernels live)."""
    import importlib
    import pkgutil
    import sys

    walked = set()
    while True:  # subpackages installed from other folders (lcewarp.kernels) are walked in turn
        packages = [n for n, m in list(sys.modules.items()) if n.split(".")[0] == "lcewarp" and hasattr(m, "__path__")]
        todo = [n for n in packages if n not in walked]
        if not todo:
            break
        for name in todo:
            walked.add(name)
            for info in pkgutil.iter_modules(sys.modules[name].__path__, name + "."):
                if not info.name.endswith("__main__"):
                    importlib.import_module(info.name)
    from warp._src.context import user_modules  # Warp's registry of the modules that define kernels

    return {
        name: module
        for name, module in sorted(user_modules.items())
        if name.startswith(prefix) and module._get_live_kernels()
    }


# Timing -------------------------------------------------------------------------------------------


def samples(fn, device: str, repeats: int = 5, warmup: int = 1) -> list[float]:
    """Wall seconds of each of `repeats` calls of fn() after `warmup` untimed ones, the device
    synchronized before and after every call (so a call's launches are all inside its time)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        out.append(time.perf_counter() - t0)
    return out


def timed(fn, device: str, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of fn() in seconds (see samples)."""
    return statistics.median(samples(fn, device, repeats, warmup))


@functools.cache
def copy_bandwidth(device: str, megabytes: int = 256) -> float:
    """Device-to-device copy bandwidth, bytes read + written per second (once per device)."""
    n = megabytes * 1024 * 1024 // 8
    src = wp.zeros(n, dtype=wp.float64, device=device)
    dst = wp.zeros_like(src)
    return 2 * n * 8 / timed(lambda: wp.copy(dst, src), device, repeats=10)


class PhaseTimer:
    """Exclusive synchronized wall time of wrapped methods, by phase name: a call nested in another
    wrapped call counts to its own phase only. ``totals[phase] = [calls, seconds]``.

    ``wrap(owner, name, phase)`` replaces ``owner.name``: an instance's method, a class's (which
    then times every instance, those a run builds later included) or a module's function (for the
    callers that look it up in the module when they run); ``restore()`` undoes them all.
    """

    def __init__(self, device: str):
        self.device = device
        self.totals = defaultdict(lambda: [0, 0.0])
        self.calls = defaultdict(int)  # every call of a wrapped method, by method name
        self._stack = []  # [phase, start, seconds spent in nested phases]
        self._wrapped = []  # (owner, name, original or None where owner only inherited it)

    def wrap(self, owner, name: str, phase: str, within: tuple[str, ...] = ()) -> None:
        """Time owner.name as `phase`; called inside one of the phases named in `within`, it counts
        to that phase instead (an energy evaluation inside a line search is the line search's)."""
        inner = getattr(owner, name)

        def timed(*args, **kwargs):
            self.calls[name] += 1
            if self._stack and self._stack[-1][0] in within:
                return inner(*args, **kwargs)
            wp.synchronize_device(self.device)
            self._stack.append([phase, time.perf_counter(), 0.0])
            try:
                return inner(*args, **kwargs)
            finally:
                wp.synchronize_device(self.device)
                _, t0, nested = self._stack.pop()
                spent = time.perf_counter() - t0
                self.totals[phase][0] += 1
                self.totals[phase][1] += spent - nested
                if self._stack:
                    self._stack[-1][2] += spent

        own = vars(owner).get(name) if hasattr(owner, "__dict__") else None
        self._wrapped.append((owner, name, own))
        setattr(owner, name, timed)

    def restore(self) -> None:
        for owner, name, own in reversed(self._wrapped):
            if own is not None:
                setattr(owner, name, own)
            else:
                delattr(owner, name)  # an instance or subclass falls back to its class's method
        self._wrapped.clear()

    def seconds(self, phase: str) -> float:
        return self.totals[phase][1] if phase in self.totals else 0.0


def instrument_stages(sim) -> PhaseTimer:
    """Time a Simulation's light update, isomerization and equilibrium solve (phases light,
    chemistry, mechanics) with synchronized wall seconds."""
    timer = PhaseTimer(sim.model.device)
    timer.wrap(sim.light, "update", "light")
    timer.wrap(sim.chemistry, "advance", "chemistry")
    if sim.solver is not None:
        timer.wrap(sim.solver, "solve", "mechanics")
    return timer


# Benchmark scenes ---------------------------------------------------------------------------------


def post_array_mesh(
    count: int,
    voxel: float = 3.0,
    spacing: float = 45.0,
    size: float = 30.0,
    height: float = 150.0,
    shape: str = "square",
):
    """`count` identical posts (square or circle, um) on a square grid (row-major), clamped bases."""
    cols = int(np.ceil(np.sqrt(count)))
    structures = [
        post_structure(
            shape, size, height, voxel, center=((k % cols) * spacing, (k // cols) * spacing), name=f"post{k}"
        )
        for k in range(count)
    ]
    return build_hex_mesh(structures)


def activation(mesh, cis: float) -> np.ndarray:
    """Trans fraction per node with a cis layer (fraction `cis`) two 3 um voxels deep on every
    post's +x face: a lit side, so that the posts bend."""
    x = mesh.rest_positions[:, 0]
    s = mesh.structure_of_node
    xmax = np.zeros(mesh.structure_count)
    np.maximum.at(xmax, s, x)
    return np.where(x > xmax[s] - 6.0 - 1e-9, 1.0 - cis, 1.0)


def lattice(posts: int) -> tuple[int, int]:
    """(rows, cols) with rows * cols = posts and rows the largest divisor <= sqrt(posts)."""
    rows = max(d for d in range(1, int(np.sqrt(posts)) + 1) if posts % d == 0)
    return rows, posts // rows


def default_light_transport() -> str:
    return SimulationSection.model_fields["light_transport"].default


def array_scene(
    posts: int,
    voxel: float = 3.0,
    dt: float = 1.0,
    duration: float = 1000.0,
    rtol: float = 1e-6,
    stiffness_precision: str = "float64",
    tangent: str = "newton",
    light_transport: str | None = None,
    coupling: str = "split",
    direction=(1.0, 0.0, 0.0),
    intensity: float = 42.0,
    spacing: float = 75.0,
    size: float = 30.0,
    height: float = 150.0,
) -> dict:
    """The array benchmark's scene (a dict for lcewarp.load_scene): a rows x cols square array
    (lattice(posts)) of z-aligned circular posts (size um diameter, height um tall, spacing um
    apart, voxel um), lit along `direction` by the +-1 deg lamp pair (intensity mW/cm^2 in all),
    dt s per step, no output files."""
    rows, cols = lattice(posts)
    return {
        "simulation": {
            "name": f"bench-{posts}",
            "duration": duration,
            "dt": dt,
            "voxel": voxel,
            "coupling": coupling,
            "rtol": rtol,
            "stiffness_precision": stiffness_precision,
            "tangent": tangent,
            "light_transport": light_transport or default_light_transport(),
        },
        "structures": [
            {
                "type": "array",
                "layout": "square",
                "rows": rows,
                "cols": cols,
                "spacing": spacing,
                "post": {"shape": "circle", "size": size, "height": height},
            }
        ],
        "lights": [{"direction": list(direction), "intensity": intensity, "lamp_pair": True, "half_angle": 1.0}],
        "output": {"frame_every": dt, "usd": False, "xdmf": False, "plots": False},
    }


def peer_post(device: str, n: int = 10, locking_free: bool = False):
    """The peers' problem: a post of n x n x 5n voxels of 3 um, base clamped, a uniform body force
    along x of 3.4e7 * 10 / n N/m^3, the decoupled neo-Hookean energy (no light coupling).
    locking_free=False integrates it 2x2x2 as the peers do (their tip at n = 10: 15.2246 um).
    Returns (model, top-face node mask)."""
    voxel = 3.0
    b = 3.4e7 * 10 / n * 1e-12  # N/m^3 -> uN/um^3
    mesh = build_hex_mesh([post_structure("square", n * voxel, 5 * n * voxel, voxel)])
    force = np.zeros((mesh.node_count, 3))
    np.add.at(force[:, 0], mesh.hexes.ravel(), b * voxel**3 / 8)
    material = Material(Im=np.inf, volumetric="quadratic", alpha_ratio=0.0, locking_free=locking_free)
    model = Model(mesh, material, device=device, external_force=force)
    top = np.isclose(mesh.rest_positions[:, 2], mesh.rest_positions[:, 2].max())
    return model, top


# Tables -------------------------------------------------------------------------------------------


def print_table(title: str, rows: list[dict]) -> None:
    """A titled table, one column per key of the first row (the profilers' output)."""
    if not rows:
        return
    keys = list(rows[0])
    widths = {k: max(len(k), *(len(str(r.get(k, ""))) for r in rows)) for k in keys}
    print(f"\n{title}")
    print(" | ".join(k.ljust(widths[k]) for k in keys))
    print("-|-".join("-" * widths[k] for k in keys))
    for r in rows:
        print(" | ".join(str(r.get(k, "")).ljust(widths[k]) for k in keys))
