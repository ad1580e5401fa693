"""Wall time per step with the effects chosen by the scene (auto) versus everything forced on.

    python benchmarks/bench_effects.py --device cuda

Cases: a lone dancing post under horizontal light (auto: no BVH at all) and a 4 x 4 array of
widely spaced posts lit across a row (auto: the BVH stays off where no ray can meet another
post), each for 10 steps of 1 s after 2 warm-up steps.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import warp as wp  # noqa: E402
from common import device_line, print_table, setup  # noqa: E402

from lcewarp.runner import build  # noqa: E402
from lcewarp.scene import load_scene  # noqa: E402
from lcewarp.state import State  # noqa: E402

FORCED = ["effects.shadowing=true", "effects.self_shadowing=true", "effects.skip_steady=false"]


def scene(kind: str, device: str):
    if kind == "lone post":
        structures = [{"type": "post", "size": 30.0, "height": 150.0, "director": {"theta": 52.0, "phi": 90.0}}]
    else:
        structures = [
            {
                "type": "post",
                "size": 30.0,
                "height": 150.0,
                "center": [300.0 * (k % 4), 300.0 * (k // 4)],
                "name": f"p{k}",
            }
            for k in range(16)
        ]
    return {
        "simulation": {"duration": 20.0, "dt": 1.0, "device": device},
        "structures": structures,
        "lights": [{"direction": [0.0, -1.0, 0.0], "intensity": 115.0}],
        "output": {"usd": False, "xdmf": False, "plots": False},
    }


def per_step(data, overrides, device):
    setup_ = build(load_scene(data, overrides), device)
    sim, state = setup_.simulation, State(setup_.model)
    for _ in range(2):
        sim.step(state, 1.0)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(10):
        sim.step(state, 1.0)
    wp.synchronize_device(device)
    ran = [k for k, v in setup_.effects.items() if v["ran"]]
    return (time.perf_counter() - t0) / 10, ran


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--cases", default="lone post,16 posts, 300 um apart", help="which scenes, ';'-separated")
    a = p.parse_args()
    device = setup(a.device)
    rows = []
    for kind in a.cases.replace("post,16", "post;16").split(";"):
        auto, ran = per_step(scene(kind, device), [], device)
        forced, _ = per_step(scene(kind, device), FORCED, device)
        rows.append(
            {
                "scene": kind,
                "auto ms/step": f"{1e3 * auto:.1f}",
                "all on ms/step": f"{1e3 * forced:.1f}",
                "auto ran": ", ".join(k for k in ran if "shadow" in k) or "no BVH",
            }
        )
    print(device_line(device))
    print_table("effects: auto versus forced on (3 um voxels, dt = 1 s)", rows)


if __name__ == "__main__":
    main()
