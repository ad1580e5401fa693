"""Where a whole run's time goes, phase by phase, and how far each phase sits from the memory
roofline that binds it.

    python -m benchmarks.profile.run --device cuda [--posts 400] [--tangent newton|reuse]
        [--duration 240] [--voxel 3] [--scene PATH] [--set KEY=VALUE ...]

Runs the showcase scene (scenes/arrays/showcase-20x20-lamp-pair.toml: 120 s lit, the rest dark;
``--posts`` picks a square sub-array) with ``lcewarp.run``, writing its result to a temporary folder
(no USD stage, no plots), with every phase synchronized and timed exclusively: the build (voxels,
mesh, topology, model, effect plan, light, solver arrays, multigrid hierarchy), Warp's module load,
and per step light, chemistry, residual, assembly, coarse operators, block-Jacobi inverse, PCG,
line search, host reductions and recording. The synchronizations make the sum a little above an
unprofiled run.

Floors: each phase's least memory traffic, from the model's sizes, at the measured copy bandwidth
(a kernel that re-reads from cache beats its floor). Per call:

- residual: hexes and director per element, rest, current positions, trans fraction and the
  gradient per node: 64 E + 104 N bytes;
- line search: each trial point (72 N) and its energy and gradient (64 E + 104 N);
- assembly: the Gauss point terms written and read once (2 x 8 x 280 E), the block values zeroed,
  read and written (3 b B), the element gathers (64 E + 56 N); b = 72 (float64) or 36 (float32);
- coarse operators: the fine terms read once (2240 E), every coarse level's values written;
- block-Jacobi inverse: the diagonal block read and its inverse written per node (b + 72) N;
- PCG iteration: every operator product reads its level's blocks and columns (b + 4) B_k and 6
  vectors; per V-cycle the fine level makes 2 sweeps + 1 products (with the PCG's own), a coarse
  level 2 coarse_sweeps; the coarsest dense inverses are read once.

The arithmetic of the assembly (about 76 kflop per hex: 36 block threads x 8 Gauss points x about
250 flop, with the terms) is printed beside its floor: at the card's FP64 peak it is shorter than
the traffic floor, so traffic binds the assembly's floor too.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import warp as wp

from benchmarks.common import (
    ROOT,
    EquilibriumSolver,
    LightTransport,
    Model,
    MultigridPreconditioner,
    PhaseTimer,
    copy_bandwidth,
    device_line,
    lcewarp,
    lcewarp_commit,
    print_table,
    setup,
)

SHOWCASE = ROOT / "scenes" / "arrays" / "showcase-20x20-lamp-pair.toml"
STEP_PHASES = (
    "light",
    "chemistry",
    "residual",
    "assembly",
    "coarse operators",
    "block-Jacobi inverse",
    "PCG",
    "line search",
    "host reductions",
    "step error estimate",
    "shape extrapolation",
    "recording",
)
FLOP_PER_HEX_ASSEMBLY = 76e3
# The build of the multigrid hierarchy: the fine stiffness at rest and the coarse models it makes
# count to it, not to the step phases or the fine model's build.
MULTIGRID_BUILD = (
    "build: multigrid (coarse models, the rest)",
    "build: multigrid: coarsening",
    "build: multigrid: coarse operators",
    "build: multigrid: smoother bounds",
)


def instrument(device: str) -> PhaseTimer:
    """Wrap, at class and module level, every phase of the build and of a step (see the docstring);
    the modules are lcewarp's, as benchmarks.common imports them."""
    t = PhaseTimer(device)
    t.wrap(lcewarp.geometry.build, "structures_from_scene", "build: voxels")
    t.wrap(lcewarp.geometry, "build_hex_mesh", "build: mesh")
    for name in ("block_sparsity", "element_colors", "face_neighbors", "node_elements", "boundary_triangles"):
        t.wrap(lcewarp.model, name, "build: topology", within=MULTIGRID_BUILD)
    t.wrap(Model, "__init__", "build: model", within=MULTIGRID_BUILD)
    t.wrap(lcewarp.effects, "structure_geometry", "build: effect plan")
    t.wrap(lcewarp.effects, "plan_effects", "build: effect plan")
    t.wrap(LightTransport, "__init__", "build: light")
    t.wrap(EquilibriumSolver, "__init__", "build: solver arrays")
    t.wrap(lcewarp.simulation.Simulation, "__init__", "build: simulation")
    t.wrap(MultigridPreconditioner, "__init__", "build: multigrid (coarse models, the rest)")
    t.wrap(lcewarp.multigrid, "coarsen", "build: multigrid: coarsening")
    t.wrap(lcewarp.multigrid, "transpose_blocks", "build: multigrid: coarsening")
    t.wrap(MultigridPreconditioner, "_galerkin", "build: multigrid: coarse operators", within=("coarse operators",))
    t.wrap(MultigridPreconditioner, "_lambda_max", "build: multigrid: smoother bounds")
    t.wrap(MultigridPreconditioner, "_coarsest_inverse", "build: multigrid: coarsest inverses")
    t.wrap(LightTransport, "update", "light")
    t.wrap(lcewarp.chemistry.Isomerization, "advance", "chemistry")
    t.wrap(EquilibriumSolver, "energy_gradient", "residual", within=("line search",))
    t.wrap(EquilibriumSolver, "_assemble_values", "assembly", within=MULTIGRID_BUILD)
    t.wrap(MultigridPreconditioner, "refresh", "coarse operators")
    t.wrap(EquilibriumSolver, "_update_preconditioner", "block-Jacobi inverse", within=MULTIGRID_BUILD)
    t.wrap(EquilibriumSolver, "solve_linear", "PCG")
    t.wrap(EquilibriumSolver, "_line_search", "line search")
    t.wrap(EquilibriumSolver, "_trial", "line search", within=("line search",))
    t.wrap(EquilibriumSolver, "dot", "host reductions", within=("line search", "PCG"))
    t.wrap(lcewarp.simulation.Simulation, "_check_step_error", "step error estimate")
    t.wrap(lcewarp.simulation.ShapeHistory, "extrapolate", "shape extrapolation")
    t.wrap(lcewarp.simulation.ShapeHistory, "record", "shape extrapolation")
    t.wrap(lcewarp.engine.FiniteElementEngine, "frame", "recording")
    t.wrap(lcewarp.record.hdf5.ResultWriter, "append", "recording")
    t.wrap(lcewarp.runner, "_derived_outputs", "derived outputs (XDMF)")
    return t


