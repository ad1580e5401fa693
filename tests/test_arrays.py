"""Post arrays: layouts (counts, spacings, numbering, defects, overrides), the scene's names and
overlap checks, and the physics of communicating posts (shadowing along a string, mirror
symmetry of a symmetric pair under a symmetric lamp)."""

import time

import numpy as np
import pytest

import lcewarp
from lcewarp.engine import build
from lcewarp.geometry import build_hex_mesh, structures_from_scene
from lcewarp.geometry.arrays import (
    gradient_layout,
    overlapping_boxes,
    radial_layout,
    read_centers_csv,
    remove_missing,
    square_layout,
    string_layout,
)
from lcewarp.scene import SceneError, load_scene

OUTPUT = {"frame_every": 2.0, "fields": ["intensity"], "usd": False, "xdmf": False, "plots": False}


def array_scene(structures, lights=None, **simulation):
    sim = {"name": "arrays", "duration": 4.0, "dt": 2.0, "voxel": 3.0, "device": "cpu", **simulation}
    return {
        "simulation": sim,
        "structures": structures,
        "lights": lights or [{"direction": [1.0, 0.0, 0.0]}],
        "output": dict(OUTPUT),
    }


# -- layouts ----------------------------------------------------------------------------------


def test_string_runs_along_its_axis_from_the_first_post():
    lay = string_layout(5, 78.0, angle=30.0, center=(10.0, -5.0))
    axis = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    assert len(lay) == 5 and lay.index.tolist() == [0, 1, 2, 3, 4]
    assert np.allclose(np.diff(lay.centers, axis=0), 78.0 * axis)  # equal steps along +axis: post 0 first
    assert np.allclose(lay.centers.mean(axis=0), [10.0, -5.0])


def test_square_array_is_row_major_and_missing_posts_keep_the_others_numbers():
    lay = square_layout(3, 4, 75.0, center=(100.0, 0.0))
    k = np.arange(12)
    row, col = k // 4, k % 4
    assert np.allclose(lay.centers[:, 0], 100.0 + (col - 1.5) * 75.0)
    assert np.allclose(lay.centers[:, 1], (row - 1.0) * 75.0)
    assert np.array_equal(lay.labels, np.stack([row, col], axis=1))
    kept = remove_missing(lay, [[1, 2], 0])  # (row, col) and a flat index
    assert kept.index.tolist() == [1, 2, 3, 4, 5, 7, 8, 9, 10, 11]
    assert np.array_equal(kept.centers, lay.centers[kept.index])
    with pytest.raises(ValueError, match=r"missing\[0\]"):
        remove_missing(lay, [[3, 0]])
    with pytest.raises(ValueError, match="index outside"):
        remove_missing(lay, [12])


def test_radial_rings_by_arc_spacing_and_by_count():
    lay = radial_layout(3, 75.0)  # arc spacing = spacing: round(2 pi k) posts on ring k
    per_ring = [round(2 * np.pi * k) for k in (1, 2, 3)]
    assert per_ring == [6, 13, 19] and len(lay) == 1 + sum(per_ring)
    r = np.linalg.norm(lay.centers, axis=1)
    assert r[0] == 0.0 and np.allclose(r[1:], 75.0 * lay.labels[1:, 0])
    for ring, n in zip((1, 2, 3), per_ring):
        phase = np.arctan2(lay.centers[lay.labels[:, 0] == ring, 1], lay.centers[lay.labels[:, 0] == ring, 0])
        assert np.allclose(np.diff(np.unwrap(phase)), 2 * np.pi / n)  # equally spaced, counter-clockwise
    fixed = radial_layout(2, 50.0, per_ring=[4, 8], center_post=False, angle=45.0)
    assert len(fixed) == 12 and np.allclose(fixed.centers[0], 50.0 * np.array([1.0, 1.0]) / np.sqrt(2.0))
    assert remove_missing(fixed, [[2, 7]]).index.tolist() == list(range(11))


