"""Pictures of a showcase run for the README: tip trajectories, a 3D snapshot at the end of the
light (the whole array, and the 4 x 4 posts at the corner that meets the light first), the
top-view pattern at 0, 40, 120 and 240 s, plus the USD stage's size if one exists.

    python -m benchmarks.showcase_pictures RUN_DIR OUT_DIR
    python -m benchmarks.showcase_pictures --tips RESULT.h5|TIPS.npz OUT.png

``--tips``: the array seen from above at 40, 80, 120 and 240 s, every post a dot at its rest
centre coloured by how far its tip has moved sideways, from a result or from an .npz of its
time, tip and rest_centers (what a run of 10,000 posts on a remote GPU sends back).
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


def tip_pattern(source: Path, out: Path, times=(40.0, 80.0, 120.0, 240.0)) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if source.suffix == ".npz":
        data = np.load(source)
        time, tip, centres = data["time"], data["tip"], data["rest_centers"][:, :2]
    else:
        with h5py.File(source, "r") as f:
            time, tip, centres = f["time"][...], f["tip"][...], f["rest_centers"][...][:, :2]
    sideways = np.linalg.norm(tip[:, :, :2], axis=2)
    norm = LogNorm(vmin=1e-3, vmax=max(float(sideways.max()), 1e-2))
    fig, axes = plt.subplots(1, len(times), figsize=(4.2 * len(times), 4.4), constrained_layout=True)
    for ax, t in zip(axes, times):
        k = int(np.argmin(np.abs(time - t)))
        dots = ax.scatter(centres[:, 0] / 1e3, centres[:, 1] / 1e3, c=np.maximum(sideways[k], 1e-3), s=1.0, norm=norm)
        ax.set_title(f"t = {time[k]:.0f} s" + (" (light on)" if time[k] <= 120.0 else " (dark)"))
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
    axes[0].set_ylabel("y (mm)")
    fig.colorbar(dots, ax=axes, label="sideways tip displacement (um)", shrink=0.85)
    fig.savefig(out, dpi=80)


def main():
    if sys.argv[1] == "--tips":
        tip_pattern(Path(sys.argv[2]), Path(sys.argv[3]))
        return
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
