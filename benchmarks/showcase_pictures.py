"""Pictures of a showcase run for the README: tip trajectories, a 3D snapshot at the end of the
light and the top-view pattern at 0, 40, 120 and 240 s, plus the USD stage's size if one exists.

    python benchmarks/showcase_pictures.py RUN_DIR OUT_DIR
"""

from __future__ import annotations

import sys
from pathlib import Path

from lcewarp.record.plots import plot_pattern, plot_snapshot


def main():
    run_dir, out = Path(sys.argv[1]), Path(sys.argv[2])
    h5 = next(run_dir.glob("*.h5"))
    for png in run_dir.glob("*_trajectory.png"):
        (out / png.name).write_bytes(png.read_bytes())
    plot_snapshot(h5, 120.0, out / f"{h5.stem}_snapshot_120s.png")
    plot_pattern(h5, [0.0, 40.0, 120.0, 240.0], out / f"{h5.stem}_pattern.png")
    usds = list(run_dir.glob("*.usd*"))
    if usds:
        try:
            from pxr import Usd
        except ImportError:
            sys.exit("usd-core not installed here: no USD statistics")
        for usd in usds:
            st = Usd.Stage.Open(str(usd))
            print(usd.name, usd.stat().st_size // 2**20, "MiB, time codes", st.GetStartTimeCode(), "-", st.GetEndTimeCode(),
                  ",", sum(1 for _ in st.Traverse()), "prims")


if __name__ == "__main__":
    main()