def test_gradient_gaps_grow_linearly():
    lay = gradient_layout(11, 45.0, 67.5, center=(0.0, 20.0))
    gaps = np.linalg.norm(np.diff(lay.centers, axis=0), axis=1)
    assert np.allclose(gaps, 45.0 + 2.5 * np.arange(10))
    assert np.allclose(0.5 * (lay.centers[0] + lay.centers[-1]), [0.0, 20.0])


def test_custom_centres_from_a_list_or_a_csv_file(tmp_path):
    csv = tmp_path / "posts.csv"
    csv.write_text("x_um, y_um\n0, 0\n# a comment\n80.5, -3\n160, 40  # trailing comment\n")
    assert np.array_equal(read_centers_csv(csv), [[0, 0], [80.5, -3], [160, 40]])
    from_file = load_scene(
        array_scene(
            [
                {
                    "type": "array",
                    "layout": "custom",
                    "file": str(csv),
                    "center": [10.0, 0.0],
                    "post": {"size": 12.0, "height": 30.0},
                }
            ]
        )
    )
    from_list = load_scene(
        array_scene(
            [
                {
                    "type": "array",
                    "layout": "custom",
                    "centers": [[0, 0], [80.5, -3], [160, 40]],
                    "center": [10.0, 0.0],
                    "post": {"size": 12.0, "height": 30.0},
                }
            ]
        )
    )
    assert np.array_equal(structures_from_scene(from_file)[2], structures_from_scene(from_list)[2])
    assert np.array_equal(structures_from_scene(from_list)[2], [[10, 0], [90.5, -3], [170, 40]])
    bad = tmp_path / "bad.csv"
    bad.write_text("0, 0\n1, two\n")
    with pytest.raises(SceneError, match="bad.csv:2"):
        load_scene(array_scene([{"type": "array", "layout": "custom", "file": str(bad)}]))


# -- scene: names, overrides, overlaps -----------------------------------------------------------


def test_names_centres_and_structures_follow_the_lattice_order():
    scene = load_scene(
        array_scene(
            [
                {"type": "post", "size": 12.0, "height": 30.0, "center": [-200.0, 0.0]},
                {
                    "type": "array",
                    "name": "grid",
                    "layout": "square",
                    "rows": 2,
                    "cols": 3,
                    "spacing": 40.0,
                    "missing": [[0, 1]],
                    "post": {"shape": "circle", "size": 12.0, "height": 30.0},
                    "overrides": [
                        {"index": [1, 2], "size": 18.0, "director": {"theta": 30.0, "phi": 90.0}},
                        {"index": 3, "height": 21.0},
                    ],
                },
                {
                    "type": "jointed",
                    "shape": "L",
                    "arm_length": 24.0,
                    "width": 6.0,
                    "thickness": 6.0,
                    "center": [200.0, 0.0],
                    "anchor": "joint",
                },
            ]
        )
    )
    names = scene.structure_names()
    assert names == ["post0", "grid[0]", "grid[2]", "grid[3]", "grid[4]", "grid[5]", "jointed2"]
    structures, built_names, centres = structures_from_scene(scene)
    assert built_names == names and [s.name for s in structures] == names
    assert np.allclose(centres[1:6], square_layout(2, 3, 40.0).centers[[0, 2, 3, 4, 5]])
    assert np.allclose(centres[0], [-200, 0]) and np.allclose(centres[6], [200, 0])
    # The overrides change exactly their posts: grid[5] is 18 um wide and tilted, grid[3] shorter.
    widths = [s.cells.any(axis=(1, 2)).sum() for s in structures[1:6]]
    heights = [s.cells.shape[2] for s in structures[1:6]]
    assert widths == [4, 4, 4, 4, 6] and heights == [10, 10, 7, 10, 10]
    tilted = np.array([0.0, np.sin(np.radians(30.0)), np.cos(np.radians(30.0))])
    assert np.allclose(structures[5].director, tilted) and all(
        np.allclose(s.director, [0, 0, 1]) for s in structures[1:5]
    )
    mesh = build_hex_mesh(structures)
    assert mesh.names == tuple(names) and mesh.structure_count == 7


