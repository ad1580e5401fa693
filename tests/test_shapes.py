"""Jointed free-standing shapes (outlines, anchors, equilibrium under uniform activation) and
structures from mesh files (voxelization against the built-in post, errors)."""

import numpy as np
import pytest
import trimesh

from lcewarp.geometry import JointedShape, build_hex_mesh, jointed_structure, post_cells, structures_from_scene
from lcewarp.geometry.meshfile import load_mesh, mesh_structure, voxelize_mesh
from lcewarp.geometry.voxel import StructureCells
from lcewarp.material import Material
from lcewarp.mechanics import EquilibriumSolver, SolverOptions
from lcewarp.model import Model
from lcewarp.scene import SceneError, load_scene
from lcewarp.state import State

V = 3.0  # um voxel of these tests


def scene_with(*structures, voxel=V):
    return {
        "simulation": {"voxel": voxel, "device": "cpu"},
        "structures": list(structures),
        "lights": [{"direction": [0.0, 0.0, -1.0]}],
    }


# -- outlines ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "shape,area",
    [
        ("X", 2 * (60.0 * 12.0) - 12.0**2),  # two 60 um bars crossing: the centre square counted once
        ("T", 60.0 * 12.0 + (30.0 - 6.0) * 12.0),  # crossbar + the stem below it
        ("L", 2 * 30.0 * 12.0),  # mitred: the outer corner square completes the arms exactly
    ],
)
def test_axis_aligned_outlines_have_their_exact_area(shape, area):
    """Arms 30 um long and 12 um wide at 3 um voxels: cell boundaries fall on every edge, so the
    cells must tile the outline exactly; nz = thickness / voxel."""
    cells, origin = JointedShape(shape, 30.0, 12.0, 9.0).cells(V)
    assert cells.shape[2] == 3 and np.all(cells == cells[:, :, :1])  # a straight extrusion
    assert cells[:, :, 0].sum() * V * V == pytest.approx(area, abs=1e-9)


def test_outlines_keep_their_symmetries_and_rotate_with_the_frame():
    v, _ = JointedShape("V", 30.0, 12.0, 6.0).cells(V)  # arms at +-45 deg about +x
    assert np.array_equal(v, v[:, ::-1, :])  # mirror y -> -y
    palm, _ = JointedShape("palm", 30.0, 12.0, 6.0, fronds=5).cells(V)
    assert np.array_equal(palm, palm[::-1, :, :])  # mirror about the trunk axis (x -> -x)
    x, _ = JointedShape("X", 30.0, 12.0, 6.0).cells(V)
    x90, _ = JointedShape("X", 30.0, 12.0, 6.0, rotation=90.0).cells(V)
    assert np.array_equal(x, x90)  # a right-angled X is invariant under a quarter turn
    t, origin = JointedShape("T", 30.0, 12.0, 6.0, center=(10.0, -4.0)).cells(V)
    t180, origin180 = JointedShape("T", 30.0, 12.0, 6.0, center=(10.0, -4.0), rotation=180.0).cells(V)
    assert np.array_equal(t180, t[::-1, ::-1, :])  # a half turn about the joint
    # The grid's centre (relative to the joint) turns with the shape.
    middle = origin[:2] + V * np.array(t.shape[:2]) / 2 - [10.0, -4.0]
    middle180 = origin180[:2] + V * np.array(t180.shape[:2]) / 2 - [10.0, -4.0]
    assert np.allclose(middle180, -middle)
    # The footprint test agrees with the cells: every cell centre is inside, none outside.
    shape = JointedShape("V", 30.0, 12.0, 6.0, rotation=20.0, center=(5.0, 5.0))
    cells, o = shape.cells(V)
    i, j = np.meshgrid(np.arange(cells.shape[0]), np.arange(cells.shape[1]), indexing="ij")
    assert np.array_equal(shape.contains(o[0] + (i + 0.5) * V, o[1] + (j + 0.5) * V), cells[:, :, 0])


