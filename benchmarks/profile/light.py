"""Where the light update's time goes: each kernel alone, the march with and without its BVH
queries, a bare BVH cast of one ray per node, and the BVH and launch settings.

    python -m benchmarks.profile.light --device cuda --posts 400

The scene is the run's light of the light/<N>posts cases: circular posts at 75 um, fresh material,
the lamp pair horizontal along the row axis, self-shadowing off. Each time is the median of
synchronized repeats of one launch (ms). "hexes" and "BVH casts" are per ray (last light);
"warp efficiency" is the mean over warps of 32 consecutive rays of mean/max work (hexes + casts):
below 1 where rays of one warp differ in length.
"""

from __future__ import annotations

import argparse

import numpy as np
import warp as wp

from benchmarks.common import (
    BOUNDS_CHUNK,
    MIN_RAYS_PER_THREAD,
    LightTransport,
    Model,
    State,
    copy_bandwidth,
    cpu_chunks,
    device_line,
    lamp_pair,
    optics,
    post_array_mesh,
    print_table,
    setup,
    timed,
)


@wp.kernel(enable_backward=False)
def bare_cast(points: wp.array(dtype=wp.vec3), bvh: wp.uint64, direction: wp.vec3, hit_t: wp.array(dtype=wp.float32)):
    """One BVH ray cast per node: the floor of any march that casts once per ray."""
    i = wp.tid()
    q = wp.mesh_query_ray(bvh, points[i] + 1.0e-4 * direction, direction, 1.0e7)
    hit_t[i] = wp.where(q.result, q.t, -1.0)


