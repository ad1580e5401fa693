"""Mechanics of the LCE finite elements: derivatives, exact solutions, locking, robustness.

Every expected value here comes from an analytic solution, a finite difference, beam theory or
independent FE codes (the peers of benchmarks/README.md), never from a number this code printed.
"""

import math

import numpy as np
import pytest
import warp as wp
from mechanics_helpers import body_force_load, post_model, solve, tip_displacement, top_face_load, with_rest_positions

from lcewarp.geometry import StructureCells, build_hex_mesh, post_structure
from lcewarp.kernels.mechanics import linalg, multigrid
from lcewarp.material import Material
from lcewarp.mechanics import EquilibriumError, EquilibriumSolver, SolverOptions
from lcewarp.model import Model
from lcewarp.state import State

VARIANTS = {
    "model": Material(),  # Gent + ln^2 J, locking-free mean dilatation
    "full-integration": Material(locking_free=False),
    "neo-hookean-quadratic": Material(Im=math.inf, volumetric="quadratic"),
    "strong-coupling": Material(beta=3.0),
}


def _random_state(model, rng, amplitude=0.3):
    state = State(model)
    state.positions.assign(model.mesh.rest_positions + amplitude * rng.standard_normal((model.node_count, 3)))
    state.set_trans_fraction(rng.uniform(0.0, 1.0, model.node_count))
    return state


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_forces_and_stiffness_match_finite_differences(device, rng, variant):
    model = post_model(device, 6.0, 9.0, 3.0, theta=55.0, phi=90.0, material=VARIANTS[variant], fixed=np.zeros((36, 3)))
    solver = EquilibriumSolver(model)
    state = _random_state(model, rng)
    x0 = state.positions.numpy()
    energy, valid = solver.energy_gradient(state.positions, state.trans_fraction, solver.gradient)
    assert valid and np.isfinite(energy)
    grad = solver.gradient.numpy()

    h = 1e-6
    probe = wp.zeros_like(state.positions)

    def energy_at(x):
        probe.assign(x)
        return solver.energy_gradient(probe, state.trans_fraction)[0]

    fd = np.zeros_like(grad)
    for i in range(model.node_count):
        for k in range(3):
            xp, xm = x0.copy(), x0.copy()
            xp[i, k] += h
            xm[i, k] -= h
            fd[i, k] = (energy_at(xp) - energy_at(xm)) / (2 * h)
    assert np.abs(fd - grad).max() <= 1e-6 * np.abs(grad).max()

    solver.assemble_hessian(state.positions, state.trans_fraction)
    g_plus, g_minus = wp.zeros_like(probe), wp.zeros_like(probe)
    products = []
    for _ in range(3):
        v = rng.standard_normal(x0.shape)
        hv = wp.zeros_like(probe)
        solver.hessian_product(wp.array(v, dtype=wp.vec3d, device=device), hv)
        probe.assign(x0 + h * v)
        solver.energy_gradient(probe, state.trans_fraction, g_plus)
        probe.assign(x0 - h * v)
        solver.energy_gradient(probe, state.trans_fraction, g_minus)
        fd_hv = (g_plus.numpy() - g_minus.numpy()) / (2 * h)
        assert np.abs(fd_hv - hv.numpy()).max() <= 1e-6 * np.abs(hv.numpy()).max()
        products.append((v, hv.numpy()))
    (v1, hv1), (v2, hv2) = products[:2]
    assert np.vdot(v1, hv2) == pytest.approx(np.vdot(v2, hv1), rel=1e-10)


def test_energy_is_objective(device, rng):
    """A rigid rotation of any deformed state leaves the energy unchanged."""
    model = post_model(device, 6.0, 9.0, 3.0, theta=30.0, phi=20.0, fixed=np.zeros((36, 3)))
    solver = EquilibriumSolver(model)
    state = _random_state(model, rng)
    e0 = solver.energy_gradient(state.positions, state.trans_fraction)[0]
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    rotation = q * np.sign(np.linalg.det(q))
    state.positions.assign(state.positions.numpy() @ rotation.T + np.array([5.0, -2.0, 1.0]))
    assert solver.energy_gradient(state.positions, state.trans_fraction)[0] == pytest.approx(e0, rel=1e-12)


def test_dark_post_is_stress_free_and_does_not_move(device):
    model = post_model(device, 6.0, 30.0, 3.0, theta=55.0, phi=90.0)
    state, solver, report = solve(model, trans_fraction=1.0)
    energy, _ = solver.energy_gradient(model.rest_positions, state.trans_fraction, solver.gradient)
    assert abs(energy) < 1e-20
    assert np.abs(solver.gradient.numpy()).max() < 1e-12
    assert report.converged and report.newton_iterations == 0
    assert np.array_equal(state.positions.numpy(), model.mesh.rest_positions)


@pytest.mark.parametrize("locking_free", [True, False])
def test_patch_test_reproduces_uniform_deformation_on_distorted_elements(device, rng, locking_free):
    """Boundary nodes follow x = F0 X; the interior must land on the same homogeneous field.

    The reference mesh is distorted (interior nodes moved) and the material is activated
    uniformly with an oblique director: any uniform F is then an exact equilibrium inside.
    """
    cells = np.ones((3, 3, 3), dtype=bool)
    structure = StructureCells(cells, np.zeros(3), 3.0, np.array([0.0, 0.6, 0.8]), clamp="none")
    mesh = build_hex_mesh([structure])
    X = mesh.rest_positions.copy()
    boundary = np.any(np.isclose(X, 0.0) | np.isclose(X, 9.0), axis=1)
    X[~boundary] += rng.uniform(-0.6, 0.6, size=(int((~boundary).sum()), 3))
    mesh = with_rest_positions(mesh, X)
    F0 = np.array([[1.05, 0.02, 0.0], [0.0, 0.97, 0.03], [0.01, 0.0, 1.02]])
    exact = X @ F0.T
    start = exact.copy()
    start[~boundary] += rng.uniform(-0.3, 0.3, size=(int((~boundary).sum()), 3))
    fixed = np.repeat(boundary[:, None], 3, axis=1)
    model = Model(mesh, Material(locking_free=locking_free), device=device, fixed=fixed)
    state, _, report = solve(model, trans_fraction=0.5, positions=start, options=SolverOptions(rtol=1e-10))
    assert report.converged
    assert np.abs(state.positions.numpy() - exact).max() < 1e-8


