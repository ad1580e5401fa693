"""``lcewarp plot | export-usd | export-xdmf RESULT.h5``: files made again from a result.

A result is an HDF5 file written by ``lcewarp run`` (lcewarp/record/LAYOUT.md); anything else
is refused in one line before a reader opens it.
"""

from __future__ import annotations

from pathlib import Path

from lcewarp.cli.args import CONVENTIONS, InputError, add_out, existing_file, integer, output_file, subcommand


def result_file(path: Path) -> Path:
    """``path`` if it is an lcewarp result file, else InputError saying what it is."""
    import h5py

    from lcewarp.record.hdf5 import open_for_reading

    if not h5py.is_hdf5(path):
        raise InputError(f"{path} is not an HDF5 file (a result of lcewarp run, .h5)")
    try:
        with open_for_reading(path) as f:
            kind = f.attrs.get("format", "")
            kind = kind.decode() if isinstance(kind, bytes) else str(kind)
            has_frames = "time" in f and "surface_positions" in f
    except OSError as err:
        raise InputError(f"{path} cannot be read as HDF5: {err}") from None
    if kind != "lcewarp-result" or not has_frames:
        what = f"its format is {kind!r}" if kind else "it has no lcewarp format attribute"
        raise InputError(f"{path} is not an lcewarp result ({what}; lcewarp run writes results)")
    return path


def register(subparsers) -> None:
    result = existing_file("result file")
    pl = subcommand(subparsers, "plot", help="redo the plots of a result file", epilog=CONVENTIONS)
    pl.add_argument("result", type=result, help="result HDF5 file (.h5)")
    add_out(pl, "beside the result")
    pl.set_defaults(func=_plot)

    u = subcommand(subparsers, "export-usd", help="write the animated USD stage of a result file", epilog=CONVENTIONS)
    u.add_argument("result", type=result, help="result HDF5 file (.h5)")
    u.add_argument(
        "-o",
        "--output",
        type=output_file("-o/--output", (".usd", ".usda", ".usdc")),
        default=None,
        metavar="FILE",
        help=".usd, .usda or .usdc file (default: beside the result, .usda while small, else .usdc)",
    )
    u.add_argument("--stride", type=integer("--stride"), default=1, metavar="N", help="keep every N-th frame")
    u.set_defaults(func=_export_usd)

    x = subcommand(
        subparsers, "export-xdmf", help="write the XDMF sidecar (ParaView) of a result file", epilog=CONVENTIONS
    )
    x.add_argument("result", type=result, help="result HDF5 file (.h5)")
    x.add_argument(
        "-o",
        "--output",
        type=output_file("-o/--output", (".xdmf", ".xmf")),
        default=None,
        metavar="FILE",
        help=".xdmf file (default: beside the result)",
    )
    x.set_defaults(func=_export_xdmf)


def _plot(args) -> int:
    from lcewarp.record.plots import plot_result

    source = result_file(args.result)
    prefix = None if args.out is None else Path(args.out) / source.stem
    for p in plot_result(source, prefix):
        print(p)
    return 0


def _export_usd(args) -> int:
    from lcewarp.record.usd import write_usd

    print(write_usd(result_file(args.result), args.output, frame_stride=args.stride))
    return 0


def _export_xdmf(args) -> int:
    from lcewarp.record.xdmf import write_xdmf

    print(write_xdmf(result_file(args.result), args.output))
    return 0
