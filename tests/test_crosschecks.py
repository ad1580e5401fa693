"""Cross-checks of the light's geometry against independent ray casters.

- Warp's BVH over lcewarp's boundary triangles, as built and after a refit on a deformed shape,
  finds every crossing along every node's ray that a float64 brute-force Moller-Trumbore test of
  all triangles finds.
- The hex-by-hex march's optical depths equal the material length along each ray over l_B, as a
  triangle-mesh caster gives it independently (numpy brute force here; trimesh's ray module too
  where rtree is installed).

The light direction is generic (no rational slope of the voxel lattice): a ray through a post's
edge meets two triangles at one point, which casters may count once or twice.
"""

import numpy as np
import pytest
import warp as wp

from lcewarp.geometry import build_hex_mesh, post_structure
from lcewarp.light import DirectionalLight, LightTransport
from lcewarp.material import Material
from lcewarp.model import Model
from lcewarp.state import State

DIRECTION = np.array([1.0, 0.2137, -0.0931]) / np.linalg.norm([1.0, 0.2137, -0.0931])  # propagation
OBLIQUE = np.array([1.0, 0.2731, -0.3127]) / np.linalg.norm([1.0, 0.2731, -0.3127])
MAX_HITS = 16
MERGE = 1e-3  # um: crossings closer than this along a ray are one (a ray through a shared edge)


def posts_mesh(centers, height: float, size: float = 30.0, voxel: float = 3.0):
    return build_hex_mesh(
        [post_structure("square", size, height, voxel, center=c, name=f"p{k}") for k, c in enumerate(centers)]
    )


