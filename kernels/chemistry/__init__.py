"""Kernels of the photochemistry, launched by lcewarp/chemistry.py (Isomerization):

- ``isomerization``: the trans fraction advanced over a step by the exact exponential integrator.
"""