# -- anchors ----------------------------------------------------------------------------------


def _expected_fixed(mesh, s, point, radius):
    nodes = np.arange(mesh.node_offsets[s], mesh.node_offsets[s + 1])
    d = np.linalg.norm(mesh.rest_positions[nodes] - np.asarray(point), axis=1)
    return d <= radius + 1e-9


@pytest.mark.parametrize(
    "anchor,point",
    [
        ("joint", lambda c, R: [c[0], c[1], 0.0]),
        ("centre", lambda c, R: [c[0], c[1], 0.0]),  # a right-angled X: centroid = joint
        ("arm_end", lambda c, R: [c[0] + 30.0 * R[0, 1], c[1] + 30.0 * R[1, 1], 0.0]),  # arm 1: at joint_angle = 90 deg
        ((6.0, -3.0, 3.0), lambda c, R: [*(np.asarray(c) + R @ [6.0, -3.0]), 3.0]),  # structure-frame (u, v, w)
    ],
)
def test_anchor_fixes_exactly_the_nodes_within_its_radius(anchor, point):
    c, rot = (12.0, -7.0), 30.0
    a = np.radians(rot)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    shape = JointedShape("X", 30.0, 12.0, 9.0, center=c, rotation=rot)
    arm = 1 if anchor == "arm_end" else 0
    st = jointed_structure(shape, V, (1.0, 0.0, 0.0), anchor=anchor, anchor_radius=5.0, anchor_arm=arm, name="x")
    assert np.allclose(st.anchor_point, point(c, R))
    post = StructureCells(
        *post_cells("square", 6.0, 9.0, V, center=(-60.0, 0.0)), V, np.array([0.0, 0.0, 1.0]), "base", "p"
    )
    mesh = build_hex_mesh([post, st])
    want = _expected_fixed(mesh, 1, st.anchor_point, 5.0)
    got = mesh.clamped[mesh.node_offsets[1] :]
    assert 0 < want.sum() < len(want) and np.array_equal(got, want)
    # The post beside it keeps its base clamp: the nodes at z = 0, and only those.
    base = mesh.clamped[: mesh.node_offsets[1]]
    assert np.array_equal(base, mesh.rest_positions[: mesh.node_offsets[1], 2] == 0.0)
    assert np.allclose(mesh.director[mesh.element_offsets[1]], [np.cos(a), np.sin(a), 0.0])  # rotated with the shape


def test_anchor_that_holds_no_node_is_an_error():
    shape = JointedShape("V", 60.0, 12.0, 6.0)  # the centroid lies between the arms
    with pytest.raises(ValueError, match="no node lies within"):
        jointed_structure(shape, V, (1.0, 0.0, 0.0), anchor="centre", anchor_radius=2.0)
    with pytest.raises(SceneError, match=r"structures\[0\]\.anchor: no node lies within"):
        load_scene(
            scene_with(
                {
                    "type": "jointed",
                    "shape": "V",
                    "arm_length": 60.0,
                    "width": 12.0,
                    "thickness": 6.0,
                    "anchor": "centre",
                    "anchor_radius": 2.0,
                }
            )
        )
    # One node (a 1 um sphere round a grid corner) pins a point: the shape could still turn about it.
    with pytest.raises(ValueError, match=r"1 face-connected piece\(s\) .* not held by the anchor"):
        jointed_structure(JointedShape("X", 30.0, 12.0, 9.0), V, (1.0, 0.0, 0.0), anchor="joint", anchor_radius=1.0)
    with pytest.raises(SceneError, match=r"structures\[0\]\.voxel: 3.0 um is larger than the width 2.0 um"):
        load_scene(scene_with({"type": "jointed", "shape": "X", "width": 2.0}))
    with pytest.raises(SceneError, match="fronds and trunk_length are only for shape = 'palm'"):
        load_scene(scene_with({"type": "jointed", "shape": "X", "fronds": 3}))


