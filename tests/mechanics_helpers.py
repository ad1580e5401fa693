"""Small builders shared by the mechanics tests (meshes, loads, observables in numpy)."""

import dataclasses

import numpy as np

from lcewarp.geometry import build_hex_mesh, post_structure
from lcewarp.mechanics import EquilibriumSolver
from lcewarp.model import Model
from lcewarp.state import State


def post_model(device, size=30.0, height=150.0, voxel=3.0, theta=0.0, phi=0.0, material=None, **model_kw):
    mesh = build_hex_mesh([post_structure("square", size, height, voxel, theta=theta, phi=phi)])
    return Model(mesh, material, device=device, **model_kw)


def top_nodes(mesh):
    z = mesh.rest_positions[:, 2]
    return np.isclose(z, z.max())


def tip_displacement(model, state):
    """Mean displacement of the top-face nodes, um."""
    return state.displacement(model)[top_nodes(model.mesh)].mean(axis=0)


def top_face_load(mesh, total_force):
    """Consistent nodal forces of a uniform traction on the top face with resultant total_force (uN)."""
    q = mesh.boundary_quads
    zt = mesh.rest_positions[:, 2].max()
    top = np.all(np.isclose(mesh.rest_positions[q][:, :, 2], zt), axis=1)
    f = np.zeros((mesh.node_count, 3))
    for k in range(3):
        np.add.at(f[:, k], q[top].ravel(), total_force[k] / (4 * top.sum()))
    return f


def body_force_load(mesh, voxel, b):
    """Consistent nodal forces of a uniform body force b (uN/um^3) on cubic voxels."""
    f = np.zeros((mesh.node_count, 3))
    for k in range(3):
        np.add.at(f[:, k], mesh.hexes.ravel(), b[k] * voxel**3 / 8)
    return f


def solve(model, trans_fraction=1.0, positions=None, options=None):
    state = State(model, positions=positions, trans_fraction=trans_fraction)
    solver = EquilibriumSolver(model, options)
    report = solver.solve(state)
    return state, solver, report


def with_rest_positions(mesh, rest):
    return dataclasses.replace(mesh, rest_positions=np.asarray(rest, dtype=np.float64))
