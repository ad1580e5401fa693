"""Model 2, the analytic bimorph (lcewarp/reduced/analytic.py): limits, the magic-angle sign change,
the section balance (S8-S10) against its own stress resultants and the closed form, and the scene mode."""

import math

import h5py
import numpy as np
import pytest

import lcewarp
from lcewarp.reduced.analytic import (
    MAGIC_ANGLE,
    bending_mode,
    bilayer_balance,
    closed_form_ratio,
    free_contraction,
    layer_strains,
    photostationary_cis,
    shear_mode,
    tip_displacement,
)

H, A = 150.0, 30.0  # um


def test_layer_strain_is_a_volume_keeping_contraction_along_the_director():
    theta = np.linspace(0.0, 180.0, 37)
    eps_a = 0.04
    yy, zz, yz = layer_strains(theta, eps_a)
    t = np.radians(theta)
    d = np.stack([np.sin(t), np.cos(t)], 1)  # (y, z)
    # Full tensor of the free strain in the yz plane (eps_xx = eps_a / 2): E = -eps_a d d + eps_a/2 (I - d d).
    tensor = np.stack([np.stack([yy, -yz], -1), np.stack([-yz, zz], -1)], -2)
    expected = -eps_a * d[:, :, None] * d[:, None, :] + eps_a / 2 * (np.eye(2) - d[:, :, None] * d[:, None, :])
    assert np.allclose(tensor, expected, atol=1e-15)
    assert np.allclose(yy + zz + eps_a / 2, 0.0, atol=1e-15)  # traceless: volume kept
    assert np.allclose(np.einsum("ki,kij,kj->k", d, tensor, d), -eps_a, atol=1e-15)


@pytest.mark.parametrize("theta", [0.0, 30.0, 52.0, 75.0])
def test_no_layer_or_no_strain_gives_no_motion(theta):
    for f in (shear_mode, bending_mode, lambda *a: bilayer_balance(*a).y2, lambda *a: bilayer_balance(*a).y1):
        assert f(H, A, 0.0, theta, 0.05) == 0.0
        assert f(H, A, 5.0, theta, 0.0) == 0.0
    for branch in ("seeking", "avoiding"):
        assert tip_displacement(H, A, 0.0, theta, 0.05, branch) == 0.0
        assert tip_displacement(H, A, 5.0, theta, 0.0, branch) == 0.0
    # ... and they vanish continuously: linearly in eps_a and in a thin layer.
    for small in (1e-4, 1e-5):
        y = bending_mode(H, A, 5.0, theta, small)
        assert abs(y) <= 10 * small * H**2 / A
        y = bending_mode(H, A, small, theta, 0.05)
        assert abs(y) <= 10 * small * H**2 / A**2


def test_bending_mode_changes_sign_where_eps_zz_does():
    assert abs(layer_strains(MAGIC_ANGLE, 0.05)[1]) < 1e-16
    below, above = MAGIC_ANGLE - 0.5, MAGIC_ANGLE + 0.5
    for y2 in (lambda th: bending_mode(H, A, 5.0, th, 0.05), lambda th: bilayer_balance(H, A, 5.0, th, 0.05).y2):
        assert y2(below) > 0 > y2(above)  # contracting layer: towards the light; lengthening: away
        assert abs(y2(MAGIC_ANGLE)) < 1e-12
        assert y2(0.0) > y2(30.0) > y2(below)  # eps_zz = -eps_a (1 + 3 cos 2 theta) / 4 shrinks towards it
    # The shear mode keeps its sign below 90 deg and flips with sin 2 theta.
    assert shear_mode(H, A, 5.0, 45.0, 0.05) > 0 > shear_mode(H, A, 5.0, 135.0, 0.05)
    assert shear_mode(H, A, 5.0, 0.0, 0.05) == 0.0

    # Seeking and avoiding branches differ by twice the bending mode, which changes sign.
    def gap(th):
        return tip_displacement(H, A, 5.0, th, 0.05, "seeking") - tip_displacement(H, A, 5.0, th, 0.05, "avoiding")

    assert gap(below) > 0 > gap(above)


