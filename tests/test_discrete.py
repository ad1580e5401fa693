"""Model 3, the discrete array model (lcewarp/reduced/discrete.py, kernels/reduced/discrete.py): the force of
an isolated post against an independent area integral, full shadows, exact mirror symmetry, the
time integrators' orders, the activation kinetics and the output contract."""

import math

import h5py
import numpy as np
import pytest

import lcewarp
from lcewarp.light import DirectionalLight
from lcewarp.reduced import PostArray
from lcewarp.reduced.discrete import DiscreteModel, active_half_width, gauss_tables
from lcewarp.reduced.discrete_engine import cylinder_surface

EXC, TAU = 1e-4, 120.0  # Gamma per mW/cm^2 (1/s), tau (s): the scene defaults


def model(centers, lights, size=30.0, device="cpu", **kw):
    kw.setdefault("tau", TAU)
    return DiscreteModel(PostArray.from_arrays(centers, size=size, height=150.0), lights, device=device, **kw)


def crescent_moment(radius, inner, depth, direction, n=3000):
    """First moment (um^3, (2,) in x, y) of a disk's activated area, on a fine grid of the disk: the
    points inside the responsive core whose distance from the lit surface along the light is < depth."""
    d = np.asarray(direction[:2], dtype=np.float64)
    d /= np.linalg.norm(d)
    side = np.array([-d[1], d[0]])
    h = 2 * radius / n
    g = -radius + (np.arange(n) + 0.5) * h
    total = np.zeros(2)
    for row in np.array_split(np.arange(n), 10):
        x, y = np.meshgrid(g, g[row], indexing="xy")
        xi, eta = x * d[0] + y * d[1], x * side[0] + y * side[1]
        entry = -np.sqrt(np.clip(radius**2 - eta**2, 0, None))
        inside = (x * x + y * y < inner**2) & (xi - entry < depth)
        total += np.array([x[inside].sum(), y[inside].sum()]) * h * h
    return total


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (-0.6, 0.8, -0.2)])
def test_isolated_post_bends_towards_the_light_with_amplitude_F_over_k(direction, device):
    light = DirectionalLight(direction, 80.0)
    centers = [[0.0, 0.0], [400.0, 0.0], [0.0, 500.0]]  # far apart: no shadows
    m = model(centers, [light], disks=8, delta_non=1.5, response_time=2.0, dt_max=1.0, device=device)
    assert m.candidate_count == 0
    m.advance(60.0)  # 30 response times: the tip is at F/k to float32 precision
    horizontal = math.hypot(*light.direction[:2])
    rate = EXC * 80.0 * horizontal
    cis = rate / (rate + 1 / TAU)
    moment = crescent_moment(15.0, 13.5, 5.0, light.direction)
    force = m.p_light[0] * cis * moment * (8 - 1) / (2 * 8)  # (1/N) sum (N - i - 1)/N = (N - 1)/(2N)
    tips = m.tip_xy()
    assert tips == pytest.approx(np.tile(force / m.k_x[0], (3, 1)), rel=2e-4)
    toward_light = -np.asarray(light.direction[:2]) / horizontal
    for tip in tips:
        assert np.dot(tip, toward_light) > 0
        assert abs(tip[0] * toward_light[1] - tip[1] * toward_light[0]) < 1e-6 * np.linalg.norm(tip)  # exactly along it
    assert m.forces() / m.k_x[:, None] == pytest.approx(tips, rel=1e-5)


def test_post_in_full_shadow_receives_no_force(device):
    light = DirectionalLight((1.0, 0.0, 0.0), 115.0)  # travels +x: the post at -22.5 um is in front
    posts = PostArray(
        ["front", "back"],
        np.array([[-22.5, 0.0], [22.5, 0.0]]),
        np.array([30.0, 20.0]),
        np.array([150.0, 150.0]),
        ["circle"] * 2,
        np.array([[0.0, 0.0, 1.0]] * 2),
        np.zeros(2),
    )
    m = DiscreteModel(posts, [light], l_shadow=300.0, delta_non=1.0, response_time=5.0, dt_max=1.0, device=device)
    # The front post's shadow is narrower than it is but, 45-60 um behind it, still wider than the
    # back post's activated range.
    assert 15.0 * (1 - 60.0 / 300.0) > m.eta_active[1]
    for t in (5.0, 20.0, 60.0):
        m.advance(t)
        force, tips = m.forces(), m.tip_xy()
        assert np.all(force[1] == 0.0) and np.all(tips[1] == 0.0)
        assert force[0, 0] < 0 and tips[0, 0] < 0  # the front post bends towards the light
    # Equal posts: the back one is only partly shadowed (the triangle tapers), and pulled less.
    same = model([[-22.5, 0.0], [22.5, 0.0]], [light], response_time=5.0, dt_max=1.0, device=device)
    same.advance(60.0)
    f = same.forces()
    assert f[0, 0] < f[1, 0] < 0


