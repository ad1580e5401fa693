"""Kernels of the quasi-static mechanics (lcewarp/mechanics.py, lcewarp/multigrid.py)."""
