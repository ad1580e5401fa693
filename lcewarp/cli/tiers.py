"""``lcewarp tiers SCENE...``: the analytic, discrete and FE models side by side, and the fit of
the discrete model to FE runs (lcewarp/reduced/tiers.py)."""

from __future__ import annotations

import json
from pathlib import Path

from lcewarp.cli.args import CONVENTIONS, add_device, add_out, add_set, existing_file, subcommand


def register(subparsers) -> None:
    from lcewarp.reduced.tiers import FIT_PARAMETERS, MODELS

    t = subcommand(
        subparsers,
        "tiers",
        help="run a scene with the analytic, discrete and FE models side by side (and fit Model 3)",
        epilog=CONVENTIONS,
    )
    t.add_argument("scenes", nargs="+", type=existing_file("scene file"), help="scene TOML file(s)")
    t.add_argument(
        "--models", nargs="+", default=list(MODELS), choices=MODELS, help="models to run (default: all three)"
    )
    add_set(t, "the scene for every model")
    add_out(t, "results")
    add_device(t)
    t.add_argument(
        "--fit",
        nargs="*",
        default=None,
        metavar="PARAM",
        help=f"fit discrete parameters to the FE runs of the scenes (default: {' '.join(FIT_PARAMETERS)})",
    )
    t.add_argument("--no-reuse", action="store_true", help="rerun FE even where a stored run of the same scene exists")
    t.set_defaults(func=_tiers_command)


def _print_tiers(tiers) -> None:
    s = tiers.summary()
    print(f"{tiers.name}:")
    for model, row in s["models"].items():
        extra = (
            f", rms to fem {row['rms_to_fem_um']:.3g} um (max {row['max_to_fem_um']:.3g})"
            if "rms_to_fem_um" in row
            else ""
        )
        print(f"  {model:9s} {row['wall_time_s']:9.3f} s wall on {row['device']}{extra}")
    for model, why in tiers.skipped.items():
        print(f"  {model:9s} skipped: {why}")
    for kind, p in tiers.files.items():
        print(f"  {kind}: {p}")


def _tiers_command(args) -> int:
    from lcewarp.reduced.tiers import FIT_PARAMETERS, fit_discrete, run_tiers
    from lcewarp.scene import load_scene

    out_dir = Path(args.out or "results")
    references = []
    for path in args.scenes:
        tiers = run_tiers(
            path, models=args.models, overrides=args.set, out_dir=out_dir, device=args.device, reuse=not args.no_reuse
        )
        _print_tiers(tiers)
        if "fem" in tiers.results:
            references.append((load_scene(path, args.set), tiers.results["fem"]))
    if args.fit is None:
        return 0
    if not references:
        print("lcewarp tiers --fit: no FE run to fit to (add fem to --models)")
        return 2
    fit = fit_discrete(references, args.fit or FIT_PARAMETERS)
    path = out_dir / "tiers-fit.json"
    path.write_text(json.dumps(fit.as_dict(), indent=2))
    print(
        f"discrete fit to {len(references)} FE run(s): rms {fit.initial_rms_um:.3g} -> {fit.rms_um:.3g} um "
        f"({fit.iterations} iterations, {fit.evaluations} evaluations, {fit.wall_time_s:.1f} s)"
    )
    for name, value in fit.parameters.items():
        print(f"  {name} = {value:.4g}  (start {fit.initial[name]:.4g})")
    print(f"  fit: {path}")
    return 0
