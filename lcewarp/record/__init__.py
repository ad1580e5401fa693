"""Recorders: everything that writes a run to disk (HDF5 results, USD animation, XDMF, plots)."""
