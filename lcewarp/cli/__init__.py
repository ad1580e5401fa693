"""Command line: ``lcewarp run | check | plot | export-usd | export-xdmf | track | compare``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _run(args) -> int:
    from lcewarp.runner import RunInterrupted, run
    from lcewarp.scene import load_scene

    scene = load_scene(args.scene, args.set)
    from lcewarp.simulation import StepFailed

    try:
        result = run(scene, device=args.device, out_dir=args.out, resume=args.resume, progress=not args.quiet)
    except RunInterrupted as stop:
        print(f"interrupted: {stop}; {len(stop.result.time)} frames kept; continue with --resume", file=sys.stderr)
        return 130
    except StepFailed as err:
        print(f"lcewarp: the run stopped: {err}", file=sys.stderr)
        return 1
    ran = ", ".join(k for k, v in result.effects.items() if v["ran"])
    skipped = ", ".join(f"{k} ({v['why']})" for k, v in result.effects.items() if not v["ran"])
    print(f"{result.name}: {len(result.time)} frames, {result.wall_time:.1f} s wall on {result.device}")
    print(f"  ran: {ran}" + (f"; not run: {skipped}" if skipped else ""))
    sim = scene.simulation
    if sim.model == "fem":
        transport = sim.light_transport
        shadows = any(result.effects.get(k, {}).get("ran") for k in ("inter_shadowing", "self_shadowing"))
        if transport == "surface_march" and not shadows:
            transport += " = the march (no shadowing to follow)"
        print(
            f"  methods: light transport {transport}, cutoff {sim.light_cutoff:g} I0, coupling {sim.coupling}, "
            f"{sim.preconditioner} preconditioner, {sim.stiffness_precision} stiffness, rtol {sim.rtol:g}"
        )
    log = result.log
    if log is not None and log.mechanics_solves:
        print(
            f"  mechanics: {log.mechanics_solves} equilibrium solves, {log.newton_iterations} Newton / "
            f"{log.cg_iterations} PCG iterations, {log.extrapolated_starts} started from the extrapolated shape"
        )
    if log is not None and log.subdivisions:
        print(f"  {len(log.subdivisions)} step(s) were subdivided after a failed equilibrium solve")
    if log is not None and log.step_warnings:
        t, dt, e = max(log.step_warnings, key=lambda w: w[2])
        print(
            f"  warning: dt = {dt:g} s may be too large: the light changed so fast that a step's n_t error is "
            f"estimated at {e:.3f} (t = {t:g} s, {len(log.step_warnings)} step(s) above {0.02}); try a smaller "
            'simulation.dt or coupling = "predictor-corrector"',
            file=sys.stderr,
        )
    for kind, path in result.files.items():
        for p in path if isinstance(path, list) else [path]:
            print(f"  {kind}: {p}")
    return 0


def _check(args) -> int:
    from lcewarp.scene import load_scene

    for path in args.scenes:
        scene = load_scene(path, args.set)
        print(
            f"{path}: ok ({len(scene.structure_names())} structure(s), {len(scene.lights)} light(s), "
            f"{scene.simulation.duration:g} s at dt = {scene.simulation.dt:g} s)"
        )
    return 0


def _plot(args) -> int:
    from lcewarp.record.plots import plot_result

    for p in plot_result(args.result):
        print(p)
    return 0


def _export_usd(args) -> int:
    from lcewarp.record.usd import write_usd

    print(write_usd(args.result, args.output, frame_stride=args.stride))
    return 0


def _export_xdmf(args) -> int:
    from lcewarp.record.xdmf import write_xdmf

    print(write_xdmf(args.result))
    return 0


def _existing_file(value: str) -> str:
    if not Path(value).is_file():
        raise argparse.ArgumentTypeError(f"{value!r} does not exist")
    return value


def _positive_int(value: str) -> int:
    v = int(value)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value!r}")
    return v


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lcewarp", description="Light-driven LCE microstructures on NVIDIA Warp")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene and write its results")
    r.add_argument("scene", type=_existing_file, help="scene TOML file")
    r.add_argument("--device", default=None, help="auto | cpu | cuda | cuda:N (default: the scene's)")
    r.add_argument("--out", default=None, help="output folder (default: the scene's output.dir)")
    r.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a scene value, e.g. simulation.dt=0.5"
    )
    r.add_argument("--resume", action="store_true", help="continue an interrupted run from its last frame")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_run)

    c = sub.add_parser("check", help="validate scene files without running them")
    c.add_argument("scenes", nargs="+", type=_existing_file)
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    c.set_defaults(func=_check)

    pl = sub.add_parser("plot", help="redo the plots of a result file")
    pl.add_argument("result", type=_existing_file)
    pl.set_defaults(func=_plot)

    u = sub.add_parser("export-usd", help="write the animated USD stage of a result file")
    u.add_argument("result", type=_existing_file)
    u.add_argument("-o", "--output", default=None, help=".usda or .usdc path (default: beside the result)")
    u.add_argument("--stride", type=_positive_int, default=1, help="keep every N-th frame")
    u.set_defaults(func=_export_usd)

    x = sub.add_parser("export-xdmf", help="write the XDMF sidecar (ParaView) of a result file")
    x.add_argument("result", type=_existing_file)
    x.set_defaults(func=_export_xdmf)

    from lcewarp import study, sweep_cli, tracking_cli
    from lcewarp.reduced import tiers

    tracking_cli.register(sub)
    study.register(sub)
    sweep_cli.register(sub)
    tiers.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from lcewarp.scene import SceneError

    args = parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SceneError as err:
        print(f"lcewarp: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