def _mirror_run(sign, device, **kw):
    # The last post sits 200 um behind the first, 6 um aside: the tapered shadow (3 um wide there)
    # splits one half of its disks into two lit pieces.
    centers = np.array(
        [[0.0, 0.0], [-50.0, 12.0], [60.0, -8.0], [-20.0, 70.0], [35.0, 40.0], [95.0, 25.0], [161.4, 118.3]]
    )
    centers[:, 0] *= sign
    lights = [
        DirectionalLight((0.8 * sign, 0.55, -0.15), 115.0, on=((0.0, 12.0), (15.0, 40.0))),
        DirectionalLight((0.3 * sign, -0.9, 0.0), 40.0),
    ]
    posts = PostArray.from_arrays(
        centers,
        size=[30.0, 30.0, 24.0, 30.0, 36.0, 30.0, 30.0],
        height=[150.0, 150.0, 120.0, 150.0, 150.0, 90.0, 150.0],
    )
    m = DiscreteModel(posts, lights, l_shadow=250.0, response_time=3.0, dt_max=1.0, device=device, **kw)
    m.advance(30.0)
    return m.tip.numpy(), m


@pytest.mark.parametrize("options", [{}, {"integrator": "adaptive", "rtol": 1e-5, "atol": 1e-5}, {"kinetics": True}])
def test_mirrored_layout_and_light_give_exactly_mirrored_motion(options, device):
    tips, m = _mirror_run(1.0, device, **options)
    mirrored, _ = _mirror_run(-1.0, device, **options)
    assert m.candidate_count > 4  # shadows are cast
    if device == "cpu":
        assert np.array_equal(mirrored[:, 0], -tips[:, 0]) and np.array_equal(mirrored[:, 1], tips[:, 1])
    else:
        # GPUs fuse multiply-adds at the compiler's choice: mirrored to float32 rounding there.
        assert np.allclose(
            mirrored, tips * np.array([-1.0, 1.0], dtype=np.float32), rtol=0, atol=1e-5 * np.abs(tips).max()
        )
    # Not trivially so: the shadows push posts sideways, differently in x and y.
    free = model(
        [[0.0, 0.0]], m.lights, size=30.0, l_shadow=250.0, response_time=3.0, dt_max=1.0, device=device, **options
    )
    free.advance(30.0)
    assert np.abs(tips[0] - free.tip.numpy()[0]).max() > 0.1


