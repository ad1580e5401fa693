"""Kernels of the reduced tiers (lcewarp/reduced/discrete.py)."""