def warp_efficiency(work: np.ndarray) -> float:
    pad = (-len(work)) % 32
    w = np.concatenate([work, np.zeros(pad, work.dtype)]).reshape(-1, 32).astype(np.float64)
    return float(w.sum() / (32.0 * w.max(axis=1).sum()))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, default=400)
    p.add_argument("--direction", type=float, nargs=3, default=[1.0, 0.0, 0.0])
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument(
        "--constructors",
        default="lbvh,sah,median,cubql",
        help="BVH constructors of the last table (none: skip it; sah and median build on the host, slowly)",
    )
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    model = Model(post_array_mesh(a.posts, spacing=75.0, shape="circle"), device=device)
    state = State(model)
    lights = lamp_pair(tuple(a.direction), 42.0)
    light = LightTransport(model, lights, self_shadowing=False)
    light.update(state, 0.0)
    n = model.node_count
    hexes = light.path_steps.numpy().copy()
    casts = light.bvh_queries.numpy().copy()
    print(
        f"{a.posts} posts, {n} nodes, {len(model.mesh.boundary_quads) * 2} boundary triangles; per ray (light 2): "
        f"hexes mean {hexes.mean():.1f} max {hexes.max()}, BVH casts mean {casts.mean():.2f} max {casts.max()}, "
        f"warp efficiency {warp_efficiency(hexes + casts):.2f}"
    )

    def launch(kernel, inputs, outputs, block_dim=256):
        return lambda: wp.launch(kernel, dim=n, inputs=inputs, outputs=outputs, device=device, block_dim=block_dim)

    m = model
    march_out = light.march_outputs(1)
    hit_t = wp.zeros(n, dtype=wp.float32, device=device)
    rows = []

    def row(what, fn, note=""):
        rows.append({"part": what, "ms": f"{1e3 * timed(fn, device, repeats=a.repeats):.3f}", "note": note})

    row("whole update (2 lights)", lambda: (light.invalidate(), light.update(state, 0.0)))
    row("float32 points", launch(optics.boundary_points_f32, [state.positions], [light.points]))
    row(
        "attenuation",
        lambda: wp.launch(
            optics.element_attenuation,
            dim=m.element_count,
            inputs=[m.hexes, state.trans_fraction, 1.0 / m.material.beer_length, 1],
            outputs=[light.attenuation],
            device=device,
        ),
    )
    row("BVH refit", light.bvh.refit)
    # The per-structure bounds (lights that skip their own post's box): nodes per thread against
    # threads in flight and atomics per structure.
    for chunk in (256, 64, 32, 16) if light.skips_own_bounds else ():
        row(
            f"structure bounds, {chunk} nodes a thread",
            lambda chunk=chunk: light._structure_bounds(chunk),
            "the run's" if chunk == BOUNDS_CHUNK else "",
        )
    march = launch(optics.march_optical_depth, light.march_inputs(1) + [0], march_out)
    row("march, 1 light", march)
    if device == "cpu":
        row(
            "march, 1 light, one thread per core",
            lambda: light._march(1),
            f"{len(cpu_chunks(n, MIN_RAYS_PER_THREAD))} threads",
        )
    no_bvh = launch(optics.march_optical_depth, light.march_inputs(1, use_bvh=False) + [0], march_out)
    no_bvh()
    row(
        "march without BVH, 1 light",
        no_bvh,
        f"hexes mean {light.path_steps.numpy().mean():.1f}: rays end where they leave their post",
    )
    row(
        "bare BVH cast, 1 per node",
        launch(bare_cast, [light.points, light.bvh.id, wp.vec3(*lights[1].toward_light)], [hit_t]),
    )
    for block_dim in (64, 128):
        row(
            f"march, 1 light, block_dim {block_dim}",
            launch(optics.march_optical_depth, light.march_inputs(1) + [0], march_out, block_dim),
        )
    row("intensity sum", launch(optics.accumulate_intensity, [light.optical_depth[1], 21.0], [state.intensity]))
    print_table("light update, one kernel at a time", rows)

    # Roofline of the march: each hex step gathers the hex's 8 corner indices (32 B) and float32
    # corners (96 B), its 6 face neighbours (24 B) and its attenuation (8 B); a BVH cast is counted
    # apart. The gathered bytes per second against the measured copy bandwidth bound how far a
    # layout change could take the march.
    march()
    hex_steps = float(light.path_steps.numpy().sum())
    casts_total = float(light.bvh_queries.numpy().sum())
    march_s = timed(march, device, repeats=a.repeats)
    bare_s = timed(
        launch(bare_cast, [light.points, light.bvh.id, wp.vec3(*lights[1].toward_light)], [hit_t]),
        device,
        repeats=a.repeats,
    )
    cast_s = casts_total / n * bare_s
    bandwidth = copy_bandwidth(device, 256)
    gathered = 160.0 * hex_steps / max(march_s - cast_s, 1e-9)
    rest_ms = 1e3 * (march_s - cast_s)
    print(
        f"\nroofline (1 light): {hex_steps:.3g} hex steps and {casts_total:.3g} BVH casts in {1e3 * march_s:.2f} ms; "
        f"the casts at the bare-cast rate would take {1e3 * cast_s:.2f} ms; the rest, {rest_ms:.2f} ms, "
        f"gathers {gathered / 1e9:.0f} GB/s at 160 B per hex step = {100 * gathered / bandwidth:.0f}% of the measured "
        f"copy bandwidth ({bandwidth / 1e9:.0f} GB/s)"
    )

    rows = []
    reference = light.optical_depth[1].numpy().copy()
    for constructor in [c for c in a.constructors.split(",") if c and c != "none"]:
        for leaf in (None, 1, 2, 4, 8):
            if constructor != "lbvh" and leaf is not None and leaf != 4:
                continue
            if device == "cpu" and constructor in ("lbvh", "cubql"):
                continue
            try:
                other = LightTransport(model, lights, self_shadowing=False, bvh_constructor=constructor)
                if leaf is not None:
                    other.bvh = wp.Mesh(
                        points=other.points,
                        indices=m.boundary_triangles,
                        bvh_constructor=constructor,
                        bvh_leaf_size=leaf,
                    )
            except Exception as exc:  # noqa: BLE001 (a constructor this Warp build lacks)
                rows.append(
                    {
                        "BVH": constructor,
                        "leaf": leaf,
                        "march ms": "-",
                        "bare cast ms": "-",
                        "refit ms": "-",
                        "depths differ (nodes)": f"{type(exc).__name__}: {exc}"[:60],
                    }
                )
                continue
            other.update(state, 0.0)
            out = other.march_outputs(1)
            wp.launch(optics.march_optical_depth, dim=n, inputs=other.march_inputs(1) + [0], outputs=out, device=device)
            differ = int((np.abs(other.optical_depth[1].numpy() - reference) > 1e-4).sum())
            march_other = launch(optics.march_optical_depth, other.march_inputs(1) + [0], out)
            cast_other = launch(bare_cast, [other.points, other.bvh.id, wp.vec3(*lights[1].toward_light)], [hit_t])
            rows.append(
                {
                    "BVH": constructor,
                    "leaf": leaf or "default",
                    "march ms": f"{1e3 * timed(march_other, device, repeats=a.repeats):.3f}",
                    "bare cast ms": f"{1e3 * timed(cast_other, device, repeats=a.repeats):.3f}",
                    "refit ms": f"{1e3 * timed(other.bvh.refit, device, repeats=a.repeats):.3f}",
                    "depths differ (nodes)": differ,
                }
            )
    print_table(
        "BVH constructors and leaf sizes (march of 1 light; depths compared with the default tree at 1e-4)", rows
    )


if __name__ == "__main__":
    main()