def test_override_of_a_missing_post_or_an_unknown_site_is_an_error():
    base = {
        "type": "array",
        "layout": "square",
        "rows": 2,
        "cols": 2,
        "spacing": 40.0,
        "post": {"size": 12.0, "height": 30.0},
    }
    with pytest.raises(SceneError, match="listed in missing"):
        load_scene(array_scene([{**base, "missing": [3], "overrides": [{"index": [1, 1], "size": 6.0}]}]))
    with pytest.raises(SceneError, match=r"overrides\[0\]"):
        load_scene(array_scene([{**base, "overrides": [{"index": [2, 0], "size": 6.0}]}]))
    with pytest.raises(SceneError, match="only for layout = 'square'"):
        load_scene(array_scene([{"type": "array", "layout": "string", "count": 3, "spacing": 40.0, "rows": 2}]))
    with pytest.raises(SceneError, match=r"structures\[0\]\.post\.size"):
        load_scene(array_scene([{**base, "post": {"size": -1.0}}]))
    with pytest.raises(SceneError, match=r"structures\[0\]\.voxel: 6.0 um is larger than the post size 3.0 um"):
        load_scene(array_scene([{**base, "overrides": [{"index": 0, "size": 3.0}]}], voxel=6.0))


def test_overlapping_boxes_matches_brute_force(rng):
    lo = rng.uniform(0, 1000, (400, 2))
    size = rng.uniform(5, 60, (400, 2))
    boxes = np.stack([lo[:, 0], lo[:, 0] + size[:, 0], lo[:, 1], lo[:, 1] + size[:, 1]], axis=1)
    i, j = overlapping_boxes(boxes)
    a, b = np.triu_indices(len(boxes), 1)
    brute = (
        (boxes[a, 0] < boxes[b, 1])
        & (boxes[b, 0] < boxes[a, 1])
        & (boxes[a, 2] < boxes[b, 3])
        & (boxes[b, 2] < boxes[a, 3])
    )
    assert len(i) > 0 and {(x, y) for x, y in zip(i.tolist(), j.tolist())} == set(
        zip(a[brute].tolist(), b[brute].tolist())
    )


def test_overlaps_between_posts_and_structures_are_found_and_1000_posts_validate_fast():
    post = {"shape": "circle", "size": 30.0, "height": 150.0}
    with pytest.raises(
        SceneError, match=r"structures\[0\] post 0 \(row 0, col 0\) and structures\[0\] post 1 \(row 0, col 1\) overlap"
    ):
        load_scene(
            array_scene([{"type": "array", "layout": "square", "rows": 3, "cols": 3, "spacing": 25.0, "post": post}])
        )
    with pytest.raises(SceneError, match=r"structures\[0\] post 7 and structures\[1\] overlap"):
        load_scene(
            array_scene(
                [
                    {"type": "array", "layout": "string", "count": 10, "spacing": 50.0, "post": post},
                    {"type": "post", "size": 30.0, "center": [125.0, 20.0]},
                ]
            )
        )
    with pytest.raises(SceneError, match="and 1 more overlapping pairs"):  # 11 neighbour pairs, 10 listed
        load_scene(array_scene([{"type": "array", "layout": "string", "count": 12, "spacing": 20.0, "post": post}]))
    # Square posts exactly one edge apart touch but do not overlap; 25 x 40 = 1000 posts.
    big = array_scene(
        [
            {
                "type": "array",
                "layout": "square",
                "rows": 25,
                "cols": 40,
                "spacing": 30.0,
                "post": {"shape": "square", "size": 30.0, "height": 150.0},
            }
        ]
    )
    t0 = time.perf_counter()
    scene = load_scene(big)
    assert len(scene.structure_names()) == 1000
    assert time.perf_counter() - t0 < 10.0  # seconds on a shared 2-core CPU; quadratic checks take minutes


# -- physics of communicating posts --------------------------------------------------------------


