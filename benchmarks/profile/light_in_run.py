"""Light update time inside a run (the run/<N>posts cases' scene), step by step, with hexes per ray.

    python -m benchmarks.profile.light_in_run --device cuda --posts 400 [--steps 3] [--dt 1] [--direction 1 0 0]

The run/<N>posts cases time the light stage of whole steps; this shows each step's light update alone
(synchronized, best of 3) and the march's hexes per ray, to see how the deformed shape and the
bleaching change its cost. On CUDA each step also lists its kernels in launch order (CUDA activity
time: the surface march's two stages per light) and each light's steps per ray.

--warp-model (any device, for the surface march) also prints what the first stage costs a GPU in
a model: its rays in the GPU's launch order (LightTransport.order_first_stage with gpu_order, the
ties sorted at the current shape), in warps of 32, each warp costing its longest ray, a BVH cast
weighing 8 hexes; the sum over warps and the longest warp (the serial tail). On the CPU this shows
what a GPU run would.

--decompose times light 0's first stage (the surface march's, the one that grows as the posts
bend) in variants that tell why it grows: without its BVH casts; with the fresh material's
attenuation on the current shape; on the rest shape with the current attenuation; with a BVH
built anew on the current shape instead of refit; each of its three GPU-order blocks alone; in
the GPU order recomputed for the current shape; and a bare BVH cast from each of its nodes on the
current and the rest shape (median of 5 synchronized launches, ms).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import warp as wp

from benchmarks.common import (
    State,
    array_scene,
    build,
    default_light_transport,
    device_line,
    launch_rows,
    load_scene,
    optics,
    rest_unit_normals,
    setup,
    timed,
)


def warp_model(light, j: int, order: wp.array) -> tuple[float, float]:
    """(sum over warps, longest warp) of light j's surface-march first stage launched in `order`:
    per warp of 32 its longest ray, in hexes + 8 x BVH casts."""
    scratch = light._scratch_of(j)
    scratch.path_steps.zero_()
    scratch.bvh_queries.zero_()
    inputs = light.march_inputs(j, stage=optics.SURFACE_RAYS)
    inputs[-1] = order
    launch_rows(optics.march_surface_rays, order.shape[0], inputs, light.march_outputs(j), light.model.device)
    nodes = order.numpy()
    cost = (scratch.path_steps.numpy() + 8 * scratch.bvh_queries.numpy())[nodes].astype(float)
    warps = np.concatenate([cost, np.zeros((-len(cost)) % 32)]).reshape(-1, 32).max(axis=1)
    return float(warps.sum()), float(warps.max())


@wp.kernel(enable_backward=False)
def cast_from_nodes(
    points: wp.array(dtype=wp.vec3),
    nodes: wp.array(dtype=wp.int32),
    bvh: wp.uint64,
    direction: wp.vec3,
    hit_t: wp.array(dtype=wp.float32),
):
    """One BVH ray cast from each node of `nodes` toward the light (what one cast costs)."""
    i = nodes[wp.tid()]
    q = wp.mesh_query_ray(bvh, points[i] + 1.0e-4 * direction, direction, 1.0e7)
    hit_t[i] = wp.where(q.result, q.t, -1.0)


def decompose(
    light, state, boundary: np.ndarray, rest_points: wp.array, rest_bvh: wp.Mesh, rest_blocks: np.ndarray
) -> str:
    """Light 0's first-stage time (ms) in the variants of --decompose, at the current state;
    boundary: the boundary nodes in index order, rest_blocks: the GPU-order block of each at rest
    (LightTransport._surface_blocks)."""
    m, j = light.model, 0
    light._prepare(state)
    base = light.march_inputs(j, stage=optics.SURFACE_RAYS)
    outputs = light.march_outputs(j)
    order = base[-1]

    def stage(points=None, attenuation=None, bvh=None, use_bvh=None, nodes=None) -> float:
        # march_inputs' positions: the transport's settings 2 (a fresh struct: its BVH and
        # use_bvh), points 4, attenuation 5, nodes last
        inputs = light.march_inputs(j, stage=optics.SURFACE_RAYS)
        for name, value in (("bvh", bvh), ("use_bvh", use_bvh)):
            if value is not None:
                setattr(inputs[2], name, value)
        for index, value in ((4, points), (5, attenuation), (-1, nodes)):
            if value is not None:
                inputs[index] = value
        rows = inputs[-1].shape[0]
        return 1e3 * timed(lambda: launch_rows(optics.march_surface_rays, rows, inputs, outputs, m.device), m.device)

    fresh = wp.zeros_like(light.attenuation)
    wp.launch(
        optics.element_attenuation,
        dim=m.element_count,
        inputs=[m.hexes, wp.ones(m.node_count, dtype=wp.float64, device=m.device), 1.0 / m.material.beer_length, 1],
        outputs=[fresh],
        device=m.device,
    )
    rebuilt = wp.Mesh(points=wp.clone(light.points), indices=m.boundary_triangles, bvh_constructor="sah")
    rows = {
        "as run": stage(),
        "without BVH casts": stage(use_bvh=0),
        "fresh attenuation": stage(attenuation=fresh),
        "rest shape": stage(points=rest_points, bvh=rest_bvh.id),
        "BVH rebuilt": stage(points=rebuilt.points, bvh=rebuilt.id),
    }
    nodes = order.numpy()
    block_of_run = rest_blocks[np.searchsorted(boundary, nodes)]
    for b in range(3):
        sub = nodes[block_of_run == b]
        rows[f"block {b} ({len(sub)} nodes)"] = (
            stage(nodes=wp.array(sub, dtype=wp.int32, device=m.device)) if len(sub) else 0.0
        )
    block_now = light._surface_blocks(boundary, light.lights[j], rest_unit_normals(m.mesh))
    rows[f"GPU order of this shape ({int((block_now != rest_blocks).sum())} nodes change block)"] = stage(
        nodes=wp.array(boundary[np.argsort(block_now, kind="stable")], dtype=wp.int32, device=m.device)
    )
    hit = wp.zeros(m.node_count, dtype=wp.float32, device=m.device)
    w = wp.vec3(*light.lights[j].toward_light)
    for name, points, bvh in (
        ("bare casts", light.points, light.bvh),
        ("bare casts, rest shape", rest_points, rest_bvh),
    ):
        rows[name] = 1e3 * timed(
            lambda points=points, bvh=bvh: wp.launch(
                cast_from_nodes, dim=order.shape[0], inputs=[points, order, bvh.id, w], outputs=[hit], device=m.device
            ),
            m.device,
        )
    light.invalidate()
    return ", ".join(f"{k} {v:.3f}" for k, v in rows.items())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--posts", type=int, default=400)
    p.add_argument("--steps", type=int, default=3)
    p.add_argument(
        "--dt", type=float, default=1.0, help="s per lit step between light updates (larger: bent posts sooner)"
    )
    p.add_argument("--direction", type=float, nargs=3, default=[1.0, 0.0, 0.0])
    p.add_argument(
        "--transport",
        default=default_light_transport(),
        help="simulation.light_transport (march, surface_march, recursion; default: a scene's)",
    )
    p.add_argument("--light-cutoff", type=float, default=None, help="simulation.light_cutoff (default: the scene's)")
    p.add_argument("--warp-model", action="store_true", help="the surface march's first stage in a GPU warp model")
    p.add_argument("--decompose", action="store_true", help="light 0's first stage in variants (see above)")
    p.add_argument(
        "--one-light-at-a-time",
        action="store_true",
        help="CUDA: march the lights in turn on one stream (the A/B of LightTransport.concurrent)",
    )
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device), f"light transport {a.transport}")
    scene = array_scene(
        a.posts, dt=a.dt, duration=(2 * a.steps + 1) * a.dt, light_transport=a.transport, direction=a.direction
    )
    if a.light_cutoff is not None:
        scene["simulation"]["light_cutoff"] = a.light_cutoff
    s = build(load_scene(scene), device)
    sim, light = s.simulation, s.simulation.light
    if a.one_light_at_a_time:
        light.concurrent = False
    print(f"lights marched {'at once, a stream each' if light.concurrent else 'in turn'}")
    state = State(s.model)
    # Where long rays start: on a top face, a side face, or inside (the run's lamp is horizontal, so
    # a top-face node's ray runs in the plane of its post's top face).
    rest = s.model.rest_positions.numpy()
    mesh = s.model.mesh
    top = np.zeros(len(rest), dtype=bool)
    for p in range(mesh.structure_count):
        n0, n1 = mesh.node_offsets[p], mesh.node_offsets[p + 1]
        top[n0:n1] = np.isclose(rest[n0:n1, 2], rest[n0:n1, 2].max())
    boundary_nodes = np.unique(mesh.boundary_quads).astype(np.int32)
    boundary = np.zeros(len(rest), dtype=bool)
    boundary[boundary_nodes] = True
    where = {"top face": top, "other boundary": boundary & ~top, "interior": ~boundary}
    if a.warp_model and light.surface_stages:
        light.order_first_stage(gpu_order=True)  # what a GPU runs (the CUDA default)
    if a.decompose:
        if not light.surface_stages:
            sys.exit("--decompose needs the surface march with a BVH")
        rest_points = wp.clone(light.points)
        rest_bvh = wp.Mesh(points=rest_points, indices=s.model.boundary_triangles, bvh_constructor="sah")
        rest_blocks = light._surface_blocks(boundary_nodes, light.lights[0], rest_unit_normals(s.model.mesh))
    for k in range(a.steps + 1):
        best = 1e9
        for _ in range(3):
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            light.invalidate()
            light.update(state, k * a.dt)
            wp.synchronize_device(device)
            best = min(best, time.perf_counter() - t0)
        steps = light.path_steps.numpy() + light.bvh_queries.numpy()
        print(
            f"t = {k * a.dt:g} s: light update {1e3 * best:.2f} ms, steps per ray (hexes + BVH casts, last light) mean "
            f"{steps.mean():.1f} max {steps.max()}, of which BVH casts mean {light.bvh_queries.numpy().mean():.2f}; "
            f"rays over 200 steps: {(steps > 200).sum()}",
            flush=True,
        )
        for name, mask in where.items():
            sub = steps[mask]
            print(
                f"    {name:14s}: {mask.sum():8d} nodes, steps mean {sub.mean():6.1f} max {sub.max():5d}, "
                f"over 200: {(sub > 200).sum()}",
                flush=True,
            )
        if wp.get_device(device).is_cuda:
            light.invalidate()
            with wp.ScopedTimer("light", cuda_filter=wp.TIMING_KERNEL, synchronize=True, print=False) as timer:
                light.update(state, k * a.dt)
            print(
                "    kernels (ms): "
                + ", ".join(f"{r.name.replace('forward kernel ', '')} {r.elapsed:.3f}" for r in timer.timing_results),
                flush=True,
            )
        light._prepare(state)
        for j in range(len(light.lights)):
            light._march(j)
            per = light.path_steps.numpy() + light.bvh_queries.numpy()
            print(
                f"    light {j}: steps per ray mean {per.mean():.2f} max {per.max()}, over 100: {(per > 100).sum()}",
                flush=True,
            )
        if a.warp_model and light.surface_stages:
            print(
                "    warp model of the first stage (GPU order): "
                + "; ".join(
                    f"light {j}: warp sum {w[0]:.3g}, longest warp {w[1]:.0f}"
                    for j, w in enumerate(
                        warp_model(light, j, light.surface_nodes[j]) for j in range(len(light.lights))
                    )
                ),
                flush=True,
            )
        if a.decompose:
            print(
                "    first stage of light 0 (ms): "
                + decompose(light, state, boundary_nodes, rest_points, rest_bvh, rest_blocks),
                flush=True,
            )
        if k < a.steps:
            sim.step(state, a.dt)


if __name__ == "__main__":
    main()
