"""Results open in the readers researchers use: VTK's XDMF reader (ParaView's), built on HDF5 1.14.

h5py 3.16 bundles HDF5 2.0, whose newest object versions HDF5 1.14 cannot decode ("bad version
number for layout message"); the result writer bounds them to 1.10-1.14. These tests read a
fresh result through VTK's own HDF5, independently of h5py.
"""

import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

import lcewarp

vtk_xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonCore import vtkLogger  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline  # noqa: E402

vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)  # its hyperslab-geometry notice is harmless


def small_run(out_dir, name="readers", **output):
    """A lit, bending post (trans fraction recorded, positions not: the default output)."""
    scene = {
        "simulation": {"name": name, "duration": 8.0, "dt": 2.0, "voxel": 3.0, "device": "cpu"},
        "structures": [{"type": "post", "size": 6.0, "height": 30.0, "director": {"theta": 55.0, "phi": 90.0}}],
        "lights": [{"direction": [-1.0, 0.0, -0.2], "intensity": 200.0}],
        "output": {"frame_every": 2.0, "usd": False, "plots": False, **output},
    }
    return lcewarp.run(scene, out_dir=out_dir)


def read_xdmf(path):
    """{time: {grid name: vtkUnstructuredGrid}} for every time step of an XDMF file ("" for a lone grid)."""
    reader = vtk_xdmf.vtkXdmfReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    steps = reader.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    out = {}
    for t in steps:
        reader.UpdateTimeStep(t)
        data = reader.GetOutputDataObject(0)
        if not data.IsA("vtkMultiBlockDataSet"):  # a single grid comes back as itself
            out[t] = {"": _copy(data)}
            continue
        names = [data.GetMetaData(k).Get(data.NAME()) for k in range(data.GetNumberOfBlocks())]
        out[t] = {name: _copy(data.GetBlock(k)) for k, name in enumerate(names)}
    return out


def _copy(grid):
    copy = grid.NewInstance()
    copy.DeepCopy(grid)
    return copy


def points(grid):
    return vtk_to_numpy(grid.GetPoints().GetData())


def point_array(grid, name):
    array = grid.GetPointData().GetArray(name)
    assert array is not None, f"no point array {name!r}"
    return vtk_to_numpy(array)


def test_vtk_reads_every_step_and_field_of_a_fresh_result(tmp_path):
    result = small_run(tmp_path)
    steps = read_xdmf(result.files["xdmf"])
    with h5py.File(result.files["h5"], "r") as f:
        np.testing.assert_allclose(sorted(steps), f["time"][...])
        rest = f["rest_positions"][...]
        for k, t in enumerate(sorted(steps)):
            surface, volume = steps[t]["surface"], steps[t]["volume"]
            np.testing.assert_array_equal(points(surface), f["surface_positions"][k])
            np.testing.assert_array_equal(point_array(surface, "trans_fraction"), f["surface_trans_fraction"][k])
            assert surface.GetNumberOfCells() == len(f["surface_quads"])
            np.testing.assert_array_equal(points(volume), rest)  # positions were not recorded
            np.testing.assert_array_equal(point_array(volume, "trans_fraction"), f["fields/trans_fraction"][k])
            np.testing.assert_array_equal(point_array(volume, "structure"), f["structure_of_node"][...])
            assert volume.GetNumberOfCells() == len(f["hexes"])


def test_the_default_sidecar_shows_the_motion(tmp_path):
    """The surface grid moves: at the last step its top-face nodes have moved from rest by the
    recorded tip displacement (the top face lies wholly on the surface)."""
    result = small_run(tmp_path)
    steps = read_xdmf(result.files["xdmf"])
    with h5py.File(result.files["h5"], "r") as f:
        surface_rest = f["rest_positions"][...][f["surface_nodes"][...]]
    first, last = steps[min(steps)]["surface"], steps[max(steps)]["surface"]
    np.testing.assert_allclose(points(first), surface_rest, atol=1e-4)
    top = surface_rest[:, 2] > surface_rest[:, 2].max() - 1e-6
    moved = (points(last)[top] - surface_rest[top]).mean(axis=0)
    tip = result.tip[-1, 0]
    assert np.linalg.norm(tip) > 0.1  # the post did bend
    np.testing.assert_allclose(moved, tip, atol=1e-4 * max(1.0, np.abs(tip).max()))


