"""Does every Warp BVH constructor find the same ray hits? (session 5: on CUDA the SAH and median
trees gave 8 of 1,815 depths one post crossing short of the LBVH tree in
test_bvh_constructor_does_not_change_the_light.)

    python benchmarks/bvh_check.py --device cuda

The test's scene (three 12 um posts in a string, light at a slant). For every node, every hit
along its ray towards the light is listed by repeated closest-hit queries (each restarting just
beyond the last hit) in each tree, before and after a refit, and by brute force over all
triangles in numpy (float64). Prints, per tree, the rays whose hit lists differ from brute force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402
from common import device_line, setup  # noqa: E402

from lcewarp.geometry import build_hex_mesh, post_structure  # noqa: E402
from lcewarp.topology import boundary_triangles  # noqa: E402

MAX_HITS = 16


@wp.kernel(enable_backward=False)
def all_hits(
    bvh: wp.uint64,
    origins: wp.array(dtype=wp.vec3),
    direction: wp.vec3,
    offset: float,
    hit_t: wp.array2d(dtype=wp.float32),
):
    i = wp.tid()
    start = origins[i] + offset * direction
    travelled = float(offset)
    for k in range(MAX_HITS):
        q = wp.mesh_query_ray(bvh, start, direction, 1.0e7)
        if not q.result:
            break
        travelled += q.t
        hit_t[i, k] = travelled
        start = start + (q.t + offset) * direction
        travelled += offset


def brute_force(points, triangles, origins, direction, offset):
    """Sorted ray parameters of every triangle crossing (Moller-Trumbore, float64)."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    pvec = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    out = []
    for o in origins:
        s = o - a
        u = np.einsum("ij,ij->i", s, pvec) * inv
        q = np.cross(s, e1)
        v = (q @ direction) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= -1e-7) & (v >= -1e-7) & (u + v <= 1 + 1e-7) & (t > offset * 0.5)
        out.append(np.sort(t[hit]))
    return out


CENTERS = ((0.0, 0.0), (45.0, 0.0), (90.0, 0.0))  # the test's posts: 30 x 30 x 12 um
HEIGHT = 12.0


def inside(q) -> bool:
    """Whether point q is strictly inside one of the posts."""
    return any(abs(q[0] - cx) < 15.0 and abs(q[1] - cy) < 15.0 and 0.0 < q[2] < HEIGHT for cx, cy in CENTERS)


def merge(ts, tol):
    """Hits closer than tol (a ray through a shared edge meets both triangles) count once."""
    out = []
    for t in ts:
        if not out or t - out[-1] > tol:
            out.append(t)
    return np.array(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    a = p.parse_args()
    device = setup(a.device)
    print(device_line(device))
    structures = [post_structure("square", 30.0, HEIGHT, 3.0, center=c, name=f"p{k}") for k, c in enumerate(CENTERS)]
    mesh = build_hex_mesh(structures)
    X = mesh.rest_positions
    tris = np.asarray(boundary_triangles(mesh)[0], dtype=np.int32).reshape(-1, 3)
    direction = -np.array([1.0, 0.2, -0.1]) / np.linalg.norm([1.0, 0.2, -0.1])  # towards the light
    offset = 1e-4 * 3.0
    reference = [merge(t, 1e-3) for t in brute_force(X, tris, X, direction, offset)]
    points = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
    indices = wp.array(tris.reshape(-1), dtype=wp.int32, device=device)
    origins = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
    constructors = ["sah", "median"] + (["lbvh", "cubql"] if device != "cpu" else [])
    for constructor in constructors:
        try:
            bvh = wp.Mesh(points=points, indices=indices, bvh_constructor=constructor)
        except Exception as exc:  # noqa: BLE001
            print(f"{constructor}: cannot build ({exc})")
            continue
        for refit in (False, True):
            if refit:
                bvh.refit()
            hit_t = wp.full((len(X), MAX_HITS), -1.0, dtype=wp.float32, device=device)
            wp.launch(
                all_hits,
                dim=len(X),
                inputs=[bvh.id, origins, wp.vec3(*direction), offset],
                outputs=[hit_t],
                device=device,
            )
            T = hit_t.numpy()
            bad = []
            for i in range(len(X)):
                got = merge(T[i][T[i] >= 0], 1e-3)
                want = reference[i][:MAX_HITS]
                if len(got) != len(want) or not np.allclose(got, want, atol=1e-3):
                    bad.append(i)
            print(
                f"{constructor:6s} {'after refit ' if refit else 'as built    '}: {len(bad)} of {len(X)} rays differ from brute force"
            )
            grazes, other = 0, []
            for i in bad:
                got = merge(T[i][T[i] >= 0], 1e-3)
                missed = [t for t in reference[i][:MAX_HITS] if not np.any(np.abs(got - t) < 1e-3)]
                extra = [t for t in got if not np.any(np.abs(reference[i] - t) < 1e-3)]
                # A missed hit is a graze if the ray is outside every post just before and just after
                # it (it touches an edge: zero length inside); otherwise the tree lost a real entry.
                real = [
                    t for t in missed if inside(X[i] + (t + 1e-3) * direction) or inside(X[i] + (t - 1e-3) * direction)
                ]
                if not real and not extra:
                    grazes += 1
                else:
                    P = [X[i] + t * direction for t in real or missed]
                    vertex = min(np.linalg.norm(X - q, axis=1).min() for q in P)
                    other.append(
                        f"    node {i} at {np.round(X[i], 2)}: tree {np.round(got, 3)}, brute force "
                        f"{np.round(reference[i], 3)}; missed entry {vertex:.1e} um from a mesh vertex"
                    )
            if other:
                print("\n".join(other[:8]))
            print(
                f"    of these, {grazes} only miss hits where the ray touches an edge (zero length inside); "
                f"{len(other)} lose a real crossing"
            )


if __name__ == "__main__":
    main()