def brute_force_crossings(points, triangles, origins, direction, t_min, t_max):
    """Every crossing of rays origins + t * direction (t_min < t < t_max) with the triangles, by
    Moller-Trumbore in float64 over all triangles: (ray index, t, triangle index), unsorted."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    pvec = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    rays, ts, tris = [], [], []
    chunk = max(16, 2_000_000 // len(triangles))  # rays per pass: ~50 MB per (rays, triangles, 3) array
    for start in range(0, len(origins), chunk):
        o = origins[start : start + chunk]
        s = o[:, None, :] - a[None, :, :]  # (R, T, 3)
        u = np.einsum("rtj,tj->rt", s, pvec) * inv
        q = np.cross(s, e1[None, :, :])
        v = (q @ direction) * inv
        t = np.einsum("tj,rtj->rt", e2, q) * inv
        hit = ok & (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9) & (t > t_min) & (t < t_max)
        r, k = np.nonzero(hit)
        rays.append(r + start)
        ts.append(t[r, k])
        tris.append(k)
    return np.concatenate(rays), np.concatenate(ts), np.concatenate(tris)


def sorted_hits(ray, t, count: int) -> np.ndarray:
    """(count, MAX_HITS + 1) hit distances per ray, ascending, crossings within MERGE merged,
    inf-padded."""
    out = np.full((count, MAX_HITS + 1), np.inf)
    order = np.lexsort((t, ray))
    ray, t = ray[order], t[order]
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = (ray[1:] != ray[:-1]) | (t[1:] - t[:-1] > MERGE)
    ray, t = ray[keep], t[keep]
    rank = np.arange(len(ray)) - np.searchsorted(ray, ray)
    inside = rank <= MAX_HITS
    out[ray[inside], rank[inside]] = t[inside]
    return out


@wp.kernel(enable_backward=False)
def all_hits(
    bvh: wp.uint64,
    origins: wp.array(dtype=wp.vec3),
    direction: wp.vec3,
    offset: float,
    hit_t: wp.array2d(dtype=wp.float32),
):
    """Every hit along each ray, by closest-hit queries restarting just beyond the last hit."""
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


def bvh_hits(device, bvh, points32, toward_light, offset) -> np.ndarray:
    n = points32.shape[0]
    hit_t = wp.full((n, MAX_HITS), -1.0, dtype=wp.float32, device=device)
    wp.launch(
        all_hits, dim=n, inputs=[bvh.id, points32, wp.vec3(*toward_light), offset], outputs=[hit_t], device=device
    )
    t = hit_t.numpy().astype(np.float64)
    ray, k = np.nonzero(t >= 0.0)
    return sorted_hits(ray, t[ray, k], n)


def check_bvh(device, constructor: str, mesh) -> None:
    if device == "cpu" and constructor in ("lbvh", "cubql"):
        pytest.skip("a CUDA-only BVH constructor")
    model = Model(mesh, device=device)
    triangles = model.boundary_triangles.numpy().reshape(-1, 3)
    rest = mesh.rest_positions
    toward_light = -DIRECTION
    offset = 3e-4  # um, the restart step beyond each hit
    points32 = wp.array(rest.astype(np.float32), dtype=wp.vec3, device=device)
    try:
        bvh = wp.Mesh(points=points32, indices=model.boundary_triangles, bvh_constructor=constructor)
    except (RuntimeError, ValueError) as exc:
        pytest.skip(f"this Warp build has no {constructor} constructor ({exc})")
    # A sheared, bent shape for the refit: every node moves, the tree's boxes must follow.
    x, z = rest[:, 0], rest[:, 2]
    bent = rest + np.stack([0.08 * z + 1e-3 * z**2, 0.03 * z, -0.02 * x], axis=1)
    for shape in (rest, bent):
        if shape is bent:
            points32.assign(bent.astype(np.float32))
            bvh.refit()
        want = sorted_hits(
            *brute_force_crossings(shape, triangles, shape, toward_light, offset / 2, 1e7)[:2], len(rest)
        )
        got = bvh_hits(device, bvh, points32, toward_light, offset)
        assert np.isfinite(want).sum() > len(rest)  # rays cross other posts: the check has work
        same = np.isclose(got, want, atol=MERGE, rtol=0.0) | (np.isinf(got) & np.isinf(want))
        bad = np.nonzero(~same.all(axis=1))[0]
        assert len(bad) == 0, (
            f"{constructor}, {'refit' if shape is bent else 'as built'}: {len(bad)} of {len(rest)} rays differ "
            f"from brute force, e.g. node {bad[0]}: BVH {got[bad[0]][np.isfinite(got[bad[0]])]}, "
            f"brute force {want[bad[0]][np.isfinite(want[bad[0]])]}"
        )


@pytest.mark.parametrize("constructor", ["sah", "median", "lbvh", "cubql"])
def test_bvh_finds_every_crossing_brute_force_finds(device, constructor):
    """Three 12 um posts in a row (1,815 nodes), light at a slant through all of them."""
    check_bvh(device, constructor, posts_mesh(((0.0, 0.0), (45.0, 0.0), (90.0, 0.0)), height=12.0))


@pytest.mark.slow
@pytest.mark.parametrize("constructor", ["sah", "lbvh"])
def test_bvh_finds_every_crossing_on_a_3x3_array(device, constructor):
    """Nine 60 um posts, 45 um apart (22,869 nodes)."""
    centers = [(45.0 * (k % 3), 45.0 * (k // 3)) for k in range(9)]
    check_bvh(device, constructor, posts_mesh(centers, height=60.0))


def inside_lengths(ray, t, tri, normals, count: int, direction, far: float) -> np.ndarray:
    """Material length (um) along each ray before it reaches its node, from its crossings of the
    closed boundary: a ray starts `far` upstream (outside everything); a crossing enters where the
    outward normal opposes the ray, leaves otherwise; crossings within MERGE of each other count by
    their net effect (a ray that only touches an edge neither enters nor leaves)."""
    before = t < far * (1.0 - 1e-6)  # the node's own faces end the ray: not a crossing before it
    ray, t, tri = ray[before], t[before], tri[before]
    enters = np.where(normals[tri] @ direction < 0.0, 1, -1)
    order = np.lexsort((t, ray))
    ray, t, enters = ray[order], t[order], enters[order]
    starts = np.ones(len(t), dtype=bool)
    starts[1:] = (ray[1:] != ray[:-1]) | (t[1:] - t[:-1] > MERGE)
    group = np.cumsum(starts) - 1
    net = np.sign(np.bincount(group, weights=enters))
    g_ray, g_t = ray[starts], t[starts]
    first = np.ones(len(g_ray), dtype=bool)
    first[1:] = g_ray[1:] != g_ray[:-1]
    depth = np.cumsum(net)
    depth -= np.repeat(depth[first] - net[first], np.diff(np.append(np.nonzero(first)[0], len(depth))))
    assert depth.min() >= 0 and depth.max() <= 1  # posts do not overlap: in or out
    last = np.ones(len(g_ray), dtype=bool)
    last[:-1] = g_ray[:-1] != g_ray[1:]
    end = np.where(last, far, np.append(g_t[1:], far))
    return np.bincount(g_ray, weights=np.where(depth > 0, end - g_t, 0.0), minlength=count)


def march_against_caster(device, mesh, caster: str) -> None:
    model = Model(mesh, device=device)
    light = LightTransport(model, [DirectionalLight(tuple(OBLIQUE), 1.0)], photobleaching=False)
    light.optical_depths(State(model), [0])
    tau = light.optical_depth[0].numpy()
    X = mesh.rest_positions
    triangles = model.boundary_triangles.numpy().reshape(-1, 3)
    far = 2.0 * float(np.ptp(X, axis=0).max()) + 100.0
    origins = X - far * OBLIQUE
    if caster == "trimesh":
        pytest.importorskip("rtree", reason="trimesh's ray caster needs rtree")
        import trimesh
        import trimesh.ray.ray_triangle

        surface = trimesh.Trimesh(X, triangles, process=False)
        assert surface.is_watertight
        intersector = trimesh.ray.ray_triangle.RayMeshIntersector(surface)
        dirs = np.broadcast_to(OBLIQUE, X.shape).copy()
        loc, ray, tri = intersector.intersects_location(origins, dirs, multiple_hits=True)
        t = np.einsum("ij,j->i", loc - origins[ray], OBLIQUE)
        normals = surface.face_normals
    else:
        ray, t, tri = brute_force_crossings(X, triangles, origins, OBLIQUE, 0.0, far + 1.0)
        a, b, c = (X[triangles[:, k]] for k in range(3))
        normals = np.cross(b - a, c - a)
    beer = Material().beer_length
    reference = np.minimum(inside_lengths(ray, t, tri, normals, len(X), OBLIQUE, far) / beer, light.max_optical_depth)
    assert (reference > 1.0).sum() > len(X) // 4  # many rays cross material: the check has work
    assert (reference >= light.max_optical_depth).sum() < len(X)  # and not all of it is dark
    dI = np.abs(np.exp(-tau) - np.exp(-reference))
    assert dI.max() < 1e-5, f"{int((dI > 1e-5).sum())} rays off, worst {dI.max():.2e} I0 at node {dI.argmax()}"
    shallow = reference < 10.0
    np.testing.assert_allclose(tau[shallow], reference[shallow], rtol=0.0, atol=1e-4)


@pytest.mark.parametrize("caster", ["numpy", "trimesh"])
def test_march_matches_an_independent_ray_caster(device, caster):
    """Two 30 um posts 45 um apart (2,662 nodes), fresh material, one oblique source: the rays of
    the post behind cross the one in front."""
    march_against_caster(device, posts_mesh(((0.0, 0.0), (45.0, 0.0)), height=30.0), caster)


@pytest.mark.slow
@pytest.mark.parametrize("caster", ["numpy", "trimesh"])
def test_march_matches_an_independent_ray_caster_on_4_posts(device, caster):
    """Four 150 um posts, 75 um apart (24,684 nodes)."""
    centers = [(75.0 * (k % 2), 75.0 * (k // 2)) for k in range(4)]
    march_against_caster(device, posts_mesh(centers, height=150.0), caster)