def test_rk4_converges_at_fourth_order_on_a_smooth_coupled_case():
    # The back post is partly in the front post's shadow; both shadow edges stay inside its
    # activated width, so the forces are smooth in the positions.
    lights = [DirectionalLight((1.0, 0.0, -0.05), 115.0)]
    run = lambda dt: (lambda m: (m.advance(8.0), m.tip_xy())[1])(  # noqa: E731
        model([[0.0, 0.0], [60.0, 8.0]], lights, response_time=4.0, dt_max=dt)
    )
    reference = run(4.0 / 64)
    assert abs(reference[1, 1]) > 1.0  # the shadow drives the back post sideways
    errors = [np.abs(run(dt) - reference).max() for dt in (2.0, 1.0, 0.5)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert 3.7 < orders[-1] < 4.4 and 3.7 < orders[0] < 4.6


def test_adaptive_pair_meets_its_tolerance_on_the_exact_relaxation():
    lights = [DirectionalLight((0.0, -1.0, 0.0), 115.0)]
    probe = model([[0.0, 0.0]], lights, response_time=4.0, dt_max=0.1)
    probe.advance(0.1)
    target = probe.forces()[0] / probe.k_x[0]
    errors, steps = [], []
    for tol in (1e-3, 1e-5):
        m = model([[0.0, 0.0]], lights, response_time=4.0, dt_max=8.0, integrator="adaptive", rtol=tol, atol=tol)
        m.advance(8.0)
        exact = target * (1 - math.exp(-2.0))
        errors.append(np.abs(m.tip_xy()[0] - exact).max())
        steps.append(m.steps)
        assert errors[-1] < 20 * (tol + tol * np.abs(exact).max())
    assert errors[1] < errors[0] / 10 and steps[1] > steps[0]


def test_kinetics_follow_the_exact_first_order_law_through_a_schedule():
    light = DirectionalLight((1.0, 0.0, 0.0), 60.0, on=((0.0, 20.0),))
    m = model([[0.0, 0.0]], [light], kinetics=True, response_time=1.0, dt_max=1.0)
    k_on = EXC * 60.0 + 1 / TAU
    times = [5.0, 20.0, 25.0, 50.0]
    forces = []
    for t in times:
        m.advance(t)
        forces.append(m.forces()[0, 0])
    n = [EXC * 60.0 / k_on * (1 - math.exp(-k_on * min(t, 20.0))) * math.exp(-max(t - 20.0, 0.0) / TAU) for t in times]
    assert np.array(forces) / forces[1] == pytest.approx(np.array(n) / n[1], rel=2e-5)
    # The kinetics' Gauss cells and the photostationary pieces integrate the same crescent.
    ps = model([[0.0, 0.0]], [DirectionalLight((1.0, 0.0, 0.0), 60.0)], response_time=1.0, dt_max=1.0)
    ps.advance(1.0)
    assert forces[1] / n[1] == pytest.approx(ps.forces()[0, 0] / (EXC * 60.0 / k_on), rel=2e-3)


def test_activated_width_and_tables():
    # The chord [-sqrt(R^2 - eta^2), + l_B] reaches the responsive core exactly at the half-width.
    R, inner, depth = 15.0, 13.5, 5.0
    eta = active_half_width(R, inner, depth)
    assert -math.sqrt(R**2 - eta**2) + depth == pytest.approx(-math.sqrt(inner**2 - eta**2), abs=1e-9)
    assert active_half_width(R, R, depth) == R and active_half_width(R, 10.0, 4.0) == 0.0
    px, pw, cx, cw, edge = gauss_tables(16)
    assert np.array_equal(cx, -cx[::-1]) and np.array_equal(edge, -edge[::-1]) and edge[8] == 0.0
    assert 2 * pw.sum() == pytest.approx(2.0, abs=1e-6) and cw.sum() == pytest.approx(2.0, abs=1e-6)


def _scene(**reduced):
    return {
        "simulation": {"name": "discrete", "duration": 20.0, "dt": 1.0, "model": "discrete", "device": "cpu"},
        "structures": [
            {"type": "post", "shape": "circle", "size": 30.0, "height": 150.0, "center": [x, 0.0]}
            for x in (-45.0, 0.0, 45.0)
        ],
        "lights": [{"direction": [1.0, 0.1, -0.1], "intensity": 115.0, "lamp_pair": True}],
        "reduced": reduced,
        "output": {
            "frame_every": 2.0,
            "usd": True,
            "xdmf": True,
            "plots": True,
            "fields": ["trans_fraction", "intensity"],
        },
    }


def test_scene_run_keeps_the_output_contract(tmp_path):
    r = lcewarp.run(_scene(segments=8), out_dir=tmp_path)
    assert r.tip.shape == (11, 3, 3) and np.all(r.twist == 0) and r.complete
    assert r.effects["shadowing"]["ran"] and len(r.effects) >= 4
    with h5py.File(r.files["h5"], "r") as f:
        assert f["hexes"].shape == (0, 8) and f.attrs["model"] == "discrete"
        assert np.array_equal(f["tip"][...], r.tip)
        quads, owner, pos = f["surface_quads"][...], f["structure_of_quad"][...], f["surface_positions"][-1]
        trans = f["surface_trans_fraction"][-1]
    assert quads.shape == (3 * (8 + 2 * 3), 4) and np.array_equal(np.bincount(owner), [14] * 3)
    # Outward quads, closed surfaces: each deformed cylinder encloses its octagon times its height.
    area = 2 * math.sqrt(2) * 15.0**2
    for k in range(3):
        p = pos[quads[owner == k]].astype(np.float64)
        volume = sum(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, j], p[:, j + 1])).sum() for j in (1, 2)) / 6
        assert volume == pytest.approx(area * (150.0 + r.tip[-1, k, 2]), rel=1e-4)
    assert trans.min() < 0.9 and trans.max() == 1.0
    assert r.files["usd"].exists() and not any(tmp_path.glob("*.xdmf"))
    # The lamp pair acts as one lamp: twice half the intensity activates like the full one.
    single = lcewarp.run(
        {**_scene(), "lights": [{"direction": [1.0, 0.1, -0.1], "intensity": 115.0}]}, write_files=False
    )
    assert r.tip[-1, 0] == pytest.approx(single.tip[-1, 0], rel=0.05)


def test_reduced_parameters_are_validated():
    from lcewarp.scene import SceneError, load_scene

    with pytest.raises(SceneError, match="cells"):
        load_scene(_scene(cells=7))
    with pytest.raises(SceneError, match="delta_non"):
        lcewarp.run(_scene(delta_non=15.0), write_files=False)
    with pytest.raises(SceneError, match="p_light"):
        load_scene(_scene(p_light=0.0))


def test_cylinder_surface_caps_are_quads_around_the_axis():
    s = cylinder_surface(np.array([[3.0, -2.0]]), np.array([5.0]), np.array([40.0]), 12)
    assert s.quads.shape == (12 + 2 * 5, 4) and s.rest.shape == (24, 3)
    top = s.quads[12:17]
    assert np.all(s.rest[top][..., 2] == 40.0)
    # Caps tile the 12-gon: their areas (shoelace) sum to its area.
    xy = s.rest[top][..., :2]
    areas = 0.5 * np.abs(
        np.einsum("qi,qi->q", xy[..., 0], np.roll(xy[..., 1], -1, 1))
        - np.einsum("qi,qi->q", xy[..., 1], np.roll(xy[..., 0], -1, 1))
    )
    assert areas.sum() == pytest.approx(0.5 * 12 * 25.0 * math.sin(2 * math.pi / 12), rel=1e-12)
