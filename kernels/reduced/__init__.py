"""Kernels of the reduced tiers, launched by lcewarp/reduced/discrete.py (the discrete array model):

- ``discrete``: the lit crescent's force on each disk of each post, shadows between posts, the
  cis fraction of the lit cells and the Runge-Kutta stages of the tips' response (float32).
"""