def _free_cube_strain(device, director, cis, material):
    """Green strain of a free cube (3-2-1 supports, no rigid motion) under uniform cis fraction."""
    cells = np.ones((2, 2, 2), dtype=bool)
    mesh = build_hex_mesh([StructureCells(cells, np.zeros(3), 3.0, np.asarray(director, float), clamp="none")])
    X = mesh.rest_positions
    fixed = np.zeros((mesh.node_count, 3))
    corner = lambda p: int(np.argmin(np.linalg.norm(X - np.asarray(p), axis=1)))  # noqa: E731
    fixed[corner([0, 0, 0])] = 1
    fixed[corner([6, 0, 0]), 1:] = 1
    fixed[corner([0, 6, 0]), 2] = 1
    model = Model(mesh, material, device=device, fixed=fixed)
    state, _, report = solve(model, trans_fraction=1.0 - cis, options=SolverOptions(rtol=1e-8))
    assert report.converged
    x = state.positions.numpy()
    A = np.hstack([X, np.ones((len(X), 1))])
    coef, residual, *_ = np.linalg.lstsq(A, x, rcond=None)
    F = coef[:3].T
    assert np.abs(A @ coef - x).max() < 1e-9  # the deformation is homogeneous
    return 0.5 * (F.T @ F - np.eye(3)), np.linalg.det(F)


@pytest.mark.parametrize("theta,phi", [(0.0, 0.0), (55.0, 90.0), (90.0, 0.0)])
def test_free_activated_cube_contracts_along_director(device, theta, phi):
    material = Material()
    cis = 0.05
    d = np.array(
        [
            np.sin(np.radians(theta)) * np.cos(np.radians(phi)),
            np.sin(np.radians(theta)) * np.sin(np.radians(phi)),
            np.cos(np.radians(theta)),
        ]
    )
    E, J = _free_cube_strain(device, d, cis, material)
    Q = 1.5 * np.outer(d, d) - 0.5 * np.eye(3)
    expected = -(material.alpha * material.beta * cis / (2 * material.mu)) * Q
    assert np.abs(E - expected).max() < 0.02 * np.abs(expected).max()
    along = d @ E @ d
    perpendicular = np.linalg.svd(np.eye(3) - np.outer(d, d))[0][:, :2]
    across = [p @ E @ p for p in perpendicular.T]
    assert along < 0  # loss of order contracts along the director
    assert all(a > 0 for a in across) and np.allclose(across, -along / 2, rtol=0.02)
    assert abs(J - 1) < 1e-3 * abs(along)  # nearly volume preserving


def _cantilever_tip(device, voxel, load=0.05, material=None):
    model = post_model(device, 30.0, 150.0, voxel)
    model = Model(
        model.mesh, material or Material(), device=device, external_force=top_face_load(model.mesh, [load, 0, 0])
    )
    state, _, report = solve(model)
    assert report.converged
    return tip_displacement(model, state)[0]


def test_cantilever_converges_without_locking(device):
    """Tip load on the 30x30x150 um post: refinement 6, 3, 1.5 um converges monotonically, the
    3 um value is within 2% of the Richardson extrapolation, which is within 5% of Timoshenko's beam.

    The fully clamped base has edge singularities (stress ~ r^(lambda - 1), lambda ~ 0.6-0.7), so
    the tip displacement converges at an order between 1 and 2, not the smooth-problem 2. A locking
    element fails the 5% (plain full integration is checked to be >5% too stiff at 3 um).
    """
    load = 0.05  # uN, small: linear regime
    tips = [_cantilever_tip(device, v, load) for v in (6.0, 3.0, 1.5)]
    order = math.log2((tips[1] - tips[0]) / (tips[2] - tips[1]))
    extrapolated = tips[2] + (tips[2] - tips[1]) / (2**order - 1)
    m = Material()
    E, nu, a, L = m.youngs_modulus, m.poisson_ratio, 30.0, 150.0
    shear_factor = 10 * (1 + nu) / (12 + 11 * nu)  # square section (Cowper)
    timoshenko = load * L**3 / (3 * E * a**4 / 12) + load * L / (shear_factor * m.mu * a * a)
    assert tips[0] < tips[1] < tips[2]
    assert 1.0 < order < 2.5
    assert abs(tips[1] - extrapolated) < 0.02 * extrapolated
    assert abs(extrapolated - timoshenko) < 0.05 * timoshenko
    locked = _cantilever_tip(device, 3.0, load, Material(locking_free=False))
    assert locked < 0.95 * extrapolated


def test_post_bends_toward_its_activated_face(device):
    model = post_model(device, 12.0, 60.0, 3.0)
    x = model.mesh.rest_positions[:, 0]
    trans = np.where(x > 6.0 - 3.0 - 1e-9, 0.5, 1.0)  # cis layer one voxel deep on the +x face
    state, _, report = solve(model, trans_fraction=trans)
    tip = tip_displacement(model, state)
    assert report.converged
    assert tip[0] > 0.5 and abs(tip[1]) < 1e-6 * abs(tip[0])
    assert tip[2] < 0  # the activated side shortens


