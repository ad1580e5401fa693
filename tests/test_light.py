"""Light transport and photochemistry against exact solutions, balances and invariances."""

import math

import numpy as np
import pytest
import warp as wp

from lcewarp.effects import Effects
from lcewarp.geometry import StructureCells, build_hex_mesh, post_structure
from lcewarp.kernels import optics
from lcewarp.light import DirectionalLight, LightTransport, faces_along, lamp_pair, ray_space
from lcewarp.material import CIS_HALF_LIVES, Material
from lcewarp.model import Model
from lcewarp.observables import TopFaces
from lcewarp.scene import SimulationSection
from lcewarp.simulation import Simulation
from lcewarp.state import State

L_B = 5.0  # um, the study's Beer length


def post(device, size=30.0, height=30.0, voxel=3.0, centers=((0.0, 0.0),), **kw):
    mesh = build_hex_mesh(
        [post_structure("square", size, height, voxel, center=c, name=f"p{k}", **kw) for k, c in enumerate(centers)]
    )
    return Model(mesh, device=device)


def depth_for(model, direction, state=None, shadowing=True, photobleaching=True, transport="march"):
    state = state or State(model)
    lt = LightTransport(
        model,
        [DirectionalLight(direction, 1.0)],
        shadowing=shadowing,
        photobleaching=photobleaching,
        transport=transport,
    )
    lt.optical_depths(state, [0])
    return lt.optical_depth[0].numpy()


@pytest.mark.parametrize("direction", [(-1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, -1.0), (-1.0, 0.0, 0.0)])
def test_fresh_material_attenuates_as_beer_lambert(device, direction):
    """n_t = 1 everywhere: I/I0 = exp(-s/l_B), s the straight path to the surface towards the light.
    Axial light runs along element edges and the oblique one through edges: both exact."""
    model = post(device, height=60.0)
    X = model.mesh.rest_positions
    w = -np.asarray(direction) / np.linalg.norm(direction)
    # Path length to leave the box [-15, 15]^2 x [0, 60] along w.
    bounds_hi = np.array([15.0, 15.0, 60.0])
    with np.errstate(divide="ignore"):
        s = np.min(np.where(w > 0, (bounds_hi - X) / np.where(w > 0, w, 1), np.inf), axis=1)
    intensity = np.exp(-depth_for(model, direction))
    expected = np.exp(-s / L_B)
    assert np.all(np.isfinite(intensity))
    significant = expected >= 0.01
    assert np.abs(intensity - expected)[significant].max() < 1e-6  # float32 ray geometry


def test_light_cutoff_drops_only_light_below_it(device):
    """Rays stop in the first hex that takes their depth past ln(1/light_cutoff): a node whose
    exact depth s/l_B is below that keeps its light exactly; a deeper one gets a depth between
    the cap and the cap plus one hex (0.6 here), so less than light_cutoff * I0."""
    model = post(device, size=60.0, height=30.0)
    X = model.mesh.rest_positions
    exact = (30.0 - X[:, 0]) / L_B  # light from +x through fresh material: depth 0 ... 12
    cutoff = 1e-3
    cap = math.log(1.0 / cutoff)
    sim = Simulation(
        model,
        [DirectionalLight((-1.0, 0.0, 0.0), 1.0)],
        SimulationSection(light_cutoff=cutoff),
        Effects(mechanics=False),
    )
    sim.light.optical_depths(State(model), [0])
    depth = sim.light.optical_depth[0].numpy()
    shallow, deep = exact <= cap, exact > cap + 0.61
    assert shallow.sum() > 0 and deep.sum() > 0
    assert np.abs(depth - exact)[shallow].max() < 1e-5
    assert np.all(depth[deep] >= cap) and np.all(depth[deep] <= cap + 0.61) and np.all(depth[deep] < exact[deep] - 0.5)


def test_frozen_attenuation_ignores_bleaching(device):
    model = post(device)
    state = State(model, trans_fraction=0.3)
    frozen = depth_for(model, (-1.0, 0.0, 0.0), state, photobleaching=False)
    bleached = depth_for(model, (-1.0, 0.0, 0.0), state)
    X = model.mesh.rest_positions
    assert np.allclose(frozen, (15 - X[:, 0]) / L_B, atol=1e-6)
    assert np.allclose(bleached, 0.3 * (15 - X[:, 0]) / L_B, atol=1e-6)


def _power_balance_error(device, voxel):
    """|incident - absorbed - transmitted| / incident for a 30 um post lit on its +x face."""
    model = post(device, height=6.0, voxel=voxel)
    mesh = model.mesh
    I = np.exp(-depth_for(model, (-1.0, 0.0, 0.0)))  # I0 = 1
    X = mesh.rest_positions
    # Absorbed: integral of lambda I over the volume, I trilinear, 2x2x2 Gauss (exact for it).
    g = np.array([-1, 1]) / math.sqrt(3)
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]) * 2 - 1
    absorbed = 0.0
    Ie = I[mesh.hexes]
    for xi in np.array(np.meshgrid(g, g, g)).reshape(3, -1).T:
        N = np.prod(1 + corners * xi, axis=1) / 8
        absorbed += (Ie @ N).sum() * voxel**3 / 8
    absorbed /= L_B
    q = mesh.boundary_quads
    back = np.all(np.isclose(X[q][:, :, 0], -15.0), axis=1)
    transmitted = I[q[back]].mean(axis=1).sum() * voxel**2
    incident = 30.0 * 6.0
    return abs(incident - absorbed - transmitted) / incident


def test_absorbed_power_balances_incident_power(device):
    e3 = _power_balance_error(device, 3.0)
    e15 = _power_balance_error(device, 1.5)
    assert e3 < 0.03
    assert e15 < 0.5 * e3  # converging (second order in the voxel size)


