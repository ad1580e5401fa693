"""``lcewarp study SCENE``: accuracy against wall time across a ladder of settings (lcewarp/study.py)."""

from __future__ import annotations

import argparse

from lcewarp.cli.args import CONVENTIONS, add_device, add_out, add_set, existing_file, subcommand


def _knobs(text: str) -> list[str]:
    from lcewarp.study import KNOBS

    knobs = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in knobs if k not in KNOBS]
    if bad or not knobs:
        raise argparse.ArgumentTypeError(f"--knobs {','.join(bad) or text!r}: use a comma list of {', '.join(KNOBS)}")
    return knobs


def register(subparsers) -> None:
    from lcewarp.study import KNOBS

    p = subcommand(
        subparsers,
        "study",
        help="accuracy against wall time across a ladder of settings",
        description="Run a scene across a ladder of each knob (the others at the scene's values) and write "
        "<out>/<name>_study.csv and _study.png: each run's error against its ladder's most accurate run, and "
        "its wall time.",
        epilog=CONVENTIONS,
    )
    p.add_argument("scene", type=existing_file("scene file"), help="scene TOML file")
    p.add_argument(
        "--knobs", type=_knobs, default=_knobs("voxel,dt,rtol,coupling"), help=f"comma list of {', '.join(KNOBS)}"
    )
    add_device(p)
    add_out(p, "results")
    add_set(p, "the scene for every run")
    p.set_defaults(func=_study_command)


def _study_command(args) -> int:
    from lcewarp.study import run_study

    run_study(args.scene, args.knobs, args.device, args.out or "results", args.set)
    return 0