def test_oblique_director_shears_the_post(device):
    """Uniform activation with d tilted into yz (theta 55) gives a uniform shear strain
    E_yz = -(c n_c / 2 mu) (3/2) sin(theta) cos(theta): the post tilts towards -y."""
    model = post_model(device, 12.0, 60.0, 3.0, theta=55.0, phi=90.0)
    cis = 0.1
    # The problem is mirror-symmetric in x; the solver's iterates are only up to its tolerance
    # (the multigrid's coarse cells need not share the mirror), so solve tightly to test it.
    state, _, report = solve(model, trans_fraction=1 - cis, options=SolverOptions(rtol=1e-9))
    tip = tip_displacement(model, state)
    m = Material()
    shear = -(m.alpha * cis / (2 * m.mu)) * 1.5 * math.sin(math.radians(55)) * math.cos(math.radians(55))
    tilt_free = 2 * shear * 60.0  # top displacement of a freely shearing block of height 60 um
    assert report.converged
    assert abs(tip[0]) < 1e-6 * abs(tip[1])
    assert tip[1] < 0 and 0.5 * abs(tilt_free) < abs(tip[1]) < 1.05 * abs(tilt_free)


def test_strong_activation_converges_without_inversion(device):
    """beta = 3, n_c = 1 in a two-voxel layer: ~26% contraction, large bending."""
    model = post_model(device, 12.0, 60.0, 3.0, material=Material(beta=3.0))
    x = model.mesh.rest_positions[:, 0]
    trans = np.where(x > 6.0 - 6.0 + 1e-9, 0.0, 1.0)
    state, solver, report = solve(model, trans_fraction=trans)
    assert report.converged and report.relative_residual <= 1e-6
    assert solver.min_jacobian(state.positions) > 0.0
    assert np.all(np.isfinite(state.positions.numpy()))
    tip = tip_displacement(model, state)
    assert tip[0] > 10.0
    energies = np.array(report.energies)
    assert np.all(np.diff(energies) <= 1e-12 * np.abs(energies).max())


def test_failed_solve_raises_and_keeps_the_state(device):
    model = post_model(device, 12.0, 60.0, 3.0, material=Material(beta=3.0))
    state = State(model, trans_fraction=0.0)
    before = state.positions.numpy().copy()
    solver = EquilibriumSolver(model, SolverOptions(max_newton=1))
    with pytest.raises(EquilibriumError, match="no convergence in 1 Newton"):
        solver.solve(state)
    assert np.array_equal(state.positions.numpy(), before)


PEER_N4_TIP = 4.9124  # um, every peer (benchmarks/README.md, "Peers")
PEER_N10_TIP = 15.2246


def _peer_model(device, n, locking_free):
    voxel = 3.0
    b = 3.4e7 * 10 / n * 1e-12  # N/m^3 -> uN/um^3
    material = Material(Im=math.inf, volumetric="quadratic", alpha_ratio=0.0, locking_free=locking_free)
    model = post_model(device, n * voxel, 5 * n * voxel, voxel, material=material)
    return Model(model.mesh, material, device=device, external_force=body_force_load(model.mesh, voxel, [b, 0, 0]))


def test_watchdog_keeps_full_newton_steps_through_a_rotation_dominated_first_step(device):
    """The peers' post from rest: the first full Newton step raises the energy (the linearized
    bending stretches the near-incompressible material); the watchdog keeps it because the next
    full step ends far lower, and Newton converges in about the peers' 5 iterations instead of
    the 11 a monotone line search needs. Same answer; the committed iterates still descend."""
    tips, newton = {}, {}
    for tries in (2, 0):
        model = _peer_model(device, 4, locking_free=False)
        state, _, report = solve(model, options=SolverOptions(watchdog_tries=tries))
        assert report.converged
        energies = np.array(report.energies)
        assert np.all(np.diff(energies) <= 1e-12 * np.abs(energies).max())
        tips[tries], newton[tries] = tip_displacement(model, state)[0], report.newton_iterations
        if tries:
            assert report.watchdog_kept >= 1 and report.step_lengths[0] == 1.0
    assert abs(tips[2] - PEER_N4_TIP) < 5e-4 and abs(tips[0] - PEER_N4_TIP) < 5e-4
    assert newton[2] <= 7 and newton[2] < newton[0]


@pytest.mark.parametrize("n,expected", [(4, PEER_N4_TIP), (10, PEER_N10_TIP)])
def test_plain_integration_matches_peer_fe_codes(device, n, expected):
    model = _peer_model(device, n, locking_free=False)
    state, _, report = solve(model)
    assert report.converged
    assert tip_displacement(model, state)[0] == pytest.approx(expected, rel=1e-3)


def test_locking_free_default_is_well_above_the_locked_peers(device):
    model = _peer_model(device, 10, locking_free=True)
    state, _, _ = solve(model)
    assert tip_displacement(model, state)[0] > 1.05 * PEER_N10_TIP


