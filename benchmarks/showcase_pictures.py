"""Pictures of a showcase run for the README: tip trajectories, a 3D snapshot at the end of the
light (the whole array, and the 4 x 4 posts at the corner that meets the light first), the
top-view pattern at 0, 40, 120 and 240 s, plus the USD stage's size if one exists.

    python -m benchmarks.showcase_pictures RUN_DIR OUT_DIR
"""

from __future__ import annotations

import sys
from pathlib import Path

import h5py
import numpy as np

from lcewarp.record.plots import plot_pattern, plot_snapshot


def lit_corner(h5, posts: int = 4):
    """(x_min, x_max, y_min, y_max) um around the posts x posts nearest the light's corner."""
    with h5py.File(h5, "r") as f:
        centres = f["rest_centers"][...][:, :2]
        d = f["lights/direction"][...][:, :2].mean(axis=0)
    corner = centres[np.argmin(centres @ d)]
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    spacing = gaps[gaps > 0].min()
    reach = (posts - 0.5) * spacing
    x = (corner[0] - spacing / 2, corner[0] + reach) if d[0] >= 0 else (corner[0] - reach, corner[0] + spacing / 2)
    y = (corner[1] - spacing / 2, corner[1] + reach) if d[1] >= 0 else (corner[1] - reach, corner[1] + spacing / 2)
    return (*x, *y), float(np.degrees(np.arctan2(-d[1], -d[0])))


def main():
    run_dir, out = Path(sys.argv[1]), Path(sys.argv[2])
    h5 = next(run_dir.glob("*.h5"))
    for png in run_dir.glob("*_trajectory.png"):
        (out / png.name).write_bytes(png.read_bytes())
    plot_snapshot(h5, 120.0, out / f"{h5.stem}_snapshot_120s.png")
    region, towards_light = lit_corner(h5)
    # Seen from the light's side, 20 deg round from it, so the lit faces and the shadowed posts behind show.
    plot_snapshot(
        h5, 120.0, out / f"{h5.stem}_corner_120s.png", elevation=18.0, azimuth=towards_light + 20.0, region=region
    )
    plot_pattern(h5, [0.0, 40.0, 120.0, 240.0], out / f"{h5.stem}_pattern.png")
    usds = list(run_dir.glob("*.usd*"))
    if usds:
        try:
            from pxr import Usd
        except ImportError:
            sys.exit("usd-core not installed here: no USD statistics")
        for usd in usds:
            st = Usd.Stage.Open(str(usd))
            print(
                usd.name,
                usd.stat().st_size // 2**20,
                "MiB, time codes",
                st.GetStartTimeCode(),
                "-",
                st.GetEndTimeCode(),
                ",",
                sum(1 for _ in st.Traverse()),
                "prims",
            )


if __name__ == "__main__":
    main()
