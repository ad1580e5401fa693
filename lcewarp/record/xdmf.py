"""XDMF 3 sidecar of a result file, so that ParaView (or VisIt) opens the structures over time.

The sidecar holds no data: every DataItem points into the .h5 (by its file name relative to the
.xdmf, so the pair can be moved together). Two temporal collections of Uniform grids, one grid
per frame:

``surface`` (the motion, at no extra storage: a run always writes the surface nodes' positions,
float32, 12 bytes per surface node and frame):

* Topology ``Quadrilateral`` from ``/surface_quads`` (indices into the surface nodes, outward).
* Geometry ``XYZ`` (um): frame t of ``/surface_positions`` (T, S, 3) through a hyperslab.
* Attributes: ``trans_fraction`` (node, frame t of ``/surface_trans_fraction``) and the static
  ``structure`` index of each quad (cell, ``/structure_of_quad``).

``volume`` (the hexes; it moves only where the run recorded ``positions`` in output.fields,
24 bytes per node and frame before compression):

* Topology ``Hexahedron`` from ``/hexes``. Their local node order (kernels/common.py,
  ``HEX_CORNERS``) is 0:(0,0,0) 1:(1,0,0) 2:(1,1,0) 3:(0,1,0) 4..7 the same at z = 1, which is
  exactly the VTK / XDMF hexahedron order (bottom face counter-clockwise seen from +z, then the
  top face), so the connectivity is used as is.
* Geometry ``XYZ`` (um): frame t of ``/fields/positions`` (T, N, 3) through an HDF5 hyperslab when
  the run recorded positions, else the rest positions ``/rest_positions``.
* Node attributes: every other dataset of ``/fields`` at frame t (hyperslab; ``trans_fraction``,
  ``intensity`` mW/cm^2, ...), and the static ``structure`` index from ``/structure_of_node``.

Checked with VTK 9.7's vtkXdmfReader (ParaView's "XDMF Reader", HDF5 1.14): every frame's points,
quads, hexes (VTK_HEXAHEDRON, positive volumes) and fields come back as written. That reader logs "Cannot find
DataItem element in geometry xml, no caching possible" for hyperslab geometry: harmless, it only
means the geometry is (rightly) re-read for every frame.

Displacement is not written: ParaView's Calculator (``coords - coordsX...``) or ``Warp By
Vector`` with a rest-geometry file derive it, and XDMF function items are read unevenly by
ParaView's two XDMF readers.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from lcewarp.record.hdf5 import open_for_reading
from lcewarp.record.plots import frame_count

# (NumberType, Precision) of the numpy kinds XDMF knows.
_NUMBER_TYPES = {
    ("f", 4): ("Float", "4"),
    ("f", 8): ("Float", "8"),
    ("i", 1): ("Char", "1"),
    ("u", 1): ("UChar", "1"),
    ("i", 2): ("Short", "2"),
    ("u", 2): ("UShort", "2"),
    ("i", 4): ("Int", "4"),
    ("u", 4): ("UInt", "4"),
    ("i", 8): ("Int", "8"),
    ("u", 8): ("UInt", "8"),
    ("b", 1): ("UChar", "1"),
}


def _dims(shape) -> str:
    return " ".join(str(int(n)) for n in shape)


def _number_type(dtype: np.dtype) -> dict:
    key = (dtype.kind, dtype.itemsize)
    if key not in _NUMBER_TYPES:
        raise ValueError(f"XDMF has no number type for {dtype}")
    number_type, precision = _NUMBER_TYPES[key]
    return {"NumberType": number_type, "Precision": precision}


def _heavy_item(parent, h5_name: str, path: str, dataset: h5py.Dataset) -> ET.Element:
    """DataItem naming a whole HDF5 dataset."""
    item = ET.SubElement(
        parent, "DataItem", {"Dimensions": _dims(dataset.shape), **_number_type(dataset.dtype), "Format": "HDF"}
    )
    item.text = f"{h5_name}:{path}"
    return item


def _frame_item(parent, h5_name: str, path: str, dataset: h5py.Dataset, frame: int) -> ET.Element:
    """Hyperslab DataItem selecting ``dataset[frame]`` of a (T, N, ...) dataset: start (frame,
    0, ...), stride 1, count (1, N, ...); the result has the shape (N, ...)."""
    shape = dataset.shape
    rank = len(shape)
    slab = ET.SubElement(
        parent, "DataItem", {"ItemType": "HyperSlab", "Dimensions": _dims(shape[1:]), "Type": "HyperSlab"}
    )
    selection = ET.SubElement(slab, "DataItem", {"Dimensions": f"3 {rank}", "NumberType": "Int", "Format": "XML"})
    start = [frame] + [0] * (rank - 1)
    stride = [1] * rank
    count = [1] + list(shape[1:])
    selection.text = "  ".join(_dims(row) for row in (start, stride, count))
    _heavy_item(slab, h5_name, path, dataset)
    return slab


def _attribute_type(per_node_shape: tuple) -> str:
    """XDMF AttributeType of a per-node value of the given shape."""
    if per_node_shape == ():
        return "Scalar"
    if per_node_shape == (3,):
        return "Vector"
    if per_node_shape == (6,):
        return "Tensor6"
    if per_node_shape in ((9,), (3, 3)):
        return "Tensor"
    return "Matrix"


def write_xdmf(h5_path, xdmf_path=None) -> Path:
    """Write the XDMF 3 sidecar of a result file (default ``<stem>.xdmf`` next to it); returns its path.

    Two temporal collections whose Time values are ``/time`` (s), one Grid per frame
    (``frames_written`` of them when the run is still being written): ``surface``, the boundary
    quads moving with the structures, and ``volume``, the hexes.
    """
    h5_path = Path(h5_path)
    xdmf_path = Path(xdmf_path) if xdmf_path is not None else h5_path.with_suffix(".xdmf")
    h5_name = Path(os.path.relpath(h5_path.absolute(), xdmf_path.absolute().parent)).as_posix()

    with open_for_reading(h5_path) as f:
        T = frame_count(f)
        time = np.asarray(f["time"][:T], dtype=np.float64)
        root = ET.Element("Xdmf", {"Version": "3.0"})
        domain = ET.SubElement(root, "Domain")
        _surface_series(domain, f, h5_name, time)
        _volume_series(domain, f, h5_name, time)

    ET.indent(root, space=" ")
    xdmf_path.parent.mkdir(parents=True, exist_ok=True)
    with open(xdmf_path, "wb") as out:
        out.write(b'<?xml version="1.0" encoding="utf-8"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n')
        out.write(ET.tostring(root, encoding="utf-8"))
        out.write(b"\n")
    return xdmf_path


def _series(domain, name: str) -> ET.Element:
    return ET.SubElement(domain, "Grid", {"Name": name, "GridType": "Collection", "CollectionType": "Temporal"})


def _grid(series, name: str, t: int, time: float) -> ET.Element:
    grid = ET.SubElement(series, "Grid", {"Name": f"{name}_{t:06d}", "GridType": "Uniform"})
    ET.SubElement(grid, "Time", {"Value": repr(time)})
    return grid


def _topology(grid, kind: str, h5_name: str, path: str, cells: h5py.Dataset) -> None:
    corners = str(cells.shape[1])
    attrs = {"TopologyType": kind, "NumberOfElements": str(cells.shape[0]), "NodesPerElement": corners}
    _heavy_item(ET.SubElement(grid, "Topology", attrs), h5_name, path, cells)


def _attribute(grid, name: str, kind: str, center: str = "Node") -> ET.Element:
    return ET.SubElement(grid, "Attribute", {"Name": name, "AttributeType": kind, "Center": center})


def _surface_series(domain, f: h5py.File, h5_name: str, time: np.ndarray) -> None:
    """The boundary quads (``/surface_quads``, indices into the surface nodes) at every frame's
    ``/surface_positions``, with ``/surface_trans_fraction`` and the structure of each quad:
    always written by a run, so ParaView shows the motion whatever output.fields holds."""
    T = len(time)
    quads, positions = f["surface_quads"], f["surface_positions"]
    trans = f["surface_trans_fraction"] if "surface_trans_fraction" in f else None
    if quads.ndim != 2 or quads.shape[1] != 4 or positions.shape[0] < T:
        raise ValueError(f"/surface_quads must be (B, 4) and /surface_positions (T >= {T}, S, 3)")
    series = _series(domain, "surface")
    for t in range(T):
        grid = _grid(series, "surface", t, float(time[t]))
        _topology(grid, "Quadrilateral", h5_name, "/surface_quads", quads)
        _frame_item(
            ET.SubElement(grid, "Geometry", {"GeometryType": "XYZ"}), h5_name, "/surface_positions", positions, t
        )
        if trans is not None:
            _frame_item(_attribute(grid, "trans_fraction", "Scalar"), h5_name, "/surface_trans_fraction", trans, t)
        if "structure_of_quad" in f:
            attribute = _attribute(grid, "structure", "Scalar", "Cell")
            _heavy_item(attribute, h5_name, "/structure_of_quad", f["structure_of_quad"])


def _volume_series(domain, f: h5py.File, h5_name: str, time: np.ndarray) -> None:
    """The hexes at every frame: geometry from ``/fields/positions`` where the run recorded
    positions, else the rest positions; every other ``/fields`` dataset as a node attribute."""
    T = len(time)
    hexes, rest = f["hexes"], f["rest_positions"]
    N = rest.shape[0]
    if hexes.ndim != 2 or hexes.shape[1] != 8:
        raise ValueError(f"/hexes must be (E, 8), got {hexes.shape}")
    if hexes.shape[0] == 0:
        return  # a reduced model's result: its surface is the whole geometry
    fields = f["fields"] if "fields" in f else {}
    positions = fields["positions"] if "positions" in fields else None
    if positions is not None and (positions.ndim != 3 or positions.shape[1:] != (N, 3) or positions.shape[0] < T):
        raise ValueError(f"/fields/positions must be (T, {N}, 3) with T >= {T}, got {positions.shape}")
    node_fields = []
    for name in sorted(fields):
        ds = fields[name]
        if name == "positions" or not isinstance(ds, h5py.Dataset):
            continue
        if ds.ndim < 2 or ds.shape[1] != N or ds.shape[0] < T:
            raise ValueError(f"/fields/{name} must be (T, {N}, ...) with T >= {T}, got {ds.shape}")
        node_fields.append((name, ds))
    series = _series(domain, "volume")
    for t in range(T):
        grid = _grid(series, "volume", t, float(time[t]))
        _topology(grid, "Hexahedron", h5_name, "/hexes", hexes)
        geometry = ET.SubElement(grid, "Geometry", {"GeometryType": "XYZ"})
        if positions is not None:
            _frame_item(geometry, h5_name, "/fields/positions", positions, t)
        else:
            _heavy_item(geometry, h5_name, "/rest_positions", rest)
        if "structure_of_node" in f:
            _heavy_item(_attribute(grid, "structure", "Scalar"), h5_name, "/structure_of_node", f["structure_of_node"])
        for name, ds in node_fields:
            _frame_item(_attribute(grid, name, _attribute_type(ds.shape[2:])), h5_name, f"/fields/{name}", ds, t)