def test_shadowed_post_gets_no_light_and_its_neighbour_all_of_it(device):
    """Light travelling +x: post B stands 60 um behind A, post C 60 um beside A."""
    model = post(device, height=9.0, centers=((0.0, 0.0), (60.0, 0.0), (0.0, 60.0)))
    mesh = model.mesh
    X, s = mesh.rest_positions, mesh.structure_of_node

    def lit_face(depth, k):
        nodes = (s == k) & np.isclose(X[:, 0], X[s == k, 0].min())
        return np.exp(-depth[nodes]).mean()

    d = depth_for(model, (1.0, 0.0, 0.0))
    a, b, c = (lit_face(d, k) for k in range(3))
    assert a == pytest.approx(1.0) and c == pytest.approx(1.0)
    assert b < 0.01 * a
    # Without the BVH the shadow is gone: the effect matters here.
    d_off = depth_for(model, (1.0, 0.0, 0.0), shadowing=False)
    assert lit_face(d_off, 1) == pytest.approx(1.0)


@pytest.mark.parametrize("constructor", ["sah", "median", "lbvh"])
def test_bvh_constructor_does_not_change_the_light(device, constructor):
    """The BVH only finds where light strikes material again: every builder gives the same depths
    (a string of three posts in each other's shadow, lit at a slant so that every ray meets BVH hits).

    The slant is generic on purpose: with (1, 0.2, -0.1) rays from the 3 um grid cross other posts
    exactly through their corner edges, and Warp's ray-box test (a product with 1/direction, not
    conservative by an ulp) may then skip the leaf on either side of the edge. On CUDA the SAH and
    median trees lost 8 such entries of 1,815 rays (tests/test_crosschecks.py checks them), where
    the LBVH tree and the CPU kept them. A generic ray meets an edge with probability ~1e-7."""
    model = post(device, height=12.0, centers=((0.0, 0.0), (45.0, 0.0), (90.0, 0.0)))
    direction = (1.0, 0.2137, -0.0931)
    state = State(model)
    depths = []
    for builder in (None, constructor):
        lt = LightTransport(model, [DirectionalLight(direction, 1.0)], bvh_constructor=builder)
        lt.optical_depths(state, [0])
        depths.append(lt.optical_depth[0].numpy())
    assert depths[0].max() > 10.0  # the posts behind are deep in shadow
    np.testing.assert_allclose(depths[1], depths[0], rtol=1e-6, atol=1e-6)


def test_non_convex_structure_shadows_itself(device):
    """A U-shaped structure (two pillars joined at the base): light through the front pillar
    reaches the back pillar attenuated by the front pillar's thickness, but only with the BVH."""
    cells = np.zeros((10, 2, 5), dtype=bool)
    cells[:3, :, :] = True  # back pillar, x in [0, 9]
    cells[7:, :, :] = True  # front pillar, x in [21, 30]
    cells[:, :, 0] = True  # base joining them
    mesh = build_hex_mesh([StructureCells(cells, np.zeros(3), 3.0, np.array([0, 0, 1.0]))])
    model = Model(mesh, device=device)
    X = mesh.rest_positions
    probe = np.isclose(X[:, 0], 9.0) & (X[:, 2] >= 6.0)  # lit face of the back pillar, above the base
    with_bvh = np.exp(-depth_for(model, (-1.0, 0.0, 0.0)))[probe]
    without = np.exp(-depth_for(model, (-1.0, 0.0, 0.0), shadowing=False))[probe]
    assert np.allclose(with_bvh, math.exp(-9.0 / L_B), rtol=1e-6)  # BVH hit points are float32
    assert np.allclose(without, 1.0)


def _u_and_posts(device, inner: bool):
    """The U of the test above, a 12 um square post 1.5 um upstream of its open side (+x) and,
    if inner, a 6 um post standing in the U's gap (inside the U's bounds)."""
    cells = np.zeros((10, 2, 5), dtype=bool)
    cells[:3, :, :] = True
    cells[7:, :, :] = True
    cells[:, :, 0] = True
    structures = [
        StructureCells(cells, np.zeros(3), 3.0, np.array([0, 0, 1.0])),
        post_structure("square", 12.0, 15.0, 3.0, center=(37.5, 3.0), name="upstream"),
    ]
    if inner:
        structures.append(post_structure("square", 6.0, 15.0, 3.0, center=(15.0, 3.0), name="inner"))
    return Model(build_hex_mesh(structures), device=device)


def test_structure_bounds_and_isolation(device):
    model = post(device, centers=((0.0, 0.0), (100.0, 0.0), (200.0, 0.0)))
    light = LightTransport(model, [DirectionalLight((-1.0, 0.0, 0.0), 1.0)], self_shadowing=False)
    state = State(model)
    X = state.positions.numpy()
    X[model.mesh.structure_of_node == 1, 0] -= 75.0  # post 1 now reaches into post 0's box (x up to 15 um)
    state.positions.assign(X)
    light._prepare(state)
    for s in range(3):
        mine = X[model.mesh.structure_of_node == s]
        np.testing.assert_allclose(light.structure_lower.numpy()[s], mine.min(axis=0), atol=1e-5)
        np.testing.assert_allclose(light.structure_upper.numpy()[s], mine.max(axis=0), atol=1e-5)
    assert light.structure_isolated.numpy().tolist() == [0, 0, 1]