def _lit_face_intensity(scene_dict):
    """Mean intensity (mW/cm^2) on each post's face towards the light (-x), over the nodes inside
    the face (not on its edges, which the +-1 deg sources graze from the side): (T, P)."""
    setup = build(load_scene(scene_dict), "cpu")
    X, owner = setup.mesh.rest_positions, setup.mesh.structure_of_node
    xmin = np.full(setup.mesh.structure_count, np.inf)
    np.minimum.at(xmin, owner, X[:, 0])
    half = 0.5 * scene_dict["structures"][0]["post"]["size"]
    face = np.isclose(X[:, 0], xmin[owner]) & (np.abs(X[:, 1]) < half - 1e-6) & (X[:, 2] > 1e-6)
    result = lcewarp.run(scene_dict, write_files=False)
    I = result.fields["intensity"][:, face]
    per = np.stack([np.bincount(owner[face], weights=frame, minlength=setup.mesh.structure_count) for frame in I])
    return per / np.bincount(owner[face])[None, :], result


def test_shadowed_posts_of_a_string_get_less_light_than_the_first():
    """Three 12 um posts 30 um apart lit along the string at low intensity (5 mW/cm^2 from the -x
    side, lamp pair): the first post stays nearly opaque over the run (Gamma I t ~ 1e-2), so the
    lit faces of the posts behind it get at most what crosses 12 um of it (exp(-12/5) ~ 0.09);
    without inter-structure shadowing they would get the full light."""
    structures = [
        {"type": "array", "layout": "string", "count": 3, "spacing": 30.0, "post": {"size": 12.0, "height": 30.0}}
    ]
    lights = [{"direction": [1.0, 0.0, 0.0], "intensity": 5.0, "lamp_pair": True, "half_angle": 1.0}]
    scene = array_scene(structures, lights, duration=20.0, dt=4.0)
    scene["effects"] = {"mechanics": False, "shadowing": True}
    scene["output"]["frame_every"] = 4.0
    per, _ = _lit_face_intensity(scene)
    first, second, third = per[:, 0], per[:, 1], per[:, 2]
    assert np.allclose(first, 5.0, rtol=1e-6)  # the first post's lit face gets the full lamp
    assert np.all(second < 0.1 * first) and np.all(third < second)
    scene["effects"]["shadowing"] = False
    unshadowed, _ = _lit_face_intensity(scene)
    assert np.allclose(unshadowed, 5.0, rtol=1e-6)  # the check above measures the shadow


def test_symmetric_pair_under_a_symmetric_lamp_keeps_its_mirror_symmetry():
    """Two oblique posts (director 55 deg from z in the xz plane) on the x axis, lit along +x by
    the lamp pair (sources at +-1 deg about +x): the scene is symmetric under y -> -y, so neither
    post may move sideways or twist, though the front one shadows the back one. A single source
    1 deg off the axis makes the posts twist by ~0.5-1 deg and move ~5e-3 um sideways: the
    tolerances below are 50x and 1000x under that, and 30x over the triangulated-BVH round-off."""
    post = {"size": 6.0, "height": 24.0, "director": {"theta": 55.0, "phi": 0.0}}
    structures = [{"type": "array", "layout": "string", "count": 2, "spacing": 18.0, "post": post}]
    lamp = [{"direction": [1.0, 0.0, 0.0], "intensity": 150.0, "lamp_pair": True, "half_angle": 1.0}]
    scene = array_scene(structures, lamp, duration=6.0, dt=2.0)
    scene["effects"] = {"shadowing": True}
    per, result = _lit_face_intensity(scene)
    tip, twist = result.tip[-1], result.twist[-1]
    assert tip[0, 0] < -0.05 and tip[0, 0] < tip[1, 0] < 0  # both bend; the shadowed one less
    assert np.all(per[:, 1] < per[:, 0])
    assert np.all(np.abs(tip[:, 1]) < 1e-3 * np.abs(tip[:, 0]).max())
    assert np.all(np.abs(twist) < 1e-2)  # deg
    # The lamp is two ideal sources mirrored about the axis, each with half the intensity.
    a = np.radians(1.0)
    scene["lights"] = [{"direction": [np.cos(a), s * np.sin(a), 0.0], "intensity": 75.0} for s in (-1.0, 1.0)]
    _, explicit = _lit_face_intensity(scene)
    assert np.allclose(explicit.tip, result.tip, rtol=1e-9, atol=1e-12)