@pytest.mark.parametrize(
    "edge,depth,theta", [(30.0, 5.0, 0.0), (15.0, 3.7, 40.0), (50.0, 11.2, 60.0), (25.0, 5.0, 52.0)]
)
def test_balance_has_no_resultant_and_matches_the_beam_solution(edge, depth, theta):
    eps_a = 0.03
    sol = bilayer_balance(H, edge, depth, theta, eps_a, fibres=37)
    # Independent check of S8-S9: the stress of the solved strain field, integrated on a fine grid,
    # has no axial force and no bending moment about the centroid (per unit width, E = 1).
    n = 200_000
    zeta = edge / 2 - (np.arange(n) + 0.5) * edge / n
    e_free = np.where(edge / 2 - zeta < depth, layer_strains(theta, eps_a)[1], 0.0)
    stress = sol.axial_strain - sol.curvature * zeta - e_free
    scale = abs(layer_strains(theta, eps_a)[1]) * edge + 1e-30
    assert abs(stress.sum() * edge / n) < 1e-4 * scale
    assert abs((stress * zeta).sum() * edge / n) < 1e-4 * scale * edge
    # The closed-form solution of the same balance for a uniform layer (module docstring).
    s = depth / edge
    e_zz = layer_strains(theta, eps_a)[1]
    assert sol.axial_strain == pytest.approx(s * e_zz, rel=1e-12, abs=1e-18)
    assert sol.y2 == pytest.approx(-3 * s * (1 - s) * e_zz * H**2 / edge, rel=1e-12, abs=1e-15)
    assert sol.y1 == pytest.approx(shear_mode(H, edge, depth, theta, eps_a), rel=1e-12, abs=1e-15)  # the printed y1
    # The arc agrees with kappa h^2 / 2 to second order in the rotation kappa h.
    rotation = abs(sol.curvature) * H
    assert abs(sol.y2_arc - sol.y2) <= rotation**2 * H


def test_balance_follows_a_graded_activation_profile():
    # A profile equal to 1 inside the layer is the uniform layer; a linearly fading one moves the
    # activated material's centroid inwards by l_B/6 and halves its area: half the force, less moment.
    uniform = bilayer_balance(H, A, 6.0, 20.0, 0.04, fibres=600)
    same = bilayer_balance(H, A, 6.0, 20.0, 0.04, fibres=600, profile=lambda d: np.ones_like(d))
    assert same.y2 == pytest.approx(uniform.y2, rel=1e-12)
    ramp = bilayer_balance(H, A, 6.0, 20.0, 0.04, fibres=600, profile=lambda d: np.clip(1 - d / 6.0, 0, 1))
    e_zz = layer_strains(20.0, 0.04)[1]
    # int e* dA = e_zz l_B / 2, int e* zeta dA = e_zz (l_B/2) (a/2 - l_B/3): kappa = -that / (a^3/12).
    kappa = -e_zz * 3.0 * (A / 2 - 2.0) / (A**3 / 12)
    assert ramp.curvature == pytest.approx(kappa, rel=1e-5)


@pytest.mark.parametrize("s", [0.05, 0.1, 1 / 6, 0.25, 0.4])
def test_closed_form_differs_from_the_balance_at_first_order_as_documented(s):
    depth = s * A
    ratio = lambda eps: bending_mode(H, A, depth, 30.0, eps) / bilayer_balance(H, A, depth, 30.0, eps).y2  # noqa: E731
    # First order in eps_a: y2_closed / y2_balance = 2 / (1 + 6 s - 6 s^2) (not a small-strain term).
    assert ratio(1e-7) == pytest.approx(closed_form_ratio(s), rel=1e-5)
    # Beyond first order the closed form adds terms of order eps_a^2 (h / (h - dh)): the ratio's
    # departure from its first-order value halves with eps_a.
    d1, d2 = ratio(2e-3) - closed_form_ratio(s), ratio(1e-3) - closed_form_ratio(s)
    assert d1 / d2 == pytest.approx(2.0, rel=0.02)


def test_closed_form_and_balance_agree_at_the_crossing_depth():
    s_star = (3 - math.sqrt(3)) / 6  # 1 + 6 s - 6 s^2 = 2
    depth = s_star * A
    y_closed = bending_mode(H, A, depth, 0.0, 1e-6)
    y_balance = bilayer_balance(H, A, depth, 0.0, 1e-6).y2
    assert y_closed == pytest.approx(y_balance, rel=1e-5)
    assert closed_form_ratio(1 / 6) == pytest.approx(1.0909, abs=1e-4)  # the study's 30 um post, l_B = 5 um


def test_photostationary_cis_and_free_contraction():
    tau = 120.0
    saturation = 1.0 / (1e-4 * tau)  # I_s, mW/cm^2
    assert photostationary_cis(saturation, 1e-4, tau) == pytest.approx(0.5, abs=1e-15)
    assert photostationary_cis(3 * saturation, 1e-4, tau) == pytest.approx(0.75, abs=1e-15)
    assert photostationary_cis(0.0, 1e-4, tau) == 0.0
    assert photostationary_cis(1.0, 1e-4, math.inf) == 1.0
    assert free_contraction(0.6, alpha_ratio=0.175, beta=2.0) == pytest.approx(0.105, abs=1e-15)


