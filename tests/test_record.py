"""Recorders that read a result file: USD animation, XDMF sidecar, figures.

The result files here are synthetic (written with h5py in the LAYOUT.md layout, geometry from the
numpy-only voxelizer), so these tests need neither Warp nor a simulation.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdLux

from lcewarp.geometry import StructureCells, build_hex_mesh
from lcewarp.record.plots import CIS_RGB, TRANS_RGB, cis_rgb, plot_pattern, plot_result, plot_snapshot
from lcewarp.record.usd import UsdStageWriter, write_usd
from lcewarp.record.xdmf import write_xdmf

FRAME_EVERY = 0.5  # s
LIGHTS = [  # propagation directions: straight down, oblique in the xz plane, straight up
    {"name": "UV 365", "direction": (0.0, 0.0, -1.0), "intensity": 40.0, "frames_on": (2, 6)},
    {"name": "blue-470", "direction": (np.sqrt(0.5), 0.0, -np.sqrt(0.5)), "intensity": 12.5, "frames_on": (4, 8)},
    {"name": "from below", "direction": (0.0, 0.0, 1.0), "intensity": 3.0, "frames_on": (0, 1)},
]


def synthetic_result(
    path, centers, cells=(2, 2, 4), voxel=5.0, frames=8, fields=("positions", "trans_fraction", "intensity"), lost=(),
    writer="h5py",
):  # fmt: skip
    """Write a result file of square posts at ``centers`` (P, 2) um that bend (post p along x for
    even p, along y for odd p, displacement ~ (z/H)^2) while their trans fraction drops from 1
    (frame 0) to 0 at the top (last frame). ``lost``: (frame, post) pairs with NaN tip and twist.
    writer: "h5py" writes the LAYOUT.md contract directly; "ResultWriter" goes through the
    simulator's own writer (lcewarp.record.hdf5). Returns a dict of the arrays written."""
    nx, ny, nz = cells
    structures = [
        StructureCells(
            cells=np.ones(cells, dtype=bool),
            origin=np.array([cx - 0.5 * nx * voxel, cy - 0.5 * ny * voxel, 0.0]),
            voxel=voxel,
            director=np.array([0.0, 0.0, 1.0]),
            name=f"post {p}" if p else "post A/1",
        )
        for p, (cx, cy) in enumerate(centers)
    ]
    mesh = build_hex_mesh(structures)
    rest = mesh.rest_positions
    P, N, T = len(centers), len(rest), frames
    height = nz * voxel
    owner = mesh.structure_of_node
    surface_nodes = np.unique(mesh.boundary_quads).astype(np.int32)
    surface_quads = np.searchsorted(surface_nodes, mesh.boundary_quads).astype(np.int32)
    structure_of_quad = owner[mesh.boundary_quads[:, 0]].astype(np.int32)

    time = np.arange(T) * FRAME_EVERY
    ramp = np.arange(T) / (T - 1)  # 0 .. 1
    shape = (rest[:, 2] / height) ** 2
    bend_axis = np.where(owner % 2 == 0, 0, 1)
    u = np.zeros((T, N, 3))
    u[:, np.arange(N), bend_axis] = 3.0 * (1 + owner)[None, :] * ramp[:, None] * shape[None, :]
    positions = rest[None] + u
    trans = 1.0 - ramp[:, None] * (rest[:, 2] / height)[None, :]
    intensity = 40.0 * np.exp(-(height - rest[:, 2]) / 10.0)[None, :] * np.ones((T, 1))

    top = rest[:, 2] >= height - 1e-9
    tip = np.stack([np.stack([u[t, top & (owner == p)].mean(axis=0) for p in range(P)]) for t in range(T)])
    twist = 0.5 * ramp[:, None] * np.arange(1, P + 1)[None, :]
    for t, p in lost:
        tip[t, p] = np.nan
        twist[t, p] = np.nan
    light_on = np.zeros((T, len(LIGHTS)), dtype=np.int8)
    for k, light in enumerate(LIGHTS):
        light_on[slice(*light["frames_on"]), k] = 1

    values = {"positions": positions, "trans_fraction": trans, "intensity": intensity}
    arrays = {
        "mesh": mesh,
        "surface_nodes": surface_nodes,
        "surface_quads": surface_quads,
        "structure_of_quad": structure_of_quad,
        "surface_positions": positions[:, surface_nodes].astype(np.float32),
        "surface_trans": trans[:, surface_nodes].astype(np.float32),
        "light_on": light_on,
        "time": time,
    }
    name = "two posts" if P == 2 else f"array of {P}"
    if writer == "ResultWriter":
        from lcewarp.record.hdf5 import Frame, ResultHeader, ResultWriter

        header = ResultHeader(
            rest_positions=rest, hexes=mesh.hexes, structure_of_node=owner, structure_names=list(mesh.names),
            rest_centers=np.asarray(centers, dtype=np.float64),
            surface_nodes=surface_nodes,
            surface_quads=surface_quads,
            structure_of_quad=structure_of_quad, light_directions=[light["direction"] for light in LIGHTS],
            light_intensities=[light["intensity"] for light in LIGHTS], light_names=[light["name"] for light in LIGHTS],
            light_on_intervals=[None] * len(LIGHTS), fields=list(fields),
            attrs={"name": name, "frame_every": FRAME_EVERY, "dt": 0.01, "duration": time[-1]},
        )  # fmt: skip
        out = ResultWriter(path, header)
        for t in range(T):
            out.append(
                Frame(
                    time=time[t], tip=tip[t], twist=twist[t], surface_positions=arrays["surface_positions"][t],
                    surface_trans_fraction=arrays["surface_trans"][t], light_on=light_on[t], positions=positions[t],
                    trans_fraction=trans[t], fields={n: values[n][t] for n in fields},
                )
            )  # fmt: skip
        out.close(complete=True, wall_time=1.0)
        return arrays

    strings = h5py.string_dtype("utf-8")
    with h5py.File(path, "w", libver="latest") as f:
        f["time"] = time
        f["tip"] = tip
        f["twist"] = twist
        f["rest_positions"] = rest
        f["hexes"] = mesh.hexes.astype(np.int32)
        f["structure_of_node"] = owner.astype(np.int32)
        f["rest_centers"] = np.asarray(centers, dtype=np.float64)
        f.create_dataset("structure_names", data=list(mesh.names), dtype=strings)
        f["surface_nodes"] = surface_nodes
        f["surface_quads"] = surface_quads
        f["structure_of_quad"] = structure_of_quad
        f["surface_positions"] = positions[:, surface_nodes].astype(np.float32)
        f["surface_trans_fraction"] = trans[:, surface_nodes].astype(np.float32)
        f["light_on"] = light_on
        g = f.create_group("lights")
        g["direction"] = np.array([light["direction"] for light in LIGHTS], dtype=np.float64)
        g["intensity"] = np.array([light["intensity"] for light in LIGHTS], dtype=np.float64)
        g.create_dataset("names", data=[light["name"] for light in LIGHTS], dtype=strings)
        g["on_intervals_0"] = np.array([[1.0, 3.0]])
        h = f.create_group("fields")
        for field in fields:
            h[field] = values[field]
        f.attrs.update(
            {
                "format": "lcewarp-result",
                "format_version": 1,
                "name": name,
                "frame_every": FRAME_EVERY,
                "frames_written": T,
                "complete": True,
                "source": "simulation",
                "dt": 0.01,
                "duration": time[-1],
            }
        )
    return arrays