def test_free_standing_shape_under_uniform_activation_keeps_its_anchor():
    """An X with an in-plane director along x, held at a small patch under its centre, uniformly
    activated (n_t = 0.6): the anchor nodes stay exactly at rest; the free body strains by
    E ~ -(alpha beta n_c / 2 mu) Q, so the +x arm end moves towards the anchor by ~3.5 % of its
    distance and the +y arm end away from it by ~1.75 %, and opposite arms move as mirror images
    (the anchor is centred: the X keeps its two mirror planes)."""
    shape = JointedShape("X", 24.0, 6.0, 6.0)
    st = jointed_structure(shape, V, (1.0, 0.0, 0.0), anchor="joint", anchor_radius=3.0)
    mesh = build_hex_mesh([st])
    model = Model(mesh, Material(), device="cpu")
    n_c = 0.4
    state = State(model, trans_fraction=1.0 - n_c)
    # Mirror symmetry holds to the solver's tolerance (coarse multigrid cells need not share the
    # mirrors): solve tightly so that the 1e-6 comparison below tests the mechanics.
    report = EquilibriumSolver(model, SolverOptions(rtol=1e-10)).solve(state)
    assert report.converged
    X = mesh.rest_positions
    x = state.positions.numpy()
    u = x - X
    assert np.all(np.isfinite(x)) and np.array_equal(x[mesh.clamped], X[mesh.clamped])
    strain = 0.175 * 1.0 * n_c / 2.0  # alpha / mu * beta * n_c / 2, times Q_xx = 1 (Q_yy = -1/2)
    end_x = np.isclose(X[:, 0], 24.0)
    end_y = np.isclose(X[:, 1], 24.0)
    assert np.mean(u[end_x, 0]) / 24.0 == pytest.approx(-strain, rel=0.15)
    assert np.mean(u[end_y, 1]) / 24.0 == pytest.approx(0.5 * strain, rel=0.15)
    for axis, end in ((0, end_x), (1, end_y)):
        flip = np.where(np.arange(3) == axis, -1.0, 1.0)  # the mirror across the plane normal to `axis`
        opposite = np.isclose(X[:, axis], -24.0)
        # Pair each end node with its mirror image by sorting both sets on (mirrored) coordinates.
        here, there = np.lexsort(X[end].T), np.lexsort((flip * X[opposite]).T)
        assert np.allclose(X[end][here], flip * X[opposite][there])
        assert np.allclose(u[end][here], flip * u[opposite][there], atol=1e-6 * np.abs(u).max())


# -- mesh files -------------------------------------------------------------------------------


def test_box_from_trimesh_equals_the_built_in_square_post(tmp_path):
    box = tmp_path / "box.stl"
    trimesh.creation.box(extents=(30.0, 30.0, 150.0)).export(box)
    cells, origin = voxelize_mesh(load_mesh(box), V)
    want_cells, want_origin = post_cells("square", 30.0, 150.0, V)
    assert np.array_equal(cells, want_cells) and np.allclose(origin, want_origin)
    # Through a scene: a mesh structure, placed at a centre, builds the same hex mesh as the post.
    ply = tmp_path / "box.ply"
    trimesh.creation.box(extents=(150.0, 30.0, 30.0)).export(ply)  # lying along x: stood up by the rotation
    from_file = load_scene(
        scene_with({"type": "mesh", "file": str(ply), "rotate": [0.0, 90.0, 0.0], "center": [40.0, 10.0]})
    )
    post = load_scene(scene_with({"type": "post", "size": 30.0, "height": 150.0, "center": [40.0, 10.0]}))
    a, b = build_hex_mesh(structures_from_scene(from_file)[0]), build_hex_mesh(structures_from_scene(post)[0])
    assert np.allclose(a.rest_positions, b.rest_positions) and np.array_equal(a.hexes, b.hexes)
    assert np.array_equal(a.clamped, b.clamped) and np.array_equal(a.boundary_quads, b.boundary_quads)
    assert np.allclose(structures_from_scene(from_file)[2], [[40.0, 10.0]])