@pytest.mark.parametrize("inner", [False, True])
def test_skipping_its_own_bounds_changes_only_the_cost_of_a_ray(device, inner):
    """Without self-shadowing a ray passes through its own structure's faces; jumping to where it
    leaves the structure's bounds must give the same depths with fewer BVH casts. The U's back
    pillar is lit through its own front pillar (passed through), the upstream post (12 um) and,
    if there is one, the post inside the U's gap (6 um): then the U is not isolated."""
    model = _u_and_posts(device, inner)
    light = LightTransport(model, [DirectionalLight((-1.0, 0.0, 0.0), 1.0)], self_shadowing=False)
    light._prepare(State(model))
    assert light.structure_isolated.numpy().tolist() == ([0, 1, 0] if inner else [1, 1])
    n = model.node_count
    runs = {}
    for skip in (True, False):
        if not skip:
            light.structure_isolated.zero_()
        depth, steps, casts = (wp.zeros(n, dtype=t, device=device) for t in (wp.float64, wp.int32, wp.int32))
        wp.launch(
            optics.march_optical_depth,
            dim=n,
            inputs=light.march_inputs(0) + [0],
            outputs=[depth, steps, casts] + light.march_outputs(0)[3:],
            device=device,
        )
        runs[skip] = depth.numpy(), casts.numpy()
    X = model.mesh.rest_positions
    probe = (model.mesh.structure_of_node == 0) & np.isclose(X[:, 0], 9.0) & (X[:, 2] >= 6.0) & (X[:, 2] <= 12.0)
    np.testing.assert_allclose(runs[True][0][probe], (18.0 if inner else 12.0) / L_B, rtol=1e-6)
    np.testing.assert_allclose(runs[True][0], runs[False][0], atol=1e-5)
    if not inner:
        assert np.all(runs[True][1][probe] == 2) and np.all(runs[False][1][probe] == 4)
        assert runs[True][1].sum() < runs[False][1].sum()


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = math.radians(degrees)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def test_ray_casting_is_invariant_under_rigid_rotation(device, rng):
    """Optical depths of a (bleached, bent) post do not change when the shape and the light
    direction are rotated together, and a rigidly tilted post matches the upright one."""
    model = post(device, size=12.0, height=30.0)
    X = model.mesh.rest_positions
    state = State(model, trans_fraction=rng.uniform(0.2, 1.0, model.node_count))
    z = X[:, 2]
    bend = np.stack([X[:, 0] + 0.004 * z**2, X[:, 1], X[:, 2] - 0.0001 * z**3 / 3], axis=1)  # smooth bend
    w = np.array([-1.0, 0.3, -0.6])
    R = _rotation([0.2, 1.0, 0.3], 15.0)
    assert (R @ w)[2] < 0
    for shape in (X, bend):
        state.positions.assign(shape)
        d0 = depth_for(model, w, state)
        state.positions.assign(shape @ R.T + np.array([3.0, -4.0, 1.0]))
        d1 = depth_for(model, R @ w, state)
        assert np.all(np.isfinite(d0)) and np.abs(d1 - d0).max() < 1e-5 * max(1.0, d0.max())  # float32 geometry


def test_grazing_and_axial_light_are_finite_and_continuous(device):
    """Light exactly along the side faces or exactly down the axis: no NaN; nodes on a face the
    light runs along take the value of the material side (continuous with the interior)."""
    model = post(device, size=12.0, height=30.0)
    X = model.mesh.rest_positions
    along_face = np.exp(-depth_for(model, (-1.0, 0.0, 0.0)))  # runs along the y = +-6 faces
    assert np.allclose(along_face, np.exp(-(6.0 - X[:, 0]) / L_B), atol=1e-6)
    axial = np.exp(-depth_for(model, (0.0, 0.0, -1.0)))  # runs along every vertical edge
    assert np.allclose(axial, np.exp(-(30.0 - X[:, 2]) / L_B), atol=1e-6)


@pytest.mark.parametrize("transport", ["march", "surface_march", "recursion"])
@pytest.mark.parametrize("self_shadowing", [False, True])
def test_light_inside_a_post_is_continuous_under_a_tiny_deformation(device, rng, transport, self_shadowing):
    """A horizontal lamp pair along the voxel lattice (the array runs' light) sends every ray along
    the faces between hex layers. Moving the nodes by 1e-4 um warps those faces within float32 of
    the rays; the light inside the posts must move by round-off, not jump (a ray that the exit test
    loses there and sends on as if in air skips the rest of its post: 5 % of the interior nodes of
    a 16-post array get up to 0.54 I0 too much light after one lit second; a recursion that takes a
    ray leaving its first hex at once, through such a face, as starting in air puts ~10 % of the
    interior nodes up to 1 I0 off). Boundary nodes of
    faces the light grazes are left out: there the side a ray runs on is decided by the deformation."""
    model = post(device, height=45.0, centers=((0.0, 0.0), (-45.0, 2.0)))
    lights = lamp_pair((1.0, 0.0, 0.0), 1.0)
    rest = model.mesh.rest_positions
    state = State(model)
    depths = []
    for positions in (rest, rest + 1e-4 * rng.standard_normal(rest.shape) * (1 - model.fixed_mask)):
        state.positions.assign(positions)
        lt = LightTransport(model, lights, self_shadowing=self_shadowing, transport=transport)
        lt.optical_depths(state, [0, 1])
        depths.append(np.stack([d.numpy() for d in lt.optical_depth]))
    interior = np.ones(model.node_count, dtype=bool)
    interior[np.unique(model.mesh.boundary_quads)] = False
    light_change = np.abs(np.exp(-depths[1]) - np.exp(-depths[0]))[:, interior]
    assert interior.sum() > 100
    assert light_change.max() < 1e-3


@pytest.mark.parametrize("transport", ["march", "surface_march"])
@pytest.mark.parametrize("half_angle", [1.0, 0.1, 0.02, 0.005])
def test_light_and_its_cost_do_not_depend_on_where_the_posts_stand(device, transport, half_angle):
    """Moving two posts 600 um from the origin changes neither their light nor, but for one cast,
    the BVH casts a ray takes. There float32 rounds the point where a ray leaves a face at a
    grazing angle into a band of up to a voxel (at 0.005 deg) in which the BVH's own test of that
    face still sees the ray inside: the cast from it met the face from behind, and the march once
    took that for an entry, re-entered the hex and left it again at once, a cast per ~1e-3 um
    (100 posts, rays along a row of top faces: 131 casts, 123 of them such; here 4 against 2 at
    1 deg). A back face is now passed, and its round-off band with it: one cast (the one extra
    allowed)."""
    light, casts = {}, {}
    for y in (0.0, 600.0):
        model = post(device, size=12.0, height=12.0, centers=((0.0, y), (-40.0, y + 1.0)))
        lt = LightTransport(model, lamp_pair((1.0, 0.0, 0.0), 1.0, half_angle=half_angle), transport=transport)
        state = State(model)
        casts[y] = []
        for k in range(2):
            lt.invalidate()
            lt.optical_depths(state, [k])
            casts[y].append(lt.bvh_queries.numpy().copy())
        light[y] = np.exp(-np.stack([d.numpy() for d in lt.optical_depth]))
    assert np.abs(light[0.0] - light[600.0]).max() < 1e-5
    for near, far in zip(casts[0.0], casts[600.0]):
        assert (far - near).max() <= 1