@pytest.mark.slow
def test_locking_free_peer_problem_converges_under_refinement(device):
    """The peers' 30x30x150 um post under its n = 10 body force, refined to n = 10, 20, 40 voxels
    across (3, 1.5, 0.75 um): the n = 10 tip is within 2% of the extrapolated value (GPU-sized:
    320k hexes at n = 40)."""
    tips = []
    for n in (10, 20, 40):
        voxel = 30.0 / n
        material = Material(Im=math.inf, volumetric="quadratic", alpha_ratio=0.0)
        post = post_model(device, 30.0, 150.0, voxel, material=material)
        model = Model(
            post.mesh, material, device=device, external_force=body_force_load(post.mesh, voxel, [3.4e7 * 1e-12, 0, 0])
        )
        state, _, _ = solve(model)
        tips.append(tip_displacement(model, state)[0])
    order = math.log2((tips[1] - tips[0]) / (tips[2] - tips[1]))
    extrapolated = tips[2] + (tips[2] - tips[1]) / (2**order - 1)
    assert abs(tips[0] - extrapolated) < 0.02 * extrapolated


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs CUDA")
def test_cpu_and_cuda_agree():
    results = []
    for device in ("cpu", "cuda:0"):
        model = post_model(device, 12.0, 60.0, 3.0, theta=55.0, phi=90.0)
        x = model.mesh.rest_positions[:, 0]
        state, _, _ = solve(model, trans_fraction=np.where(x > 3.0, 0.3, 1.0), options=SolverOptions(rtol=1e-9))
        results.append(state.positions.numpy())
    assert np.abs(results[0] - results[1]).max() < 1e-6


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs CUDA")
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_lane_kernels_equal_the_thread_per_row_kernels(precision):
    """On CUDA small meshes take a block row per warp (kernels/mechanics/linalg.py ROW_LANES, up to
    lcewarp.device.LANES_MAX_ROWS rows): every "_lanes"
    kernel gives its thread-per-row twin's rows to round-off, on every multigrid level of a bent,
    activated post (rows with constraints, coarse Galerkin rows and their products, the coarsest
    dense solve)."""
    from lcewarp.multigrid import MultigridPreconditioner

    device = "cuda:0"
    model = post_model(device, 12.0, 48.0, 3.0, theta=0.6)
    x = model.mesh.rest_positions[:, 0]
    state, solver, _ = solve(
        model,
        trans_fraction=np.where(x > x.max() - 3.5, 0.4, 1.0),
        options=SolverOptions(stiffness_precision=precision),
    )
    solver.assemble_hessian(state.positions, state.trans_fraction)
    mg = MultigridPreconditioner(solver, max_coarse_nodes=20)
    assert len(mg.levels) >= 3
    rng = np.random.default_rng(5)

    def vec(n):
        return wp.array(rng.standard_normal((n, 3)), dtype=wp.vec3d, device=device)

    def both(kernel, lanes, rows, inputs, outputs, rtol=1e-12):
        """Run both kernels from the same outputs' starting values; compare what they leave there."""
        results = []
        for k in (kernel, lanes):
            outs = [wp.clone(o) for o in outputs]
            wp.launch(
                k,
                dim=(rows, linalg.ROW_LANES) if k is lanes else rows,
                inputs=inputs + [0],
                outputs=outs,
                device=device,
                block_dim=linalg.ROW_LANES if k is lanes else 256,
            )
            results.append([o.numpy() for o in outs])
        for a, b in zip(*results):
            assert np.abs(a - b).max() <= rtol * max(np.abs(a).max(), 1e-300), kernel.key

    for k in range(len(mg.levels) - 1):
        lv = mg.levels[k]
        n = lv.model.node_count
        op = mg._operator(k)
        e = vec(n)
        both(linalg.bsr_mv_free, linalg.bsr_mv_free_lanes, n, op[:3] + [e, op[3], op[4]], [vec(n)])
        both(multigrid.residual_free, multigrid.residual_free_lanes, n, op + [vec(n), e], [vec(n)])
        both(
            multigrid.chebyshev_step,
            multigrid.chebyshev_step_lanes,
            n,
            op + [vec(n), mg._inverse(k), wp.float64(0.3), wp.float64(0.7), e],
            [vec(n), vec(n)],
        )
        coarse = mg.levels[k + 1]
        cn = coarse.model.node_count
        both(multigrid.restrict, multigrid.restrict_lanes, cn, [*lv.restriction, vec(n), coarse.model.fixed], [vec(cn)])
    for k in range(2, len(mg.levels)):  # the coarse operators from the blocks of the level above
        fine, lv = mg.levels[k - 1], mg.levels[k]
        n = lv.model.node_count
        both(
            multigrid.galerkin_rows,
            multigrid.galerkin_rows_lanes,
            n,
            [
                *fine.restriction,
                fine.model.row_length,
                fine.model.columns,
                fine.values,
                fine.model.fixed,
                fine.parents,
                fine.weights,
                lv.model.fixed,
                lv.row_length,
                lv.columns,
            ],
            [wp.zeros_like(lv.values)],
            rtol=1e-12 if precision == "float64" else 2e-5,
        )  # float32 blocks summed in another order
        both(
            multigrid.mirror_lower_blocks,
            multigrid.mirror_lower_blocks_lanes,
            n,
            [lv.row_length, lv.columns, lv.transpose],
            [wp.clone(lv.values)],
        )
    last = mg.levels[-1].model
    both(
        multigrid.dense_block_solve,
        multigrid.dense_block_solve_lanes,
        last.node_count,
        [vec(last.node_count), mg.dense_inverse, mg.dense_start, mg.dense_count, last.structure_of_node],
        [vec(last.node_count)],
    )


def test_both_stiffness_kernel_layouts_give_the_same_blocks(device):
    """The solver assembles with 36 threads per element on CUDA and one per element on the CPU:
    both must give the same blocks, on an activated, bent post (float64 and float32 storage)."""
    from lcewarp.kernels.mechanics import hex8, stiffness_cpu

    model = post_model(device, 12.0, 48.0, 3.0, theta=0.6)
    x = model.mesh.rest_positions[:, 0]
    state, solver, _ = solve(model, trans_fraction=np.where(x > x.max() - 3.5, 0.4, 1.0))
    solver.assemble_hessian(state.positions, state.trans_fraction)
    m = model
    results = []
    every = wp.array(np.arange(m.element_count, dtype=np.int32), device=device)
    for kernel, dim, first in (
        (hex8.element_stiffness, m.element_count * 36, []),
        (stiffness_cpu.element_stiffness_per_element, m.element_count, [every]),
    ):
        for dtype in (wp.mat33d, wp.mat33f):
            values = wp.zeros(solver.values.shape[0], dtype=dtype, device=device)
            wp.launch(
                kernel,
                dim=dim,
                inputs=first + [m.director, m.element_blocks, solver.material_params, solver.gauss_terms],
                outputs=[values],
                device=device,
            )
            results.append(values.numpy().astype(np.float64))
    scale = np.abs(results[0]).max()
    assert scale > 0
    assert np.abs(results[0] - results[2]).max() < 1e-12 * scale
    assert np.abs(results[1] - results[3]).max() < 1e-6 * scale
    assert np.abs(results[0] - solver.values.numpy()).max() < 1e-12 * scale