def tips_sidecar(h5_path, xdmf_path):
    """A throwaway XDMF whose grids are the structures' tips (Polyvertex at /tip[t], twist as an
    attribute): VTK's HDF5 then decodes the tip and twist datasets too."""
    with h5py.File(h5_path, "r") as f:
        T, P, _ = f["tip"].shape
    root = ET.Element("Xdmf", {"Version": "3.0"})
    series = ET.SubElement(
        ET.SubElement(root, "Domain"), "Grid", {"Name": "tips", "GridType": "Collection", "CollectionType": "Temporal"}
    )
    for t in range(T):
        grid = ET.SubElement(series, "Grid", {"Name": f"tips_{t}", "GridType": "Uniform"})
        ET.SubElement(grid, "Time", {"Value": str(t)})
        ET.SubElement(grid, "Topology", {"TopologyType": "Polyvertex", "NumberOfElements": str(P)})
        for parent, path, shape in (
            (ET.SubElement(grid, "Geometry", {"GeometryType": "XYZ"}), "/tip", (T, P, 3)),
            (ET.SubElement(grid, "Attribute", {"Name": "twist", "Center": "Node"}), "/twist", (T, P)),
        ):
            rank = len(shape)
            slab = ET.SubElement(
                parent, "DataItem", {"ItemType": "HyperSlab", "Dimensions": " ".join(map(str, shape[1:]))}
            )
            selection = ET.SubElement(slab, "DataItem", {"Dimensions": f"3 {rank}", "Format": "XML"})
            selection.text = " ".join(map(str, [t] + [0] * (rank - 1) + [1] * rank + [1, *shape[1:]]))
            heavy = ET.SubElement(
                slab,
                "DataItem",
                {"Dimensions": " ".join(map(str, shape)), "NumberType": "Float", "Precision": "8", "Format": "HDF"},
            )
            heavy.text = f"{h5_path.name}:{path}"
    xdmf_path.write_bytes(ET.tostring(root))
    return xdmf_path


def test_vtk_reads_the_tip_and_twist_series(tmp_path):
    result = small_run(tmp_path)
    steps = read_xdmf(tips_sidecar(result.files["h5"], tmp_path / "tips.xdmf"))
    for k, t in enumerate(sorted(steps)):
        grid = steps[t][""]
        np.testing.assert_array_equal(points(grid), result.tip[k])
        np.testing.assert_array_equal(point_array(grid, "twist"), result.twist[k])


def test_the_hdf5_reader_of_vtk_is_one_that_the_version_bound_matters_to(tmp_path, monkeypatch):
    """The check above can fail: written with the newest object versions (libver "latest"), the
    same result is unreadable to VTK's HDF5 1.14. Skipped where VTK's HDF5 reads those too."""
    import lcewarp.record.hdf5 as hdf5

    monkeypatch.setattr(hdf5, "LIBVER", "latest")
    result = small_run(tmp_path, name="latest")
    if hdf5.h5py.version.hdf5_version_tuple < (2, 0, 0):
        pytest.skip(f"h5py's HDF5 {hdf5.h5py.version.hdf5_version} writes nothing that HDF5 1.14 cannot read")
    surface = read_xdmf(result.files["xdmf"])[max(result.time)]["surface"]
    with h5py.File(result.files["h5"], "r") as f:
        expected = f["surface_positions"][-1]
    readable = surface.GetPoints() is not None and np.array_equal(points(surface), expected)
    if readable:
        pytest.skip("this VTK reads HDF5 2.0 object versions: the bound is not exercised here")