def test_lights_reject_bad_input():
    with pytest.raises(ValueError, match="direction"):
        DirectionalLight((0.0, 0.0, 0.0), 10.0)
    with pytest.raises(ValueError, match="below the substrate"):
        DirectionalLight((1.0, 0.0, 0.2), 10.0)
    with pytest.raises(ValueError, match="intensity"):
        DirectionalLight((1.0, 0.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="overlap"):
        DirectionalLight((1.0, 0.0, 0.0), 1.0, on=[(0, 10), (5, 20)])
    pair = lamp_pair((1.0, 0.0, 0.0), 42.0)
    angles = [math.degrees(math.atan2(l.direction[1], l.direction[0])) for l in pair]
    assert angles == pytest.approx([-1.0, 1.0]) and sum(l.intensity for l in pair) == pytest.approx(42.0)


def test_photostationary_state_at_the_lit_surface(device):
    """Long illumination: surface n_t -> 1 / (1 + I0 / I_s), I_s = 1 / (Gamma tau)."""
    model = post(device, size=12.0, height=9.0)
    I0 = 100.0
    sim = Simulation(model, [DirectionalLight((-1.0, 0.0, 0.0), I0)], effects=Effects(mechanics=False))
    state = State(model)
    for _ in range(20):
        sim.step(state, 100.0)
    material = Material()
    I_s = 1.0 / (material.excitation_per_intensity * material.relaxation_time())
    surface = np.isclose(model.mesh.rest_positions[:, 0], 6.0)
    assert np.allclose(state.trans_fraction.numpy()[surface], 1.0 / (1.0 + I0 / I_s), rtol=1e-6)


def test_cis_fraction_relaxes_with_time_constant_tau(device):
    model = post(device, size=6.0, height=9.0)
    sim = Simulation(
        model, [DirectionalLight((-1.0, 0.0, 0.0), 50.0, on=[(0.0, 30.0)])], effects=Effects(mechanics=False)
    )
    state = State(model)
    sim.step(state, 30.0)
    cis0 = 1.0 - state.trans_fraction.numpy()
    for k in range(4):
        sim.step(state, 60.0)  # dark: exact decay, whatever dt
        cis = 1.0 - state.trans_fraction.numpy()
        assert np.allclose(cis, cis0 * math.exp(-60.0 * (k + 1) / 120.0), rtol=1e-10)


def test_steps_are_cut_at_light_switches(device):
    """One 100 s step over a light that is on for [10, 40) gives the exact exposure of 30 s."""
    model = post(device, size=6.0, height=6.0)
    light = DirectionalLight((-1.0, 0.0, 0.0), 80.0, on=[(10.0, 40.0)])
    sim = Simulation(model, [light], effects=Effects(mechanics=False, relaxation=False))
    state = State(model)
    sim.step(state, 100.0)
    surface = np.isclose(model.mesh.rest_positions[:, 0], 3.0)
    assert np.allclose(state.trans_fraction.numpy()[surface], math.exp(-1e-4 * 80.0 * 30.0), rtol=1e-12)


def test_arrhenius_relaxation_time():
    m = Material(tau="arrhenius")
    assert m.relaxation_time(60.0) == pytest.approx(120.0)
    taus = [m.relaxation_time(t) for t, _ in CIS_HALF_LIVES]
    assert all(a > b for a, b in zip(taus, taus[1:]))
    # The fitted law reproduces the measured half-life ratios (relative to 60 C) within 25%.
    for (_, h), tau in zip(CIS_HALF_LIVES, taus):
        assert tau / 120.0 == pytest.approx(h / CIS_HALF_LIVES[0][1], rel=0.25)


def test_post_bends_towards_the_light_and_relaxes_when_dark(device):
    """A z-aligned post lit from +x contracts on its lit side and bends towards the light; in
    the dark it straightens again with the cis lifetime."""
    model = post(device, size=12.0, height=60.0)
    light = DirectionalLight((-1.0, 0.0, 0.0), 115.0, on=[(0.0, 20.0)])
    sim = Simulation(model, [light])
    state = State(model)
    top = TopFaces(model.mesh)
    for _ in range(4):
        sim.step(state, 5.0)
    tip_lit = top.measure(state.positions.numpy())[0][0]
    assert tip_lit[0] > 0.2 and abs(tip_lit[1]) < 1e-4 * tip_lit[0]  # symmetric to solver tolerance
    tips = []
    for _ in range(3):
        sim.step(state, 40.0)
        tips.append(top.measure(state.positions.numpy())[0][0][0])
    # Small strains: the deflection follows the cis fraction, which decays as exp(-t / tau).
    ratios = np.array(tips) / tip_lit[0]
    assert np.allclose(ratios, np.exp(-40.0 * np.arange(1, 4) / 120.0), rtol=0.05)


def _trajectory(model, coupling, dt, duration=16.0):
    # Slightly downward light: with exactly horizontal light the top face is grazing, and its
    # first tilt switches the top nodes from shaded to lit, a kink that hides the time order.
    sim = Simulation(model, [DirectionalLight((-1.0, 0.0, -0.3), 400.0)], SimulationSection(coupling=coupling))
    state = State(model)
    top = TopFaces(model.mesh)
    out = []
    for _ in range(int(round(duration / dt))):
        sim.step(state, dt)
        out.append(top.measure(state.positions.numpy())[0][0])
    return np.array(out)[int(round(4.0 / dt)) - 1 :: int(round(4.0 / dt))]  # samples at 4, 8, 12, 16 s


def test_predictor_corrector_is_second_order_and_split_first_order(device):
    model = post(device, size=9.0, height=30.0)
    reference = _trajectory(model, "predictor-corrector", 0.25)
    err = {
        c: [np.abs(_trajectory(model, c, dt) - reference).max() for dt in (4.0, 2.0)]
        for c in ("split", "predictor-corrector")
    }
    order = {c: math.log2(e[0] / e[1]) for c, e in err.items()}
    assert 0.7 < order["split"] < 1.5
    assert order["predictor-corrector"] > 1.6
    assert err["predictor-corrector"][1] < err["split"][1]


@pytest.mark.parametrize("coupling", ["split", "predictor-corrector"])
def test_extrapolated_start_changes_only_the_cost_of_a_step(device, coupling):
    """Each equilibrium solve may start from the shape extrapolated from the last two: the
    trajectory is the same to the solver tolerance, and a smoothly moving front costs fewer PCG
    iterations; across the light switching off the guess is refused or harmless."""

    runs = {}
    for extrapolate in (True, False):
        model = post(device, size=12.0, height=60.0)
        light = DirectionalLight((-1.0, 0.0, -0.3), 115.0, on=[(0.0, 8.0)])
        sim = Simulation(model, [light], SimulationSection(coupling=coupling, rtol=1e-9))
        if not extrapolate:
            sim.shape_history.extrapolate = lambda t: None
        state, top, tips = State(model), TopFaces(model.mesh), []
        for _ in range(12):
            sim.step(state, 1.0)
            tips.append(top.measure(state.positions.numpy())[0][0])
        runs[extrapolate] = (np.array(tips), sim.log)
    (with_guess, log), (without, log_plain) = runs[True], runs[False]
    assert np.abs(with_guess[7, 0]) > 0.1  # the post did bend (um)
    assert np.abs(with_guess - without).max() < 1e-6
    assert log.extrapolated_starts >= 5 and log_plain.extrapolated_starts == 0
    # predictor-corrector: only its predictor solves extrapolate (the corrector starts from the predictor's shape).
    assert log.cg_iterations < (0.85 if coupling == "split" else 0.93) * log_plain.cg_iterations


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs CUDA")
@pytest.mark.parametrize("transport", ["march", "surface_march", "recursion"])
def test_light_cpu_and_cuda_agree(rng, transport):
    trans = rng.uniform(0.1, 1.0, 11 * 11 * 11)
    out = []
    for device in ("cpu", "cuda:0"):
        model = post(device, height=30.0, centers=((0.0, 0.0),))
        out.append(depth_for(model, (-1.0, 0.2, -0.4), State(model, trans_fraction=trans), transport=transport))
    assert np.abs(out[0] - out[1]).max() < 1e-5


@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs CUDA")
@pytest.mark.parametrize("transport", ["march", "surface_march"])
def test_lights_marched_on_their_own_streams_equal_one_after_another(rng, transport):
    """On CUDA a lamp pair's two lights march concurrently, each on its own stream with its own
    scratch: the depths must be those of marching them in turn, bit for bit (a shared buffer
    would mix the lights' surface stages)."""
    model = post("cuda:0", height=30.0, centers=((0.0, 0.0), (-36.0, 3.0)))
    state = State(model, trans_fraction=rng.uniform(0.1, 1.0, model.node_count))
    depths = {}
    for concurrent in (True, False):
        lt = LightTransport(model, lamp_pair((1.0, 0.0, 0.0), 1.0, half_angle=5.0), transport=transport)
        assert lt.concurrent
        lt.concurrent = concurrent
        lt.optical_depths(state, [0, 1])
        depths[concurrent] = [d.numpy() for d in lt.optical_depth]
    assert not np.array_equal(depths[True][0], depths[True][1])  # the two lights differ
    for a, b in zip(depths[True], depths[False]):
        assert np.array_equal(a, b)


# ---- the study's upstream recursion (the alternative transport; the march is the default) ----------


@pytest.mark.parametrize("direction", [(-1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, -1.0)])
def test_upstream_recursion_is_exact_for_light_along_the_voxel_lattice(device, direction):
    """Lateral, axial and 45-degree light cross each hex from node to node (interpolation weights
    0 or 1), so the recursion is Beer-Lambert exactly, like the march."""
    model = post(device, height=60.0)
    march = np.exp(-depth_for(model, direction))
    recursion = np.exp(-depth_for(model, direction, transport="recursion"))
    assert np.abs(recursion - march).max() < 1e-6


def test_upstream_recursion_solves_its_discrete_system_exactly(device):
    """A wide slab lit at 18.4 deg (rise 1/3 per voxel along x): each node's ray leaves its hex
    through the upstream x face one third of the way up, so far from the lit x face the
    recursion has the closed form T_k = r^k at depth k voxels, r = (e/3) / (1 - 2e/3),
    e = exp(-h sqrt(10/9) / l_B): the solver must reproduce it. The exact transmission per voxel
    of depth is exp(-h sqrt(10) / l_B) = 0.150 against r = 0.274 at h = 3 um: the interpolation
    blur the march avoids."""
    h = 3.0
    model = post(device, size=90.0, height=9.0, voxel=h)
    T = np.exp(-depth_for(model, (1.0, 0.0, -1.0 / 3.0), photobleaching=False, transport="recursion"))
    X = model.mesh.rest_positions
    e = math.exp(-h * math.sqrt(10.0 / 9.0) / L_B)
    r = (e / 3.0) / (1.0 - 2.0 * e / 3.0)
    k = np.round((9.0 - X[:, 2]) / h).astype(int)
    far = X[:, 0] > X[:, 0].min() + 20 * h  # the lit x face's influence decays as (2e/3)^20 ~ 1e-6
    assert np.abs(T[far] - r ** k[far]).max() < 1e-5
    march = np.exp(-depth_for(model, (1.0, 0.0, -1.0 / 3.0), photobleaching=False))
    assert np.abs(march[far] - np.exp(-k[far] * h * math.sqrt(10.0) / L_B)).max() < 1e-5


def test_upstream_recursion_converges_to_the_exact_march_under_refinement():
    """Oblique light on a fresh post: the recursion's error against the exact march shrinks once
    the voxel is below l_B sin(angle to the lit face) (~1.5 um here); at 3 um it is large."""
    direction = (1.0, 0.2731, -0.3127)
    rms = {}
    for voxel in (3.0, 1.5, 0.75):
        model = post("cpu", size=12.0, height=24.0, voxel=voxel)
        march = np.exp(-depth_for(model, direction, photobleaching=False))
        recursion = np.exp(-depth_for(model, direction, photobleaching=False, transport="recursion"))
        rms[voxel] = float(np.sqrt(np.mean((recursion - march) ** 2)))
    assert rms[0.75] < 0.8 * rms[1.5] and rms[1.5] <= rms[3.0]
    assert rms[3.0] > 0.02  # the blur is real at the study's resolution


def test_upstream_recursion_shadows_like_the_march(device):
    model = post(device, height=9.0, centers=((0.0, 0.0), (60.0, 0.0), (0.0, 60.0)))
    X, s = model.mesh.rest_positions, model.mesh.structure_of_node
    d = depth_for(model, (1.0, 0.0, 0.0), transport="recursion")
    lit = [np.exp(-d[(s == k) & np.isclose(X[:, 0], X[s == k, 0].min())]).mean() for k in range(3)]
    assert lit[0] == pytest.approx(1.0) and lit[2] == pytest.approx(1.0)
    assert lit[1] < 0.01 * lit[0]
    assert np.abs(d - depth_for(model, (1.0, 0.0, 0.0))).max() < 1e-5


# ---- The surface march (interior rays take the light arriving at their structure's surface) ----


def _lights_of(model, direction, state, transport, **options):
    light = LightTransport(model, [DirectionalLight(direction, 1.0)], transport=transport, **options)
    light.optical_depths(state, [0])
    return light


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, -1.0)])
def test_surface_march_is_exact_where_rays_leave_through_nodes(device, rng, direction):
    """Light along the voxel lattice on an undeformed mesh leaves every hex through nodes (weights
    0 or 1), so interpolating the light arriving at a surface is exact: the surface march must give
    the march's depths, in posts that shadow each other, through the staircase of a circular post
    (whose concave corners' rays run along the next step: rays leaving next to them go on exactly)
    and in a U that shadows itself, with far fewer BVH casts."""
    structures = [
        post_structure("square", 12.0, 15.0, 3.0, center=(0.0, 0.0), name="a"),
        post_structure("circle", 15.0, 15.0, 1.5, center=(30.0, 0.0), name="b"),
        post_structure("square", 12.0, 15.0, 3.0, center=(60.0, 3.0), name="c"),
    ]
    cells = np.zeros((10, 2, 5), dtype=bool)
    cells[:3], cells[7:], cells[:, :, 0] = True, True, True
    structures.append(StructureCells(cells, np.array([-15.0, 30.0, 0.0]), 3.0, np.array([0, 0, 1.0])))
    model = Model(build_hex_mesh(structures), device=device)
    state = State(model, trans_fraction=rng.uniform(0.3, 1.0, model.node_count))
    march = _lights_of(model, direction, state, "march")
    surface = _lights_of(model, direction, state, "surface_march")
    exact = np.exp(-march.optical_depth[0].numpy())
    if direction[2] == 0.0:
        assert exact.min() < 0.01  # the posts and the U's front pillar shade what is behind them
    assert np.abs(np.exp(-surface.optical_depth[0].numpy()) - exact).max() < 1e-6
    assert surface.bvh_queries.numpy().sum() < 0.5 * march.bvh_queries.numpy().sum()