def test_multigrid_prolongation_is_trilinear_interpolation_on_every_level():
    """P must interpolate coarse nodal values trilinearly: a linear field on the coarse nodes comes
    out exact on the fine nodes, and every fine node interpolates only from corners of one coarse
    cell that contains it, with weights in {0, 1/8, 1/4, 1/2, 1} summing to 1. Checked on two
    structures of different voxel sizes (a bent, odd-sized L shape and a post), every level."""
    from lcewarp.multigrid import coarsen, transpose_prolongation

    cells = np.zeros((5, 3, 7), dtype=bool)
    cells[:, :, :2] = True
    cells[:2, :, :] = True
    mesh = build_hex_mesh(
        [
            StructureCells(cells, np.array([1.0, -2.0, 0.0]), 3.0, np.array([0.0, 0.0, 1.0]), clamp="base"),
            post_structure("square", 8.0, 24.0, 2.0, center=(40.0, 0.0)),
        ]
    )
    fixed = np.repeat(mesh.clamped[:, None], 3, axis=1)
    levels = 0
    while np.diff(mesh.node_offsets).max() > 20:
        cmesh, cfixed, parents, weights, children = coarsen(mesh, fixed)
        X, Xc = mesh.rest_positions, cmesh.rest_positions
        np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-15)
        assert set(np.unique(weights)) <= {0.0, 0.125, 0.25, 0.5, 1.0}
        linear = lambda x: 0.3 * x[:, 0] - 1.7 * x[:, 1] + 0.9 * x[:, 2] + 2.0  # noqa: E731
        np.testing.assert_allclose((weights * linear(Xc)[parents]).sum(axis=1), linear(X), atol=1e-12)
        # The parents are the corners of one coarse cell, which holds the fine node.
        lo, hi = Xc[parents].min(axis=1), Xc[parents].max(axis=1)
        assert np.all((X >= lo - 1e-9) & (X <= hi + 1e-9))
        # Every fine element lies in the coarse cell that lists it, at the octant it is listed at.
        Xh, Xch = X[mesh.hexes], Xc[cmesh.hexes]
        cell, octant = np.nonzero(children >= 0)
        fine = children[cell, octant]
        assert np.array_equal(np.sort(fine), np.arange(mesh.element_count))
        np.testing.assert_allclose(Xh[fine, 0], 0.5 * (Xch[cell, 0] + Xch[cell, octant]), atol=1e-9)
        # P^T by rows is the transpose of the dense P, fine nodes ascending within each row.
        P = np.zeros((mesh.node_count, cmesh.node_count))
        np.add.at(P, (np.repeat(np.arange(mesh.node_count), 8), parents.ravel()), weights.ravel())
        offsets, fine_nodes, fine_weights = transpose_prolongation(parents, weights, cmesh.node_count)
        PT = np.zeros_like(P.T)
        rows = np.repeat(np.arange(cmesh.node_count), np.diff(offsets))
        PT[rows, fine_nodes] = fine_weights
        assert np.array_equal(PT, P.T) and np.all(fine_weights != 0.0)
        assert all(np.all(np.diff(fine_nodes[a:b]) > 0) for a, b in zip(offsets[:-1], offsets[1:]))
        mesh, fixed = cmesh, cfixed
        levels += 1
    assert levels >= 2


def test_multigrid_preconditioner_solves_the_same_systems_in_fewer_iterations(device, rng):
    """The V-cycle is symmetric positive definite on the free space, and PCG with it reaches the
    same solution as block Jacobi in far fewer iterations."""
    model = post_model(device, 12.0, 48.0, 3.0)
    state = State(model)
    b = rng.standard_normal((model.node_count, 3)) * (1 - model.fixed_mask)
    solutions, iterations = [], []
    for pc in ("jacobi", "multigrid"):
        solver = EquilibriumSolver(model, SolverOptions(preconditioner=pc))
        solver.assemble_hessian(state.positions, state.trans_fraction)
        solver.rhs.assign(b)
        its, negative = solver.solve_linear(solver.rhs, 1e-10)
        assert not negative
        solutions.append(solver.direction.numpy().copy())
        iterations.append(its)
    assert np.abs(solutions[0] - solutions[1]).max() < 1e-6 * np.abs(solutions[0]).max()
    assert iterations[1] < 0.25 * iterations[0]
    mg = solver.multigrid
    assert len(mg.level_sizes) >= 2
    u, v = (
        wp.array(rng.standard_normal((model.node_count, 3)) * (1 - model.fixed_mask), dtype=wp.vec3d, device=device)
        for _ in range(2)
    )
    Mu, Mv = wp.zeros_like(u), wp.zeros_like(v)
    mg.apply(u, Mu)
    mg.apply(v, Mv)
    assert np.vdot(v.numpy(), Mu.numpy()) == pytest.approx(np.vdot(u.numpy(), Mv.numpy()), rel=1e-9)
    assert np.vdot(u.numpy(), Mu.numpy()) > 0


