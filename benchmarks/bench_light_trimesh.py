"""Light transport against an independent CPU ray caster (trimesh's ray module), same rays.

    python benchmarks/bench_light_trimesh.py --device cpu --posts 1 4 16

For undeformed posts of fresh material (attenuation 1/l_B everywhere, photobleaching off) the
optical depth of a node is (length of its ray toward the light inside material) / l_B, which a
triangle-mesh ray caster gives independently: cast from far upstream along the propagation
direction, collect every crossing of the boundary surface, and add the inside segments up to the
node. Both use the same triangulated boundary; lcewarp marches hex by hex (and through the BVH
between posts), trimesh intersects triangles (its pure-numpy `ray_triangle` with an rtree, and
Embree through embreex where installed). The table gives the largest intensity difference
|exp(-tau_lcewarp) - exp(-tau_trimesh)| (in units of I0) and the wall time of each for all node
rays. rtree and embreex are benchmark-only packages: `pip install rtree embreex`.

The direction avoids rational slopes of the voxel lattice: a ray that runs exactly through a
post's edge hits two triangles at one point, and trimesh's multiple-hit casting (re-casting past
each hit) then reports one of them, flipping its inside/outside count for the rest of the ray.
lcewarp resolves such ties to the material side (tests/test_light.py, grazing and axial light).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402
from common import device_line, post_array_mesh, print_table, setup, timed  # noqa: E402

from lcewarp.light import DirectionalLight, LightTransport  # noqa: E402
from lcewarp.model import Model  # noqa: E402
from lcewarp.state import State  # noqa: E402


def inside_lengths(intersector, surface, points: np.ndarray, direction: np.ndarray, far: float):
    """Length (um) of material each node's ray crosses before reaching the node: rays start `far`
    upstream (outside everything) and travel along `direction`. A crossing enters where the
    (outward) face normal opposes the ray and leaves otherwise; crossings at one point (a ray
    through an edge or a corner hits several triangles) merge into their net effect, so a ray
    that only touches an edge neither enters nor leaves. Returns (lengths, cast seconds): the
    time of trimesh's cast alone, not of this Python bookkeeping."""
    origins = points - far * direction
    dirs = np.broadcast_to(direction, points.shape).copy()
    t0 = time.perf_counter()
    loc, ray, tri = intersector.intersects_location(origins, dirs, multiple_hits=True)
    cast_s = time.perf_counter() - t0
    t = np.einsum("ij,j->i", loc - origins[ray], direction)
    enters = np.where(surface.face_normals[tri] @ direction < 0.0, 1, -1)
    order = np.lexsort((t, ray))
    ray, t, enters = ray[order], t[order], enters[order]
    length = np.zeros(len(points))
    start = np.searchsorted(ray, np.arange(len(points)))
    end = np.searchsorted(ray, np.arange(len(points)), side="right")
    tol = 1e-6 * far
    for i in range(len(points)):  # the per-ray bookkeeping of the reference caster, not the product
        ts, es = t[start[i] : end[i]], enters[start[i] : end[i]]
        depth, entered_at, k = 0, 0.0, 0
        while k < len(ts) and ts[k] < far - tol:  # crossings before the node (its own face excluded)
            j = k
            while j + 1 < len(ts) and ts[j + 1] - ts[k] < tol:
                j += 1
            net = int(np.sign(es[k : j + 1].sum()))
            if net > 0 and depth == 0:
                entered_at = ts[k]
            if net < 0 and depth == 1:
                length[i] += ts[k] - entered_at
            depth = max(depth + net, 0)
            k = j + 1
        if depth > 0:
            length[i] += far - entered_at
    return length, cast_s


def run_case(device: str, posts: int, beer_length: float, casters, rtree_max_posts: int) -> dict:
    import trimesh

    mesh = post_array_mesh(posts, spacing=75.0)
    model = Model(mesh, device=device)
    direction = np.array([1.0, 0.2731, -0.3127])  # off the voxel lattice's rational slopes (see below)
    direction /= np.linalg.norm(direction)
    light = LightTransport(model, [DirectionalLight(tuple(direction), 1.0)], photobleaching=False)
    state = State(model)

    def step():
        light.invalidate()
        light.optical_depths(state, [0])

    lcewarp_s = timed(step, device, repeats=3)
    tau = light.optical_depth[0].numpy()
    surface = trimesh.Trimesh(mesh.rest_positions, model.boundary_triangles.numpy().reshape(-1, 3), process=False)
    assert surface.is_watertight
    far = 2.0 * float(np.ptp(mesh.rest_positions, axis=0).max()) + 100.0
    row = {"posts": posts, "node rays": model.node_count, f"lcewarp {device} s": f"{lcewarp_s:.4f}"}
    for name, make in casters:
        if name == "trimesh-rtree" and posts > rtree_max_posts:
            row.update({f"{name} cast s": "-", f"max |dI|/I0 vs {name}": "-", f"rays |dI| > 1e-3 ({name})": "-"})
            continue
        length, elapsed = inside_lengths(make(surface), surface, mesh.rest_positions, direction, far)
        ref = np.minimum(length / beer_length, light.max_optical_depth)
        diff = np.abs(np.exp(-tau) - np.exp(-ref))
        row[f"{name} cast s"] = f"{elapsed:.3f}"
        row[f"max |dI|/I0 vs {name}"] = f"{diff.max():.1e}"
        row[f"rays |dI| > 1e-3 ({name})"] = int((diff > 1e-3).sum())
    return row


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--posts", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--rtree-max-posts", type=int, default=4, help="the pure-numpy caster is slow: skip it above this")
    a = p.parse_args()
    device = setup(a.device)
    import trimesh.ray.ray_triangle

    casters = [("trimesh-rtree", trimesh.ray.ray_triangle.RayMeshIntersector)]
    try:
        import trimesh.ray.ray_pyembree

        casters.append(("trimesh-embree", trimesh.ray.ray_pyembree.RayMeshIntersector))
    except ImportError:
        print("embreex not installed: the Embree caster is left out")
    from lcewarp.material import Material

    print(device_line(device))
    rows = [run_case(device, n, Material().beer_length, casters, a.rtree_max_posts) for n in a.posts]
    print_table("light transport vs trimesh ray casting (undeformed fresh posts, one oblique source)", rows)


if __name__ == "__main__":
    main()
    wp.synchronize()