def test_surface_march_marches_only_the_lit_surface_to_the_light(device):
    """Three square posts in a row lit along it: the first stage marches exactly the nodes of the
    faces towards the light (their rays start in air), and no other ray casts into the BVH."""
    model = post(device, size=12.0, height=15.0, centers=((0.0, 0.0), (30.0, 0.0), (60.0, 0.0)))
    X, s = model.mesh.rest_positions, model.mesh.structure_of_node
    light = _lights_of(model, (-1.0, 0.0, 0.0), State(model), "surface_march")
    ready = light.outside_ready.numpy() == 1
    lit_face = np.isclose(X[:, 0], np.array([6.0, 36.0, 66.0])[s])
    assert np.array_equal(ready, lit_face)
    casts = light.bvh_queries.numpy()
    assert casts[~ready].max() == 0 and casts[ready].min() >= 1
    assert np.exp(-light.optical_depth[0].numpy())[s == 0].min() < 0.01  # post 0 is in post 1's shadow


def test_surface_march_stays_close_to_the_march_on_bent_bleached_posts(device, rng):
    """Three bent, bleached 12 um posts shading each other under oblique light: the interpolated
    light arriving at each surface stays within 0.02 I0 of the exact march on average and 0.3 I0
    at the shadow edges (measured 0.011 / 0.23); light along x, where each bent layer of nodes has
    only moved rigidly, still leaves through nodes and is exact."""
    model = post(device, size=12.0, height=30.0, centers=((0.0, 0.0), (20.0, 4.0), (40.0, -3.0)))
    X = model.mesh.rest_positions
    z = X[:, 2]
    bent = np.stack([X[:, 0] + 0.004 * z**2, X[:, 1] + 0.001 * z**2, X[:, 2] - 0.0001 * z**3 / 3], axis=1)
    state = State(model, trans_fraction=rng.uniform(0.3, 1.0, model.node_count))
    state.positions.assign(bent)
    for direction, mean_tol, max_tol in (((1.0, 0.2, -0.3), 0.02, 0.3), ((1.0, 0.0, 0.0), 1e-9, 1e-9)):
        exact = np.exp(-_lights_of(model, direction, state, "march").optical_depth[0].numpy())
        surface = np.exp(-_lights_of(model, direction, state, "surface_march").optical_depth[0].numpy())
        error = np.abs(surface - exact)
        assert exact.min() < 0.03 and error.mean() < mean_tol and error.max() < max_tol