def test_multigrid_vcycle_is_symmetric_positive_definite_with_several_levels(device, rng):
    """With three or more levels the coarse levels smooth too: the V-cycle must still be a symmetric
    positive definite operator (PCG's premise), on an activated, bent post's stiffness."""
    from lcewarp.multigrid import MultigridPreconditioner

    model = post_model(device, 12.0, 96.0, 3.0)
    x = model.mesh.rest_positions[:, 0]
    state, _, _ = solve(model, trans_fraction=np.where(x > x.max() - 3.5, 0.4, 1.0))
    solver = EquilibriumSolver(model, SolverOptions(preconditioner="jacobi"))
    solver.assemble_hessian(state.positions, state.trans_fraction)
    mg = MultigridPreconditioner(solver, max_coarse_nodes=20)
    assert len(mg.level_sizes) >= 4
    free = 1 - model.fixed_mask
    u, v = (
        wp.array(rng.standard_normal((model.node_count, 3)) * free, dtype=wp.vec3d, device=device) for _ in range(2)
    )
    Mu, Mv = wp.zeros_like(u), wp.zeros_like(v)
    mg.apply(u, Mu)
    mg.apply(v, Mv)
    assert np.vdot(v.numpy(), Mu.numpy()) == pytest.approx(np.vdot(u.numpy(), Mv.numpy()), rel=1e-9)
    # Definiteness where it is hardest: on the smooth modes the coarse levels handle, e = A^-1-ish.
    solver.rhs.assign(rng.standard_normal((model.node_count, 3)) * free)
    its, negative = solver.solve_linear(solver.rhs, 1e-10)
    solver._multigrid = mg
    its_mg, negative_mg = solver._run_pcg(1e-10)
    assert not negative and not negative_mg
    assert its_mg < 0.25 * its


def _dense_bsr(row_length, columns, values, n):
    from lcewarp.topology import stored_blocks

    A = np.zeros((3 * n, 3 * n))
    stored, rows = stored_blocks(row_length)
    for b, i in zip(stored, rows):
        A[3 * i : 3 * i + 3, 3 * columns[b] : 3 * columns[b] + 3] = values[b]
    return A


@pytest.mark.parametrize("galerkin", ["blocks", "elements"])
@pytest.mark.parametrize("constraints", ["clamped base", "scattered components"])
def test_multigrid_refresh_gives_the_galerkin_products_of_the_current_stiffness(device, galerkin, constraints):
    """After the stiffness changes, refresh() must give the coarse operator P^T A P of the new
    stiffness (checked against a dense product, with P the masked trilinear prolongation), so the
    V-cycle follows the Newton iterates; the coarse mesh's pattern must hold the whole product.
    Both routes: from the stored fine blocks, and from the fine elements' Gauss point terms a coarse
    cell at a time. "scattered components" adds single constrained components on fine nodes whose
    coarse parents stay free (as an anchor's edge does), the case where the element route must cut
    per component. The V-cycle's transfers (restriction gathered per coarse node, prolongation)
    must be P^T and P with the same masks."""
    from lcewarp.multigrid import MultigridPreconditioner

    fixed = None
    if constraints == "scattered components":
        mesh = build_hex_mesh([post_structure("square", 12.0, 96.0, 3.0)])
        fixed = np.repeat(mesh.clamped[:, None], 3, axis=1)
        odd = np.nonzero(np.isclose(np.mod(mesh.rest_positions[:, 2], 6.0), 3.0))[0]  # fine layers between coarse ones
        fixed[odd[::7], 0] = True
        fixed[odd[3::11], 2] = True
    model = post_model(device, 12.0, 96.0, 3.0, fixed=fixed)
    x = model.mesh.rest_positions[:, 0]
    solver = EquilibriumSolver(model, SolverOptions(preconditioner="jacobi"))
    state = State(model)
    solver.assemble_hessian(state.positions, state.trans_fraction)
    mg = MultigridPreconditioner(solver, max_coarse_nodes=20, galerkin=galerkin)
    coarse = mg.levels[1]
    before = coarse.values.numpy().copy()
    bent, _, _ = solve(model, trans_fraction=np.where(x > x.max() - 3.5, 0.4, 1.0))
    solver.assemble_hessian(bent.positions, bent.trans_fraction)
    mg.refresh()
    N, Nc = model.node_count, coarse.model.node_count
    A = _dense_bsr(model.row_length.numpy(), model.columns.numpy(), solver.values.numpy(), N)
    parents, weights = mg.levels[0].parents.numpy(), mg.levels[0].weights.numpy()
    free_f, free_c = (~model.fixed_mask).reshape(-1), (~coarse.model.fixed_mask).reshape(-1)
    P = np.zeros((3 * N, 3 * Nc))
    for i in range(N):
        for k in range(8):
            for a in range(3):
                P[3 * i + a, 3 * parents[i, k] + a] += weights[i, k]
    P *= free_f[:, None] * free_c[None, :]
    expected = P.T @ A @ P
    got = _dense_bsr(coarse.row_length.numpy(), coarse.columns.numpy(), coarse.values.numpy(), Nc)
    scale = np.abs(expected).max()
    assert np.abs(got - expected).max() < 1e-12 * scale
    assert np.abs(before - coarse.values.numpy()).max() > 1e-3 * scale  # the stiffness did change
    # The block route forms each coarse operator's upper triangle and mirrors it: exactly symmetric.
    for k in range(1 if galerkin == "blocks" else 2, len(mg.levels)):
        lv = mg.levels[k]
        n = lv.model.node_count
        dense = _dense_bsr(lv.row_length.numpy(), lv.columns.numpy(), lv.values.numpy(), n)
        assert np.abs(dense).max() > 0
        np.testing.assert_array_equal(dense, dense.T)
    # The V-cycle's transfers are P^T (a gather per coarse node) and P, constrained components masked.
    rng = np.random.default_rng(3)
    r = rng.standard_normal((N, 3)) * free_f.reshape(N, 3)
    restricted = wp.zeros(Nc, dtype=wp.vec3d, device=device)
    wp.launch(
        multigrid.restrict,
        dim=Nc,
        inputs=[*mg.levels[0].restriction, wp.array(r, dtype=wp.vec3d, device=device), coarse.model.fixed, 0],
        outputs=[restricted],
        device=device,
    )
    np.testing.assert_allclose(restricted.numpy().reshape(-1), P.T @ r.reshape(-1), rtol=1e-12, atol=1e-12)
    ec = rng.standard_normal((Nc, 3)) * free_c.reshape(Nc, 3)
    prolonged = wp.zeros(N, dtype=wp.vec3d, device=device)
    wp.launch(
        multigrid.prolong_add,
        dim=N,
        inputs=[
            wp.array(ec, dtype=wp.vec3d, device=device),
            mg.levels[0].parents,
            mg.levels[0].weights,
            model.fixed,
            prolonged,
            0,
        ],
        outputs=[prolonged],
        device=device,
    )
    np.testing.assert_allclose(prolonged.numpy().reshape(-1), P @ ec.reshape(-1), rtol=1e-12, atol=1e-12)
    # The block-Jacobi inverse follows too.
    i = int(np.nonzero(free_c.reshape(-1, 3).all(axis=1))[0][0])
    block = coarse.values.numpy()[coarse.diag.numpy()[i]]
    np.testing.assert_allclose(coarse.inverse.numpy()[i], np.linalg.inv(block), rtol=1e-9, atol=1e-12 / scale)