def test_curved_meshes_fill_their_volume_and_keep_their_holes(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    cells, _ = voxelize_mesh(load_mesh(_export(sphere, tmp_path / "s.obj")), 2.0)
    assert cells.sum() * 8.0 == pytest.approx(sphere.volume, rel=0.03)
    torus = trimesh.creation.torus(major_radius=20.0, minor_radius=6.0)
    cells, origin = voxelize_mesh(load_mesh(_export(torus, tmp_path / "t.stl")), 2.0)
    assert cells.sum() * 8.0 == pytest.approx(torus.volume, rel=0.06)
    # The hole: no cell within 10 um of the axis (the tube's inner edge is at 14 um).
    i, j = np.nonzero(cells.any(axis=2))
    r = np.hypot(origin[0] + (i + 0.5) * 2.0, origin[1] + (j + 0.5) * 2.0)
    assert r.min() > 12.0 and r.max() < 28.0
    # Inside-out faces (normals inwards) voxelize the same.
    flipped = torus.copy()
    flipped.invert()
    assert np.array_equal(voxelize_mesh(load_mesh(_export(flipped, tmp_path / "f.stl")), 2.0)[0], cells)


def _export(mesh, path):
    mesh.export(path)
    return path


def test_mesh_file_errors_name_the_field(tmp_path):
    box = trimesh.creation.box(extents=(30.0, 30.0, 30.0))
    open_box = box.copy()
    open_box.update_faces(np.arange(len(open_box.faces)) >= 2)  # drop one side: a hole
    opened = _export(open_box, tmp_path / "open.stl")
    with pytest.raises(SceneError, match=r"structures\[0\]\.file: .*is not watertight"):
        load_scene(scene_with({"type": "mesh", "file": str(opened)}))
    closed = _export(box, tmp_path / "box.stl")
    with pytest.raises(
        SceneError, match=r"structures\[0\]\.file: the mesh .* is smaller than a voxel .* along x, y, z"
    ):
        load_scene(scene_with({"type": "mesh", "file": str(closed), "scale": 0.05}))
    with pytest.raises(SceneError, match=r"structures\[0\]\.file: mesh file .* does not exist"):
        load_scene(scene_with({"type": "mesh", "file": str(tmp_path / "nope.stl")}))
    with pytest.raises(SceneError, match="clamp = 'anchor' needs anchor"):
        load_scene(scene_with({"type": "mesh", "file": str(closed), "clamp": "anchor"}))
    # A second body hovering above the first: nothing holds it.
    two = trimesh.util.concatenate(
        [box, trimesh.creation.box(extents=(12.0, 12.0, 12.0)).apply_translation([0.0, 0.0, 40.0])]
    )
    floating = _export(two, tmp_path / "two.stl")
    with pytest.raises(
        SceneError, match=r"structures\[0\]\.clamp: 1 face-connected piece\(s\) .* do not reach the clamp plane"
    ):
        load_scene(scene_with({"type": "mesh", "file": str(floating)}))
    with pytest.raises(SceneError, match=r"structures\[0\] and structures\[1\] overlap"):
        load_scene(
            scene_with({"type": "mesh", "file": str(closed)}, {"type": "post", "size": 12.0, "center": [20.0, 0.0]})
        )


def test_mesh_anchor_fixes_the_nodes_within_its_radius(tmp_path):
    path = _export(trimesh.creation.box(extents=(30.0, 12.0, 9.0)), tmp_path / "bar.stl")
    st = mesh_structure(
        path, V, (1.0, 0.0, 0.0), center=(5.0, 0.0), clamp="anchor", anchor=(-10.0, 0.0, 0.0), anchor_radius=4.0
    )
    mesh = build_hex_mesh([st])
    assert np.array_equal(mesh.clamped, _expected_fixed(mesh, 0, (-10.0, 0.0, 0.0), 4.0)) and mesh.clamped.sum() > 0
