"""Kernels of the photochemistry (lcewarp/chemistry.py)."""
