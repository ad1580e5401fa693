"""``lcewarp reproduce [PANEL ...]``: run the paper's panels, measure, judge and report them (see
:mod:`lcewarp.reproduce`).

    lcewarp reproduce --list                         # the panels, their figures and scene files
    lcewarp reproduce fig2 fig3ab --voxel 6          # two panels at 6 um: results/reproduce/6um/
    lcewarp reproduce                                # every panel at the scenes' own voxels

:func:`register` adds the sub-command to the ``lcewarp`` parser.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lcewarp.cli.args import CONVENTIONS, InputError, add_quiet, number, output_dir, output_file, subcommand


def register(subparsers) -> argparse.ArgumentParser:
    """Add ``reproduce`` to an ``add_subparsers()`` object; returns its parser."""
    p = subcommand(
        subparsers,
        "reproduce",
        help="run the paper's panels and report, panel by panel, whether each is reproduced",
        description="Run every scene of the chosen panels (all by default; sweeps expanded into their runs) one "
        "after the other on one device, measure each panel's numbers, judge them against the outcome the paper "
        "states, draw the figures and write the report. Finished runs are reused and interrupted ones continue, "
        "so the same command picks up where it stopped.",
        epilog=CONVENTIONS,
    )
    p.add_argument("panels", nargs="*", metavar="PANEL", help="panel ids (see --list; default: every panel)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto", help="default: auto")
    p.add_argument(
        "--voxel",
        type=number("--voxel", "um"),
        default=None,
        metavar="UM",
        help="voxel of every run (um; results then go to <out>/<voxel>um/; default: as each scene sets)",
    )
    p.add_argument(
        "--out", type=output_dir(), default=None, metavar="DIR", help="output folder (default: results/reproduce)"
    )
    p.add_argument(
        "--report",
        type=output_file("--report", (".md",)),
        default=None,
        metavar="PATH",
        help="the report (default: docs/reproduction.md; the figures go beside it, in docs/reproduction/)",
    )
    p.add_argument(
        "--scenes",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder of the panels' scene files (default: scenes/paper/ of the repository or the current directory)",
    )
    p.add_argument("--list", action="store_true", help="list the panels and their scene files; run nothing")
    add_quiet(p, "no progress bar for each run; only one line per run")
    p.set_defaults(func=run_command)
    return p


def list_panels() -> list[str]:
    from lcewarp.reproduce import PANELS

    width = max(len(i) for i in PANELS)
    lines = []
    for panel in PANELS.values():
        lines.append(f"{panel.id:<{width}}  {panel.figure}: {', '.join(panel.scenes)}")
        lines.append(f"{'':<{width}}  {panel.outcome}")
    return lines


def run_command(args) -> int:
    """0 once the report is written; 130 on Ctrl-C (run the same command again to continue)."""
    from lcewarp.reproduce import ReproduceError, reproduce, select
    from lcewarp.reproduce.api import DEFAULT_OUT, DEFAULT_REPORT
    from lcewarp.runner import RunInterrupted

    if args.list:
        try:
            select(args.panels)
        except ReproduceError as err:
            raise InputError(str(err)) from None
        print("\n".join(list_panels()))
        return 0
    try:
        report = reproduce(
            args.panels or None,
            device=args.device,
            voxel=args.voxel,
            out_dir=args.out or DEFAULT_OUT,
            report=args.report or DEFAULT_REPORT,
            scenes_dir=args.scenes,
            progress=not args.quiet,
        )
    except ReproduceError as err:
        raise InputError(str(err)) from None
    except RunInterrupted as stop:
        print(f"interrupted: {stop}; run the same command again to continue", file=sys.stderr)
        return 130
    width = max(len(p.id) for p in report.panels)
    for p in report.panels:
        print(f"  {p.id:<{width}}  {p.verdict}: {p.reason}")
    return 0
