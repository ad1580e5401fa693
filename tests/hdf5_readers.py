"""Two checks that an HDF5 file holds no object newer than HDF5 1.14, so that ParaView/VTK and other
readers built on HDF5 1.10-1.14 open it:

* :func:`record_writes` notes the library-version bounds of every file h5py opens for writing
  while it is active (what decides which object versions HDF5 may write);
* :func:`objects_hdf5_1_14_cannot_open` opens every group, dataset and attribute of a file with
  the HDF5 library VTK is built with (an independent reader, HDF5 1.14), through its C API.
"""

from __future__ import annotations

import ctypes
import os

import h5py
import pytest

WRITE_MODES = ("r+",)  # h5py reports every file opened for writing ("w", "a", "x", "r+") as "r+"


def record_writes(monkeypatch) -> list[tuple[str, tuple[int, int]]]:
    """(file name, (low, high) library-version bounds) of every file opened for writing from now
    on (h5py.h5f.LIBVER_* codes); h5py.File is replaced by a subclass that notes them."""
    writes = []

    class NotingFile(h5py.File):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            if self.mode in WRITE_MODES:
                writes.append((self.filename, self.id.get_access_plist().get_libver_bounds()))

    monkeypatch.setattr(h5py, "File", NotingFile)
    return writes


def _vtk_hdf5():
    """VTK's HDF5 library through ctypes (its symbols carry the prefix vtkhdf5_), with its
    version; skips the test where VTK is not installed."""
    vtkmodules = pytest.importorskip("vtkmodules")
    path = os.path.join(os.path.dirname(vtkmodules.__file__), "libvtkhdf5.so")
    if not os.path.exists(path):
        pytest.skip(f"VTK without its HDF5 library ({path})")
    lib = ctypes.CDLL(path)
    hid = ctypes.c_int64
    functions = {
        "H5open": ([], ctypes.c_int),
        "H5get_libversion": ([ctypes.POINTER(ctypes.c_uint)] * 3, ctypes.c_int),
        "H5Eset_auto2": ([hid, ctypes.c_void_p, ctypes.c_void_p], ctypes.c_int),
        "H5Fopen": ([ctypes.c_char_p, ctypes.c_uint, hid], hid),
        "H5Fclose": ([hid], ctypes.c_int),
        "H5Oopen": ([hid, ctypes.c_char_p, hid], hid),
        "H5Oclose": ([hid], ctypes.c_int),
        "H5Dopen2": ([hid, ctypes.c_char_p, hid], hid),
        "H5Dclose": ([hid], ctypes.c_int),
        "H5Aopen_by_name": ([hid, ctypes.c_char_p, ctypes.c_char_p, hid, hid], hid),
        "H5Aclose": ([hid], ctypes.c_int),
    }
    api = {}
    for name, (argtypes, restype) in functions.items():
        function = getattr(lib, "vtkhdf5_" + name)
        function.argtypes, function.restype = argtypes, restype
        api[name] = function
    api["H5open"]()
    api["H5Eset_auto2"](0, None, None)  # H5E_DEFAULT: no error stack printed; failures are returned
    version = [ctypes.c_uint() for _ in range(3)]
    api["H5get_libversion"](*(ctypes.byref(v) for v in version))
    return api, tuple(v.value for v in version)


def objects_hdf5_1_14_cannot_open(path) -> list[str]:
    """The groups, datasets and attributes of ``path`` that VTK's HDF5 (1.14) fails to open,
    as "/name" or "/name@attribute"; ["file"] if the file itself does not open."""
    api, version = _vtk_hdf5()
    assert version[:2] == (1, 14), f"VTK's HDF5 is {version}, not the 1.14 this check is about"
    with h5py.File(path, "r") as f:
        objects = {"/": (False, list(f.attrs))}
        f.visititems(lambda name, obj: objects.setdefault("/" + name, (isinstance(obj, h5py.Dataset), list(obj.attrs))))
    failed = []
    fid = api["H5Fopen"](os.fsencode(path), 0, 0)  # H5F_ACC_RDONLY, H5P_DEFAULT
    if fid < 0:
        return ["file"]
    try:
        for name, (dataset, attributes) in objects.items():
            # A dataset opened as one: its layout, type, space and filter messages decoded.
            open_, close = (api["H5Dopen2"], api["H5Dclose"]) if dataset else (api["H5Oopen"], api["H5Oclose"])
            oid = open_(fid, name.encode(), 0)
            if oid < 0:
                failed.append(name)
                continue
            close(oid)
            for attribute in attributes:
                aid = api["H5Aopen_by_name"](fid, name.encode(), attribute.encode(), 0, 0)
                if aid < 0:
                    failed.append(f"{name}@{attribute}")
                else:
                    api["H5Aclose"](aid)
    finally:
        api["H5Fclose"](fid)
    return failed