@pytest.fixture(scope="module")
def two_posts(tmp_path_factory):
    path = tmp_path_factory.mktemp("record") / "two_posts.h5"
    data = synthetic_result(path, [(0.0, 0.0), (30.0, 0.0)], lost=[(3, 1)])
    return path, data


def _meshes(stage):
    return [UsdGeom.Mesh(p) for p in stage.GetPrimAtPath("/World/Structures").GetChildren()]


def test_cis_colour_map_endpoints():
    rgb = cis_rgb(np.array([1.0, 0.0, 0.5, 1.2, np.nan], dtype=np.float32))
    np.testing.assert_allclose(rgb[0], TRANS_RGB)  # all trans: blue
    np.testing.assert_allclose(rgb[1], CIS_RGB)  # all cis: yellow
    np.testing.assert_allclose(rgb[2], 0.5 * (np.array(TRANS_RGB) + np.array(CIS_RGB)))
    np.testing.assert_allclose(rgb[3], TRANS_RGB)  # clipped
    assert np.isnan(rgb[4]).all()
    assert TRANS_RGB == (0.0, 0.0, 1.0) and CIS_RGB == (1.0, 1.0, 0.0)


def test_usd_round_trip(two_posts):
    h5_path, data = two_posts
    usd_path = write_usd(h5_path)
    assert usd_path == h5_path.with_suffix(".usda")  # small result: text
    stage = Usd.Stage.Open(str(usd_path))
    T = len(data["time"])
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(1e-6)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == T - 1
    assert stage.GetTimeCodesPerSecond() == pytest.approx(1.0 / FRAME_EVERY)
    assert stage.GetFramesPerSecond() == pytest.approx(1.0 / FRAME_EVERY)

    meshes = _meshes(stage)
    assert [m.GetPath().name for m in meshes] == ["post_A_1", "post_1"]
    positions, trans = data["surface_positions"], data["surface_trans"]
    owner_of_surface_node = data["mesh"].structure_of_node[data["surface_nodes"]]
    for s, mesh in enumerate(meshes):
        assert mesh.GetPrim().GetCustomDataByKey("lcewarp:structure_index") == s
        counts = np.array(mesh.GetFaceVertexCountsAttr().Get())
        indices = np.array(mesh.GetFaceVertexIndicesAttr().Get())
        assert len(counts) == np.count_nonzero(data["structure_of_quad"] == s) and (counts == 4).all()
        surface_node = np.array(mesh.GetPrim().GetAttribute("lcewarp:surfaceNode").Get())
        assert len(surface_node) == np.count_nonzero(owner_of_surface_node == s)
        # Local topology maps back onto the result's quads of this structure.
        quads_back = np.sort(surface_node[indices.reshape(-1, 4)], axis=1)
        expected = np.sort(data["surface_quads"][data["structure_of_quad"] == s], axis=1)
        np.testing.assert_array_equal(quads_back[np.lexsort(quads_back.T)], expected[np.lexsort(expected.T)])
        # Topology is written once; points, extent and colours are sampled at every frame.
        assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() == 0
        points_attr = mesh.GetPointsAttr()
        assert points_attr.GetTimeSamples() == list(range(T))
        assert mesh.GetExtentAttr().GetNumTimeSamples() == T
        color = mesh.GetDisplayColorPrimvar()
        assert color.GetInterpolation() == UsdGeom.Tokens.vertex and color.GetAttr().GetNumTimeSamples() == T
        for t in (0, T // 2, T - 1):
            points = np.array(points_attr.Get(t))
            np.testing.assert_array_equal(points, positions[t, surface_node])
            extent = np.array(mesh.GetExtentAttr().Get(t))
            np.testing.assert_allclose(extent, [points.min(axis=0), points.max(axis=0)])
            np.testing.assert_allclose(np.array(color.Get(t)), cis_rgb(trans[t, surface_node]), atol=1e-6)
        assert np.abs(np.array(points_attr.Get(T - 1)) - np.array(points_attr.Get(0))).max() > 1.0  # the post bends
        colors0, colors_end = np.array(color.Get(0)), np.array(color.Get(T - 1))
        np.testing.assert_allclose(colors0, np.broadcast_to(TRANS_RGB, colors0.shape))  # n_t = 1 everywhere: blue
        top = trans[T - 1, surface_node] == 0.0
        assert top.any()
        np.testing.assert_allclose(colors_end[top], np.broadcast_to(CIS_RGB, colors_end[top].shape))  # n_t = 0: yellow

    lights = stage.GetPrimAtPath("/World/Lights").GetChildren()
    assert len(lights) == len(LIGHTS)
    for light, spec in zip(lights, LIGHTS):
        lux = UsdLux.DistantLight(light)
        on = data["light_on"][:, LIGHTS.index(spec)]
        intensity = np.array([lux.GetIntensityAttr().Get(t) for t in range(T)])
        np.testing.assert_allclose(intensity, np.where(on == 1, spec["intensity"], 0.0))
        travel = UsdGeom.Xformable(light).ComputeLocalToWorldTransform(0).TransformDir(Gf.Vec3d(0, 0, -1))
        np.testing.assert_allclose(np.array(travel), spec["direction"], atol=1e-6)
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    assert camera
    # The camera looks at the scene: the bounding-box centre lies on its -Z axis.
    to_camera = UsdGeom.Xformable(camera).ComputeLocalToWorldTransform(0).GetInverse()
    center = to_camera.Transform(Gf.Vec3d(15.0, 0.0, 10.0))
    assert center[2] < 0 and abs(center[0]) < 0.2 * -center[2] and abs(center[1]) < 0.2 * -center[2]


def test_usdc_by_extension_with_stride(two_posts, tmp_path):
    h5_path, data = two_posts
    usd_path = write_usd(h5_path, tmp_path / "run.usdc", frame_stride=3)
    assert usd_path.read_bytes()[:8] == b"PXR-USDC"
    stage = Usd.Stage.Open(str(usd_path))
    T = len(data["time"])
    codes = list(range(0, T, 3))
    assert stage.GetEndTimeCode() == codes[-1]
    assert stage.GetTimeCodesPerSecond() == pytest.approx(1.0 / FRAME_EVERY)  # still real time
    mesh = _meshes(stage)[0]
    assert mesh.GetPointsAttr().GetTimeSamples() == codes
    surface_node = np.array(mesh.GetPrim().GetAttribute("lcewarp:surfaceNode").Get())
    np.testing.assert_array_equal(
        np.array(mesh.GetPointsAttr().Get(codes[-1])), data["surface_positions"][codes[-1], surface_node]
    )


def test_stage_writer_streams_with_incremental_saves_and_skips_lost_frames(two_posts, tmp_path):
    _, data = two_posts
    path = tmp_path / "stream.usdc"
    T = len(data["time"])
    mesh = data["mesh"]
    lost_nodes = mesh.structure_of_node[data["surface_nodes"]] == 1
    with UsdStageWriter(
        path, data["surface_quads"], data["structure_of_quad"], mesh.names, len(data["surface_nodes"]),
        LIGHTS, FRAME_EVERY, flush_bytes=1, camera=False,
    ) as writer:  # fmt: skip
        for t in range(T):
            positions = data["surface_positions"][t].copy()
            if t == 3:
                positions[lost_nodes] = np.nan  # structure 1 lost at frame 3
            writer.add_frame(t, data["time"][t], positions, data["surface_trans"][t], data["light_on"][t])
            if t == 0:
                assert path.stat().st_size > 0  # saved incrementally already
    stage = Usd.Stage.Open(str(path))
    first, second = _meshes(stage)
    assert first.GetPointsAttr().GetTimeSamples() == list(range(T))
    assert second.GetPointsAttr().GetTimeSamples() == [t for t in range(T) if t != 3]
    assert second.GetDisplayColorPrimvar().GetAttr().GetNumTimeSamples() == T
    assert stage.GetEndTimeCode() == T - 1
    assert json_metadata_ok(stage)


def json_metadata_ok(stage) -> bool:
    data = stage.GetRootLayer().customLayerData
    return data["lcewarp:format"] == "lcewarp-usd" and data["lcewarp:frame_every_s"] == FRAME_EVERY


def _check_heavy(item, f, h5_name):
    """An HDF DataItem: file name, existing dataset, dimensions and number type."""
    assert item.get("Format") == "HDF"
    name, path = item.text.strip().split(":")
    assert name == h5_name
    ds = f[path]
    assert tuple(int(n) for n in item.get("Dimensions").split()) == ds.shape
    assert (item.get("NumberType"), int(item.get("Precision"))) in {
        ("Float", ds.dtype.itemsize), ("Int", ds.dtype.itemsize), ("Char", 1), ("UChar", 1)
    }  # fmt: skip
    assert ds.dtype.kind == ("f" if item.get("NumberType") == "Float" else "i")
    return path, ds


def _check_frame_item(item, f, h5_name, t):
    """A hyperslab DataItem selecting frame t of a (T, N, ...) dataset."""
    assert item.get("ItemType") == "HyperSlab"
    selection, heavy = list(item)
    path, ds = _check_heavy(heavy, f, h5_name)
    rank = ds.ndim
    assert selection.get("Dimensions") == f"3 {rank}"
    start, stride, count = np.array(selection.text.split(), dtype=int).reshape(3, rank)
    np.testing.assert_array_equal(start, [t] + [0] * (rank - 1))
    np.testing.assert_array_equal(stride, 1)
    np.testing.assert_array_equal(count, (1,) + ds.shape[1:])
    assert tuple(int(n) for n in item.get("Dimensions").split()) == ds.shape[1:]
    return path


@pytest.mark.parametrize("with_positions", [True, False])
def test_xdmf_sidecar(tmp_path, with_positions):
    h5_path = tmp_path / "xdmf_run.h5"
    fields = ("positions", "trans_fraction", "intensity") if with_positions else ("trans_fraction",)
    data = synthetic_result(h5_path, [(0.0, 0.0), (30.0, 0.0)], frames=5, fields=fields)
    xdmf_path = write_xdmf(h5_path)
    assert xdmf_path == tmp_path / "xdmf_run.xdmf"
    root = ET.parse(xdmf_path).getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    collections = {g.get("Name"): g for g in root.find("Domain").findall("Grid")}
    assert set(collections) == {"surface", "volume"}
    series = collections["volume"]
    assert series.get("GridType") == "Collection" and series.get("CollectionType") == "Temporal"
    grids = series.findall("Grid")
    assert len(grids) == 5
    hexes = data["mesh"].hexes
    with h5py.File(h5_path, "r") as f:
        for t, grid in enumerate(grids):
            assert float(grid.find("Time").get("Value")) == pytest.approx(data["time"][t])
            topology = grid.find("Topology")
            assert topology.get("TopologyType") == "Hexahedron"
            assert int(topology.get("NumberOfElements")) == len(hexes) and topology.get("NodesPerElement") == "8"
            assert _check_heavy(topology.find("DataItem"), f, "xdmf_run.h5")[0] == "/hexes"
            geometry = grid.find("Geometry")
            assert geometry.get("GeometryType") == "XYZ"
            if with_positions:
                assert _check_frame_item(geometry.find("DataItem"), f, "xdmf_run.h5", t) == "/fields/positions"
            else:
                assert _check_heavy(geometry.find("DataItem"), f, "xdmf_run.h5")[0] == "/rest_positions"
            attributes = {a.get("Name"): a for a in grid.findall("Attribute")}
            assert set(attributes) == {"structure"} | set(fields) - {"positions"}
            assert all(a.get("Center") == "Node" and a.get("AttributeType") == "Scalar" for a in attributes.values())
            assert _check_heavy(attributes["structure"].find("DataItem"), f, "xdmf_run.h5")[0] == "/structure_of_node"
            for name in set(fields) - {"positions"}:
                assert _check_frame_item(attributes[name].find("DataItem"), f, "xdmf_run.h5", t) == f"/fields/{name}"
    # The stored hex order is VTK's / XDMF's: with corners 0:(0,0,0) 1:(1,0,0) 3:(0,1,0) 4:(0,0,1)
    # the edge vectors 0->1, 0->3, 0->4 are +x, +y, +z and every hex has a positive volume.
    x = data["mesh"].rest_positions[hexes]
    edges = np.stack([x[:, 1] - x[:, 0], x[:, 3] - x[:, 0], x[:, 4] - x[:, 0]], axis=1)
    voxel = 5.0
    np.testing.assert_allclose(edges, np.broadcast_to(voxel * np.eye(3), edges.shape))
    np.testing.assert_allclose(x[:, 6] - x[:, 0], voxel)


def _png_ok(path, min_bytes=10_000):
    data = path.read_bytes()
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > min_bytes


def test_plots_of_two_posts_with_a_lost_frame(two_posts, tmp_path):
    h5_path, _ = two_posts
    paths = plot_result(h5_path, out_prefix=tmp_path / "fig" / "two")
    assert [p.name for p in paths] == ["two_trajectory.png", "two_time.png"]
    assert all(_png_ok(p) for p in paths)
    (one,) = plot_result(h5_path, out_prefix=tmp_path / "one", structures=["post 1"])[:1]
    assert _png_ok(one)


def test_plots_of_an_array(tmp_path):
    h5_path = tmp_path / "array.h5"
    centers = [(x, y) for x in np.arange(4) * 20.0 for y in np.arange(3) * 20.0]
    synthetic_result(h5_path, centers, cells=(1, 1, 3), frames=6, fields=(), lost=[(2, 0), (3, 5)])
    paths = plot_result(h5_path)
    assert paths == [tmp_path / "array_trajectory.png", tmp_path / "array_time.png"]
    assert all(_png_ok(p) for p in paths)
    pattern = plot_pattern(h5_path, [0.0, 1.0, 2.5], tmp_path / "pattern.png")
    assert _png_ok(pattern)
    assert _png_ok(plot_snapshot(h5_path, 2.0, tmp_path / "whole.png"))
    assert _png_ok(plot_snapshot(h5_path, 2.0, tmp_path / "corner.png", region=(-10.0, 30.0, -10.0, 10.0)))
    with pytest.raises(ValueError, match="region"):
        plot_snapshot(h5_path, 2.0, tmp_path / "none.png", region=(500.0, 600.0, 500.0, 600.0))


def test_files_of_the_simulators_writer(tmp_path):
    """The same checks on a file written by lcewarp.record.hdf5.ResultWriter (resizable, chunked,
    compressed datasets; no frames_written attribute), to catch drift from LAYOUT.md."""
    h5_path = tmp_path / "writer.h5"
    data = synthetic_result(h5_path, [(0.0, 0.0), (30.0, 0.0)], frames=5, writer="ResultWriter", lost=[(2, 0)])
    stage = Usd.Stage.Open(str(write_usd(h5_path)))
    assert stage.GetEndTimeCode() == 4 and stage.GetTimeCodesPerSecond() == pytest.approx(1.0 / FRAME_EVERY)
    mesh = _meshes(stage)[1]
    surface_node = np.array(mesh.GetPrim().GetAttribute("lcewarp:surfaceNode").Get())
    np.testing.assert_array_equal(np.array(mesh.GetPointsAttr().Get(4)), data["surface_positions"][4, surface_node])
    grids = ET.parse(write_xdmf(h5_path)).getroot().find("Domain/Grid[@Name='volume']").findall("Grid")
    assert len(grids) == 5
    with h5py.File(h5_path, "r") as f:
        for t, grid in enumerate(grids):
            assert _check_frame_item(grid.find("Geometry/DataItem"), f, "writer.h5", t) == "/fields/positions"
    assert all(_png_ok(p) for p in plot_result(h5_path))


def test_frames_deflated_on_threads_read_back_through_hdf5s_own_filters(tmp_path):
    """write_deflated encodes the chunks itself (shuffle, then deflate) and HDF5 decodes them with
    its filters: the values come back exactly, an edge chunk included, for float32 and float64
    rows and vectors; the file is no bigger than HDF5's own encoding of the same frames."""
    from concurrent.futures import ThreadPoolExecutor

    from lcewarp.record.hdf5 import LIBVER, write_deflated

    rng = np.random.default_rng(3)
    frames = {
        "positions": rng.normal(0.0, 50.0, (2, 1000, 3)).astype(np.float32),
        "trans_fraction": 1.0 - 0.05 * rng.random((2, 1000)),
    }
    sizes = {}
    for how in ("threads", "hdf5"):
        path = tmp_path / f"{how}.h5"
        with h5py.File(path, "w", libver=LIBVER) as f, ThreadPoolExecutor(2) as pool:
            for name, v in frames.items():
                d = f.create_dataset(
                    name,
                    shape=(0, *v.shape[1:]),
                    maxshape=(None, *v.shape[1:]),
                    dtype=v.dtype,
                    chunks=(1, 300, *v.shape[2:]),  # 1000 rows: three whole chunks and an edge chunk
                    compression="gzip",
                    compression_opts=1,
                    shuffle=True,
                )
                d.resize(len(v), axis=0)
                for k in range(len(v)):
                    if how == "threads":
                        write_deflated(d, k, v[k], pool)
                    else:
                        d[k] = v[k]
        with h5py.File(path, "r") as f:
            for name, v in frames.items():
                assert np.array_equal(f[name][...], v)
            sizes[how] = sum(f[name].id.get_storage_size() for name in frames)
    assert sizes["threads"] <= 1.01 * sizes["hdf5"]