def test_multigrid_newton_solves_of_an_activated_post_stay_definite_and_cut_iterations(device):
    """Newton on a strongly activated post: the refreshed V-cycle never loses definiteness (no
    fallback to block Jacobi) and needs far fewer PCG iterations than block Jacobi."""
    material = Material(beta=2.0)
    iterations, results = {}, {}
    for pc in ("jacobi", "multigrid"):
        model = post_model(device, 12.0, 96.0, 3.0, material=material)
        x = model.mesh.rest_positions[:, 0]
        solver = EquilibriumSolver(model, SolverOptions(preconditioner=pc, rtol=1e-8))
        state = State(model, trans_fraction=np.where(x > x.max() - 3.5, 0.3, 1.0))
        report = solver.solve(state)
        assert report.converged
        assert solver.preconditioner_fallbacks == 0
        iterations[pc] = report.cg_iterations
        results[pc] = state.positions.numpy()
    assert iterations["multigrid"] < 0.5 * iterations["jacobi"]
    assert np.abs(results["jacobi"] - results["multigrid"]).max() < 1e-5


def test_multigrid_newton_solve_matches_jacobi(device):
    material = Material(beta=2.0)
    results = []
    for pc in ("jacobi", "multigrid"):
        model = post_model(device, 12.0, 60.0, 3.0, material=material)
        x = model.mesh.rest_positions[:, 0]
        state, _, report = solve(
            model, trans_fraction=np.where(x > 3.0, 0.2, 1.0), options=SolverOptions(preconditioner=pc, rtol=1e-9)
        )
        assert report.converged
        results.append(state.positions.numpy())
    assert np.abs(results[0] - results[1]).max() < 1e-6


@pytest.mark.parametrize("preconditioner", ["multigrid", "jacobi"])
def test_float32_stiffness_reaches_the_float64_equilibrium(device, preconditioner):
    """float32 storage of the stiffness only rounds the Newton direction: the converged shape is
    the float64 one to the solve tolerance, and Newton still converges in about as many steps."""
    material = Material(beta=2.0)
    shapes, newton = {}, {}
    for precision in ("float64", "float32"):
        model = post_model(device, 12.0, 60.0, 3.0, material=material)
        x = model.mesh.rest_positions[:, 0]
        options = SolverOptions(preconditioner=preconditioner, stiffness_precision=precision, rtol=1e-9)
        state, solver, report = solve(model, trans_fraction=np.where(x > 3.0, 0.2, 1.0), options=options)
        assert report.converged and solver.preconditioner_fallbacks == 0
        assert solver.values.dtype == (wp.mat33f if precision == "float32" else wp.mat33d)
        if preconditioner == "multigrid":
            assert solver.multigrid.levels[1].values.dtype == solver.values.dtype
        shapes[precision], newton[precision] = state.positions.numpy(), report.newton_iterations
    displacement = np.abs(shapes["float64"] - model.mesh.rest_positions).max()
    assert displacement > 1.0  # a real deformation (um)
    assert np.abs(shapes["float32"] - shapes["float64"]).max() < 1e-6
    assert newton["float32"] <= newton["float64"] + 2


def test_solver_options_reject_unknown_methods():
    with pytest.raises(ValueError, match="stiffness_precision"):
        SolverOptions(stiffness_precision="float16")
    with pytest.raises(ValueError, match="preconditioner"):
        SolverOptions(preconditioner="amg")


def test_cpu_row_kernels_split_between_threads_give_the_same_solve(monkeypatch):
    """On the CPU the matrix products, smoothing steps and transfers run one launch per core from
    threads once the rows are many: the Newton-PCG solve is the same, bit for bit, as on one thread."""
    import lcewarp.device as device

    results = []
    for cores in (1, 3):
        monkeypatch.setattr(device, "cpu_cores", lambda c=cores: c)
        monkeypatch.setattr(device, "MIN_ROWS_PER_THREAD", 256)
        model = post_model("cpu", 12.0, 96.0, 3.0)
        x = model.mesh.rest_positions[:, 0]
        state, solver, report = solve(
            model, trans_fraction=np.where(x > x.max() - 3.5, 0.4, 1.0), options=SolverOptions(rtol=1e-8)
        )
        assert solver.multigrid is not None
        results.append((state.positions.numpy().copy(), report.newton_iterations, report.cg_iterations))
    assert model.node_count >= 3 * 256
    np.testing.assert_array_equal(results[0][0], results[1][0])
    assert results[0][1:] == results[1][1:]