def test_surface_march_gives_shadowed_circular_posts_their_light_without_bias(device):
    """Circular posts in a square array lit along its diagonal: light passing a front post grazes
    the staircase flanks of the posts behind it. Interpolating only the corners whose own rays
    start in air (the convex corners, which stick out into the light) gave those posts 7-14 % too
    much light at 6 and 3 um; the concave corners' light from outside (their rays from the node
    as if in air, which is what self-shadowing off means) takes the bias out: each post's mean
    intensity within 1 % of the march."""
    mesh = build_hex_mesh(
        [
            post_structure("circle", 30.0, 12.0, 3.0, center=(75.0 * i, 75.0 * j), name=f"p{i}{j}")
            for i in range(3)
            for j in range(3)
        ]
    )
    model = Model(mesh, device=device)
    lights = lamp_pair((1.0, 1.0, 0.0), 1.0)
    state = State(model)
    mean = {}
    for transport in ("march", "surface_march"):
        light = LightTransport(model, lights, self_shadowing=False, transport=transport)
        light.update(state, 0.0)
        intensity = state.intensity.numpy()
        mean[transport] = np.array([intensity[mesh.structure_of_node == k].mean() for k in range(9)])
    shadowed = mean["march"] < 0.5 * mean["march"].max()
    assert shadowed.sum() >= 3
    np.testing.assert_allclose(mean["surface_march"], mean["march"], rtol=0.01)


