"""Run the registered benchmark cases and print one table.

    python -m benchmarks.run --list [--filter REGEX]
    python -m benchmarks.run [--filter REGEX] [--device cpu|cuda|cuda:N|auto] [--repeat N] [--out FILE]

Without --filter it runs the cases sized for the device (a CPU: the CPU-sized ones; a GPU: all).
The table's header names the device, Warp, the lcewarp commit and the date; each row gives the
median, least and largest wall time of one call (ms, the device synchronized before and after
every call) and the case's own figure. Rows are printed as each case ends (a run cut short keeps
what finished); --out writes the same text to FILE. Exit status 1 if a case failed, 2 for bad
arguments.
"""

from __future__ import annotations

import argparse
import gc
import platform
import re
import statistics
import sys
import time
import traceback

from benchmarks.cases import all_cases, select


def ms(seconds: float) -> str:
    """Milliseconds with at least three significant digits."""
    v = 1e3 * seconds
    return f"{v:.0f}" if v >= 100 else f"{v:.1f}" if v >= 10 else f"{v:.2f}" if v >= 1 else f"{v:.3f}"


class Table:
    """Fixed-width rows written to stdout and to an optional file as they come."""

    COLUMNS = (("case", 0), ("calls", 5), ("median ms", 10), ("min ms", 10), ("max ms", 10))

    def __init__(self, name_width: int, out_path: str | None):
        self.widths = [max(name_width, 4)] + [w for _, w in self.COLUMNS[1:]]
        self.file = open(out_path, "w") if out_path else None  # noqa: SIM115 (closed in close())

    def line(self, text: str = "") -> None:
        print(text, flush=True)
        if self.file:
            self.file.write(text + "\n")
            self.file.flush()

    def row(self, cells: list[str], rest: str) -> None:
        first = cells[0].ljust(self.widths[0])
        others = [c.rjust(w) for c, w in zip(cells[1:], self.widths[1:])]
        self.line(" | ".join([first, *others, rest]).rstrip())

    def header(self) -> None:
        self.row([name for name, _ in self.COLUMNS], "size; figure")
        self.line("-|-".join("-" * w for w in self.widths) + "-|-" + "-" * 13)

    def close(self) -> None:
        if self.file:
            self.file.close()


def header_line(device: str) -> str:
    import warp as wp

    from benchmarks.common import device_description, lcewarp_commit, lcewarp_source

    return (
        f"# lcewarp benchmarks | {device_description(device)} ({device}) | warp {wp.__version__} | "
        f"lcewarp {lcewarp_commit()}{lcewarp_source()} | {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} | "
        f"python {platform.python_version()}"
    )


def run_case(case, device: str, repeat: int | None) -> tuple[list[str], str, bool]:
    """(timing cells, size and figure, ok) of one case; a failure becomes the row's text."""
    from benchmarks.common import samples

    try:
        timed = case.setup(device)
        seconds = samples(timed.call, device, repeat or case.repeat, case.warmup)
        figure = timed.figure(seconds)
        text = "; ".join(t for t in (timed.size, figure) if t)
        cells = [str(len(seconds)), ms(statistics.median(seconds)), ms(min(seconds)), ms(max(seconds))]
        return cells, text, True
    except Exception as exc:  # noqa: BLE001 (one failing case must not lose the others' rows)
        traceback.print_exc(file=sys.stderr)
        return (
            ["-", "-", "-", "-"],
            f"FAILED: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}",
            False,
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.splitlines()[0])
    p.add_argument("-f", "--filter", default=None, help="regular expression searched in the case names")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N (default auto)")
    p.add_argument("--repeat", type=int, default=None, help="timed calls per case (default: each case's own)")
    p.add_argument("--out", default=None, help="also write the table to this file")
    p.add_argument("--list", action="store_true", help="list the cases (with --filter: the matching ones) and stop")
    a = p.parse_args(argv)
    if a.repeat is not None and a.repeat < 1:
        print("--repeat must be a whole number >= 1", file=sys.stderr)
        return 2
    if a.filter is not None:
        try:
            re.compile(a.filter)
        except re.error as exc:
            print(
                f"--filter is not a regular expression ({exc}): e.g. 'light/' or '^run/(1post|default)$'",
                file=sys.stderr,
            )
            return 2
    if a.list:
        cases = list(all_cases().values()) if a.filter is None else select(a.filter, "cuda")
        width = max((len(c.name) for c in cases), default=4)
        for c in cases:
            print(f"{c.name.ljust(width)}  {c.sized_for}  x{c.repeat:<3d} {c.measures}")
        return 0

    from benchmarks.common import setup

    try:
        device = setup(a.device)
    except ValueError as exc:
        print(f"--device: {exc}", file=sys.stderr)
        return 2
    cases = select(a.filter, device)
    if not cases:
        print(f"no case matches --filter {a.filter!r} (python -m benchmarks.run --list shows them)", file=sys.stderr)
        return 2
    table = Table(max(len(c.name) for c in cases), a.out)
    failed = 0
    try:
        table.line(header_line(device))
        table.line(
            "# wall per call in ms: median, min and max over the timed calls, after untimed warm-up calls, "
            "the device synchronized before and after each"
        )
        table.header()
        for case in cases:
            cells, text, ok = run_case(case, device, a.repeat)
            failed += not ok
            table.row([case.name, *cells], text)
            gc.collect()  # the case's arrays go before the next case allocates its own
    finally:
        table.close()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