def test_cpu_energy_gradient_by_element_groups_from_threads(monkeypatch, rng):
    """Large meshes on the CPU take the energy gradient by the element groups that share no node,
    each split between threads: the same energy and gradient bits on 1 and 3 threads, and the
    one-launch gradient to round-off (the sums only come in another order)."""
    import lcewarp.device as device
    import lcewarp.mechanics as mechanics

    model = post_model("cpu", 12.0, 96.0, 3.0, theta=0.6)
    X = model.mesh.rest_positions
    state = State(model, trans_fraction=rng.uniform(0.3, 1.0, model.node_count))
    state.positions.assign(X + 0.3 * rng.standard_normal(X.shape) * ~model.mesh.clamped[:, None])
    results = {}
    for name, threshold, cores in (("one launch", 10**9, 1), ("groups, 1 thread", 0, 1), ("groups, 3 threads", 0, 3)):
        monkeypatch.setattr(mechanics, "THREADED_GRADIENT_ELEMENTS", threshold)
        monkeypatch.setattr(mechanics, "GRADIENT_CHUNK", 16)
        monkeypatch.setattr(device, "cpu_cores", lambda c=cores: c)
        solver = EquilibriumSolver(model, SolverOptions())
        energy, valid = solver.energy_gradient(state.positions, state.trans_fraction, solver.gradient)
        assert valid
        results[name] = (energy, solver.gradient.numpy().copy())
    assert min(len(g) for g in model.element_groups) >= 3 * 16 and len(model.element_groups) == 8  # 3 chunks each
    one, serial, threaded = results["one launch"], results["groups, 1 thread"], results["groups, 3 threads"]
    assert serial[0] == threaded[0]
    np.testing.assert_array_equal(serial[1], threaded[1])
    scale = np.abs(one[1]).max()
    assert scale > 0 and np.abs(serial[1] - one[1]).max() < 1e-12 * scale
    assert serial[0] == pytest.approx(one[0], rel=1e-13)


@pytest.mark.parametrize("preconditioner, cores", [("multigrid", 1), ("multigrid", 3), ("jacobi", 1)])
def test_cpu_pcg_replayed_from_its_recorded_launches_is_the_direct_pcg(monkeypatch, preconditioner, cores):
    """On the CPU the PCG iteration is recorded once (lcewarp.device.HostGraph) and replayed: the
    Newton-PCG solve, three solves in a row with the cis field changing, is the same bit for bit
    as launching every kernel from Python. A launch the recording missed would run only in the
    iteration that recorded it, and the solves would part."""
    import lcewarp.device as device
    import lcewarp.mechanics as mechanics

    monkeypatch.setattr(device, "cpu_cores", lambda: cores)
    monkeypatch.setattr(device, "MIN_ROWS_PER_THREAD", 256)
    results = []
    for replay in (True, False):
        if not replay:
            monkeypatch.setattr(mechanics.HostGraph, "capture", staticmethod(lambda fn: fn()))
        model = post_model("cpu", 12.0, 60.0, 3.0)
        x = model.mesh.rest_positions[:, 0]
        solver = EquilibriumSolver(model, SolverOptions(rtol=1e-8, preconditioner=preconditioner))
        state, runs = State(model), []
        for cis in (0.3, 0.5, 0.6):
            state.trans_fraction.assign(np.where(x > x.max() - 3.5, 1.0 - cis, 1.0))
            report = solver.solve(state)
            assert report.converged
            runs.append((state.positions.numpy().copy(), report.newton_iterations, report.cg_iterations))
        graphs = [g for g in solver._host_graphs.values() if g is not None]
        assert bool(graphs) == replay
        if replay:  # with several cores the large launches were recorded as one launch per core
            assert max(len(group) for group in graphs[0].groups) == (2 if cores > 1 else 1)
        results.append(runs)
    for (a, *counts_a), (b, *counts_b) in zip(*results):
        np.testing.assert_array_equal(a, b)
        assert counts_a == counts_b


@pytest.mark.parametrize("n", [1, 255, 1000])
def test_block_reductions_match_the_sums(device, rng, n):
    """The CUDA PCG's sums (a tile reduction and one atomic per block) run on the CPU too: the
    tiled and the serial kernels give r.z and r.r, for sizes off the block size."""
    r, z = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    R, Z = (wp.array(a, dtype=wp.vec3d, device=device) for a in (r, z))
    blocks = (n + linalg.DOT_BLOCK - 1) // linalg.DOT_BLOCK
    for kernel, dim, block_dim in (
        (linalg.residual_dots_tiled, blocks * linalg.DOT_BLOCK, linalg.DOT_BLOCK),
        (linalg.residual_dots_serial, n, 256),
    ):
        rz, rr = wp.zeros(1, dtype=wp.float64, device=device), wp.zeros(1, dtype=wp.float64, device=device)
        wp.launch(kernel, dim=dim, inputs=[R, Z], outputs=[rz, rr], block_dim=block_dim, device=device)
        assert rz.numpy()[0] == pytest.approx((r * z).sum(), rel=1e-12, abs=1e-12)
        assert rr.numpy()[0] == pytest.approx((r * r).sum(), rel=1e-12)
    out = wp.zeros(1, dtype=wp.float64, device=device)
    wp.launch(
        linalg.dot_tiled,
        dim=blocks * linalg.DOT_BLOCK,
        inputs=[R, Z],
        outputs=[out],
        block_dim=linalg.DOT_BLOCK,
        device=device,
    )
    assert out.numpy()[0] == pytest.approx((r * z).sum(), rel=1e-12, abs=1e-12)