def test_surface_march_converges_to_the_march_under_refinement():
    """Oblique light through a post onto the one behind it: the light arriving at the back post,
    interpolated on its faces, blurs the front post's shadow edge over one face. The blurred band
    narrows with the voxel, so the mean error against the exact march is first order (measured
    0.0040, 0.0019, 0.0009 I0 at 3, 1.5, 0.75 um), while the largest, at the edge itself, is not."""
    direction = (1.0, 0.2731, -0.3127)
    mean, worst = {}, {}
    for voxel in (3.0, 1.5, 0.75):
        model = post("cpu", size=12.0, height=24.0, voxel=voxel, centers=((0.0, 0.0), (21.0, 6.0)))
        state = State(model)
        exact = np.exp(-_lights_of(model, direction, state, "march", photobleaching=False).optical_depth[0].numpy())
        surface = np.exp(
            -_lights_of(model, direction, state, "surface_march", photobleaching=False).optical_depth[0].numpy()
        )
        mean[voxel] = float(np.abs(surface - exact).mean())
        worst[voxel] = float(np.abs(surface - exact).max())
    assert mean[0.75] < 0.6 * mean[1.5] < 0.6 * 0.6 * mean[3.0]
    assert mean[3.0] > 1e-3 and max(worst.values()) < 0.2  # an approximation here, and a mild one


@wp.kernel(enable_backward=False)
def _exit_of(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    face_neighbors: wp.array2d(dtype=wp.int32),
    e: int,
    origin: wp.vec3,
    ray: optics.RaySpace,
    previous: int,
    out: wp.array(dtype=wp.vec2),
):
    out[0] = optics.element_exit(points, hexes, face_neighbors, e, origin, ray, previous)


def test_march_never_exits_back_into_the_hex_it_came_from(device):
    """A ray on the face two hexes share, pointing back across it, leaves through that face
    (t = 0) unless it just came from the hex behind it: then there is no exit (the march's guard
    against grazing rays passing back and forth at zero length on warped faces)."""
    cells = np.ones((2, 1, 1), dtype=bool)
    model = Model(build_hex_mesh([StructureCells(cells, np.zeros(3), 3.0, np.array([0.0, 0.0, 1.0]))]), device=device)
    light = LightTransport(model, [DirectionalLight((1.0, 0.0, 0.0), 1.0)], shadowing=False)  # its float32 points
    hexes = model.mesh.hexes
    second = int(np.argmax(model.mesh.rest_positions[hexes[:, 0], 0]))  # the hex at x in [3, 6]
    first = 1 - second
    out = wp.zeros(1, dtype=wp.vec2, device=device)
    results = []
    for previous in (-1, first):
        wp.launch(
            _exit_of,
            dim=1,
            inputs=[
                light.points,
                model.hexes,
                model.face_neighbors,
                second,
                wp.vec3(3.0, 1.5, 1.5),
                ray_space((-1.0, 0.0, 0.0)),
                previous,
                out,
            ],
            device=device,
        )
        results.append(out.numpy()[0].copy())
    t, face = results[0]
    assert t == pytest.approx(0.0, abs=1e-6) and model.face_neighbors.numpy()[second, int(face)] == first
    assert results[1][0] == -1.0


def _farthest_exit_reference(corners, origin, direction):
    """float64 Moller-Trumbore over the 12 face triangles of one hex: the farthest crossing of a
    triangle whose outward normal faces along the ray, and its face (independent of the kernel)."""
    best = (-1.0, -1)
    for f, (q0, q1, q2, q3) in enumerate(np.array(optics.FACE_NODES).reshape(6, 4)):
        for a, b, c in ((q0, q1, q2), (q0, q2, q3)):
            A, B, C = corners[a], corners[b], corners[c]
            if np.dot(np.cross(B - A, C - A), direction) <= 0.0:
                continue
            e1, e2 = B - A, C - A
            p = np.cross(direction, e2)
            det = np.dot(e1, p)
            s = origin - A
            u = np.dot(s, p) / det
            q = np.cross(s, e1)
            v = np.dot(direction, q) / det
            if u >= 0 and v >= 0 and u + v <= 1:
                t = np.dot(e2, q) / det
                if t > best[0]:
                    best = (t, f)
    return best