def _post_scene(direction, kinetics=False, on=None, branch="auto", bending="closed-form", theta=30.0, duration=40.0):
    light = {"direction": direction, "intensity": 60.0}
    if on is not None:
        light["on"] = on
    return {
        "simulation": {"name": "analytic", "duration": duration, "dt": 1.0, "model": "analytic", "device": "cpu"},
        "structures": [
            {"type": "post", "shape": "square", "size": A, "height": H, "director": {"theta": theta, "phi": 90.0}}
        ],
        "lights": [light],
        "reduced": {"kinetics": kinetics, "branch": branch, "bending": bending},
        "output": {"frame_every": 2.0, "usd": False, "xdmf": False, "plots": False},
    }


@pytest.mark.parametrize("bending", ["closed-form", "balance"])
def test_scene_tip_is_y1_plus_or_minus_y2_by_the_side_of_the_light(bending):
    eps_a = free_contraction(photostationary_cis(60.0, 1e-4, 120.0))
    # Director tilted towards +y: the layer shears the top towards -y. Light from the -y side (it
    # travels +y) is on the side the shear goes to: seeking. From +y: avoiding.
    seek = lcewarp.run(_post_scene([0.0, 1.0, 0.0], bending=bending), write_files=False)
    avoid = lcewarp.run(_post_scene([0.0, -1.0, 0.0], bending=bending), write_files=False)
    y_seek = tip_displacement(H, A, 5.0, 30.0, eps_a, "seeking", bending)
    y_avoid = tip_displacement(H, A, 5.0, 30.0, eps_a, "avoiding", bending)
    assert y_seek > y_avoid  # they differ by twice the bending mode, towards the lit face
    assert seek.tip[-1, 0, :2] == pytest.approx([0.0, -y_seek], abs=1e-9)
    assert avoid.tip[-1, 0, :2] == pytest.approx([0.0, -y_avoid], abs=1e-9)
    assert seek.tip[-1, 0, 2] == pytest.approx(math.sqrt(H**2 - y_seek**2) - H, abs=1e-9)  # straight post, fixed length
    forced = lcewarp.run(_post_scene([0.0, 1.0, 0.0], branch="avoiding", bending=bending), write_files=False)
    assert forced.tip[-1, 0, :2] == pytest.approx([0.0, -y_avoid], abs=1e-9)


def test_scene_kinetics_follow_the_exact_first_order_law():
    on = [[0.0, 20.0]]
    r = lcewarp.run(_post_scene([1.0, 0.0, 0.0], kinetics=True, on=on, theta=0.0), write_files=False)
    rate_on = 1e-4 * 60.0 + 1.0 / 120.0
    n_eq = 1e-4 * 60.0 / rate_on
    n = np.where(
        r.time <= 20.0,
        n_eq * (1 - np.exp(-rate_on * r.time)),
        n_eq * (1 - np.exp(-rate_on * 20.0)) * np.exp(-(r.time - 20.0) / 120.0),
    )
    # Light travelling +x lights the -x face: a z-aligned post bends towards -x, no shear.
    expected = -bending_mode(H, A, 5.0, 0.0, free_contraction(n))
    assert r.tip[:, 0, 0] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert np.all(r.tip[:, 0, 1] == 0.0)


def test_scene_output_contract(tmp_path):
    scene = _post_scene([1.0, 0.0, -0.3])
    scene["output"].update({"usd": True, "plots": True, "fields": ["trans_fraction", "intensity", "positions"]})
    r = lcewarp.run(scene, out_dir=tmp_path)
    with h5py.File(r.files["h5"], "r") as f:
        assert f["hexes"].shape == (0, 8) and f.attrs["model"] == "analytic"
        assert np.array_equal(f["tip"][...], r.tip)
        quads, pos = f["surface_quads"][...], f["surface_positions"][-1]
        trans = f["surface_trans_fraction"][-1]
    assert quads.shape == (6, 4)
    assert trans.min() < 1.0 and trans.max() == 1.0  # the lit face coloured, the others fresh
    # Outward quads: the signed volume of the closed deformed prism is positive.
    p = pos[quads]
    volume = sum(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, k], p[:, k + 1])).sum() for k in (1, 2)) / 6
    assert volume == pytest.approx(A * A * (H + r.tip[-1, 0, 2]), rel=1e-3)
    assert not any(tmp_path.glob("*.xdmf")) and r.files["usd"].exists()
    assert any(p.name.endswith("-depth.png") for p in r.files["plots"])