def floors(solver, log, calls: dict, bandwidth: float) -> dict:
    """Least seconds of each step phase over the whole run at the copy bandwidth (see docstring)."""
    m = solver.model
    N, E = m.node_count, m.element_count
    b = 36 if solver.values.dtype == wp.mat33f else 72
    B = int(m.row_length.numpy().sum())
    residual = 64 * E + 104 * N
    trial = 72 * N + residual
    out = {
        "assembly": log.stiffness_assemblies * (2 * 8 * 280 * E + 3 * b * B + 64 * E + 56 * N),
        "block-Jacobi inverse": log.stiffness_assemblies * (b + 72) * N,
    }
    mg = solver._multigrid
    products = (b + 4) * B + 6 * 24 * N
    per_iteration = (2 * mg.sweeps + 1) * products if mg is not None else products
    coarse = 0
    if mg is not None:
        for lv in mg.levels[1:]:
            Bk = int(lv.row_length.numpy().sum())
            Nk = lv.model.node_count
            coarse += b * Bk
            if lv is not mg.levels[-1]:
                per_iteration += 2 * mg.coarse_sweeps * ((b + 4) * Bk + 6 * 24 * Nk)
        per_iteration += mg.dense_inverse.size * 8
        out["coarse operators"] = log.stiffness_assemblies * (2240 * E + coarse)
    out["PCG"] = log.cg_iterations * per_iteration
    out["residual"] = (calls["energy_gradient"] - calls["_trial"]) * residual
    out["line search"] = calls["_trial"] * trial
    return {k: v / bandwidth for k, v in out.items()}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--scene", default=str(SHOWCASE), help="a scene file (default: the showcase)")
    p.add_argument("--posts", type=int, default=0, help="a square sub-array of the showcase, e.g. 100")
    p.add_argument("--tangent", default=None, choices=["newton", "reuse"])
    p.add_argument("--duration", type=float, default=240.0, help="s; the light is on for the first 120 s")
    p.add_argument("--voxel", type=float, default=None, help="um")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="more scene overrides")
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device) + f", lcewarp {lcewarp_commit()}")
    overrides = [
        f"simulation.duration={a.duration}",
        f"lights.0.on=[[0.0, {min(120.0, a.duration)}]]",
        "output.usd=false",
        "output.plots=false",
    ]
    if a.posts:
        side = int(round(a.posts**0.5))
        overrides += [f"structures.0.rows={side}", f"structures.0.cols={side}"]
    if a.tangent:
        overrides.append(f'simulation.tangent="{a.tangent}"')
    if a.voxel:
        overrides.append(f"simulation.voxel={a.voxel}")
    overrides += a.set
    scene = lcewarp.load_scene(a.scene, overrides)
    bandwidth = copy_bandwidth(device)
    t0 = time.perf_counter()
    wp.force_load(device=device)
    module_load = time.perf_counter() - t0
    solvers = []  # the run's solver, for the floors
    original_init = EquilibriumSolver.__init__

    def keep(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        solvers.append(self)

    EquilibriumSolver.__init__ = keep
    timer = instrument(device)
    if wp.get_device(device).is_cuda:
        wp.synchronize_device(device)
        free_before = wp.get_mempool_used_mem_current(device) if wp.is_mempool_enabled(device) else None
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        result = lcewarp.run(scene, device=device, out_dir=out, overwrite=True)
        wall = time.perf_counter() - t0
    timer.restore()
    EquilibriumSolver.__init__ = original_init
    log = result.log
    sim_steps = log.substeps

    def row(cells: dict) -> dict:
        return dict.fromkeys(("phase", "calls", "s", "ms/step", "floor s", "% of floor"), "") | cells

    rows = [row({"phase": "Warp module load (all lcewarp kernels)", "s": f"{module_load:.2f}"})]
    build_total = 0.0
    for name, (calls, s) in sorted(timer.totals.items(), key=lambda kv: -kv[1][1]):
        if name.startswith("build"):
            build_total += s
            rows.append(row({"phase": name, "calls": calls, "s": f"{s:.2f}"}))
    solver = solvers[0] if solvers else None
    floor = floors(solver, log, timer.calls, bandwidth) if solver is not None else {}
    stepped = 0.0
    for name in (*STEP_PHASES, "derived outputs (XDMF)"):
        if name not in timer.totals:
            continue
        calls, s = timer.totals[name]
        stepped += s
        cells = {"phase": name, "calls": calls, "s": f"{s:.2f}", "ms/step": f"{1e3 * s / max(sim_steps, 1):.1f}"}
        if name in floor:
            cells |= {"floor s": f"{floor[name]:.3f}", "% of floor": f"{100 * floor[name] / s:.2g}"}
        rows.append(row(cells))
    other = wall - build_total - stepped
    rows.append(row({"phase": "outside the phases (Python, launches)", "s": f"{other:.2f}"}))
    if floor:
        rows.append(row({"phase": "floor of the step phases", "floor s": f"{sum(floor.values()):.2f}"}))
    m = solver.model if solver is not None else None
    size = f"{m.element_count:,} hexes, {m.node_count:,} nodes; " if m is not None else ""
    print_table(
        f"{scene.simulation.name}: {size}{len(result.time)} frames, {sim_steps} steps "
        f"({log.steady_skips} dark steps skipped), {log.newton_iterations} Newton / {log.cg_iterations} PCG / "
        f"{log.stiffness_assemblies} assemblies; run {wall:.2f} s (profiled), build {build_total:.2f} s; "
        f"copy bandwidth {bandwidth / 1e9:.0f} GB/s",
        rows,
    )
    if solver is not None and log.stiffness_assemblies:
        flop = FLOP_PER_HEX_ASSEMBLY * m.element_count * log.stiffness_assemblies
        print(
            f"assembly arithmetic: about {flop / 1e9:.0f} GFLOP in all, "
            f"{flop / max(timer.seconds('assembly'), 1e-9) / 1e12:.2f} TFLOP/s achieved (float64)"
        )
    if wp.get_device(device).is_cuda:
        used = wp.get_mempool_used_mem_high(device) if wp.is_mempool_enabled(device) else None
        if used is not None:
            print(f"peak device memory of the pool: {used / 2**30:.2f} GiB (before the run {free_before / 2**30:.2f})")
    print(f"frames complete: {result.complete}; tips at the end: mean |tip| {np.abs(result.tip[-1]).mean():.4f} um")


if __name__ == "__main__":
    main()