def test_element_exit_matches_moller_trumbore_on_distorted_hexes(device, rng):
    """The ray-space exit (edge functions shared across the hex) gives the same farthest exit
    crossing and face as a float64 Moller-Trumbore test of all 12 triangles, for random
    directions from random points inside randomly distorted (warped, non-planar) hexes."""
    cells = np.ones((1, 1, 1), dtype=bool)
    mesh = build_hex_mesh([StructureCells(cells, np.zeros(3), 3.0, np.array([0.0, 0.0, 1.0]))])
    model = Model(mesh, device=device)
    rest = mesh.rest_positions[mesh.hexes[0]]
    xi = np.array(
        [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float
    )
    out = wp.zeros(1, dtype=wp.vec2, device=device)
    checked = 0
    for trial in range(60):
        corners = (rest + rng.uniform(-0.45, 0.45, rest.shape)).astype(np.float32).astype(np.float64)
        points = np.array(mesh.rest_positions, dtype=np.float64)
        points[mesh.hexes[0]] = corners
        wp_points = wp.array(points.astype(np.float32), dtype=wp.vec3, device=device)
        local = rng.uniform(-0.7, 0.7, 3)
        shape = np.prod(1 + xi * local, axis=1) / 8.0
        origin = (shape @ corners).astype(np.float32).astype(np.float64)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        wp.launch(
            _exit_of,
            dim=1,
            inputs=[wp_points, model.hexes, model.face_neighbors, 0, wp.vec3(*origin), ray_space(direction), -1, out],
            device=device,
        )
        t, face = out.numpy()[0]
        want_t, want_face = _farthest_exit_reference(corners, origin, direction)
        assert want_t > 0.0
        assert t == pytest.approx(want_t, abs=2e-5), trial
        assert int(face) == want_face, trial
        checked += 1
    assert checked == 60


def test_cpu_march_split_between_threads_gives_the_same_depths(monkeypatch):
    """On the CPU the march runs one launch per core from threads: every node is marched once,
    and the depths are those of a single launch, bit for bit."""
    import os

    from lcewarp.device import cpu_chunks
    from lcewarp.light import MIN_RAYS_PER_THREAD

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)), raising=False)
    model = post("cpu", height=150.0, centers=((0.0, 0.0), (45.0, 0.0), (90.0, 0.0), (135.0, 0.0)))
    assert model.node_count >= 3 * 8192
    light = LightTransport(model, [DirectionalLight((1.0, 0.2, -0.3), 1.0)])
    chunks = cpu_chunks(model.node_count, MIN_RAYS_PER_THREAD)
    assert len(chunks) == 3 and chunks[0][0] == 0
    assert (
        all(a + n == b for (a, n), (b, _) in zip(chunks[:-1], chunks[1:]))
        and sum(n for _, n in chunks) == model.node_count
    )
    state = State(model, trans_fraction=np.linspace(0.3, 1.0, model.node_count))
    light.optical_depths(state, [0])
    threaded = light.optical_depth[0].numpy().copy()
    single = wp.zeros(model.node_count, dtype=wp.float64, device="cpu")
    wp.launch(
        optics.march_optical_depth,
        dim=model.node_count,
        inputs=light.march_inputs(0) + [0],
        outputs=[single] + light.march_outputs(0)[1:],
        device="cpu",
    )
    assert threaded.max() > 10.0
    np.testing.assert_array_equal(threaded, single.numpy())


def test_cpu_thread_count_follows_the_environment(monkeypatch):
    """$LCEWARP_CPU_THREADS caps the CPU kernels' threads (a sweep's CPU workers share the cores)."""
    from lcewarp.device import CPU_THREADS_ENV, cpu_chunks

    monkeypatch.setenv(CPU_THREADS_ENV, "3")
    assert len(cpu_chunks(10**6, 1000)) == 3
    monkeypatch.setenv(CPU_THREADS_ENV, "1")
    assert cpu_chunks(10**6, 1000) == [(0, 10**6)]


@pytest.mark.parametrize("direction, self_shadowing", [((1.0, 0.2, -0.3), True), ((1.0, 0.0, 0.0), False)])
def test_surface_march_gpu_order_is_a_permutation_that_changes_nothing(device, direction, self_shadowing):
    """The GPU's first-stage order holds the same boundary nodes in three blocks: those the stage
    marches at rest (on no face along the light), the ties: the nodes of faces along the light
    (the top and side faces under a horizontal lamp along the lattice), then the rest. Each update
    sorts the ties again, those the stage marches at the current shape first: here the posts bend
    on an arc, which tilts their top faces and changes which ties march. At rest and bent the
    order gives index order's depths."""
    model = post(device, size=12.0, height=15.0, centers=((0.0, 0.0), (30.0, 0.0)))
    X = model.mesh.rest_positions
    radius, center_x = 40.0, np.where(X[:, 0] < 15.0, 0.0, 30.0)  # each post bends towards -x (the lamp)
    angle, arm = X[:, 2] / radius, radius + (X[:, 0] - center_x)
    bent = np.stack([center_x - radius + arm * np.cos(angle), X[:, 1], arm * np.sin(angle)], axis=1)
    state = State(model, trans_fraction=np.linspace(0.3, 1.0, model.node_count))
    light = _lights_of(model, direction, state, "surface_march", self_shadowing=self_shadowing)
    boundary = np.unique(model.mesh.boundary_quads).astype(np.int32)
    along = np.isin(boundary, faces_along(model.mesh, light.lights[0].toward_light))
    assert along.any() == (direction[1] == 0.0)
    for shape in (X, bent):
        state.positions.assign(shape)
        light.order_first_stage(gpu_order=False)
        light.invalidate()
        light.optical_depths(state, [0])
        depth, ready = light.optical_depth[0].numpy().copy(), light.outside_ready.numpy().copy()
        light.order_first_stage(gpu_order=True)
        light.invalidate()
        light.optical_depths(state, [0])
        np.testing.assert_array_equal(light.optical_depth[0].numpy(), depth)
        ordered = light.surface_nodes[0].numpy()
        assert sorted(ordered.tolist()) == boundary.tolist()
        tie = np.isin(ordered, boundary[along])
        marched = ready[ordered] != 0
        block = np.where(tie, 1, np.where(marched, 0, 2))
        assert np.all(np.diff(block) >= 0) and marched[block == 0].all()
        if tie.any():
            ties = ordered[tie]
            assert np.all(np.diff(marched[tie].astype(int)) <= 0)  # the marched ties first
            for part in (ties[marched[tie]], ties[~marched[tie]]):
                assert np.all(np.diff(part) > 0)  # each part in index order
            if shape is X:
                marched_at_rest = set(ties[marched[tie]].tolist())
            else:
                assert set(ties[marched[tie]].tolist()) != marched_at_rest


def test_surface_march_without_a_bvh_is_the_march_in_one_stage(device, rng):
    """Without shadowing no ray goes beyond its own surface, so there is nothing to interpolate:
    the surface march runs as the march (one stage, no first-stage nodes) with the same depths."""
    model = post(device, size=12.0, height=15.0, centers=((0.0, 0.0), (30.0, 0.0)))
    state = State(model, trans_fraction=rng.uniform(0.3, 1.0, model.node_count))
    surface = _lights_of(model, (1.0, 0.2, -0.3), state, "surface_march", shadowing=False)
    exact = _lights_of(model, (1.0, 0.2, -0.3), state, "march", shadowing=False)
    assert surface.bvh is None and not surface.surface_stages and surface.surface_nodes == []
    np.testing.assert_array_equal(surface.optical_depth[0].numpy(), exact.optical_depth[0].numpy())
