"""The stage temperature: softening of the elastomer and how the nematic coupling follows it.

The material law is an assumption (the study says a hotter stage softens the elastomer, with no
law): mu(T) = mu exp(-softening (T - 60 C)). With the coupling following the modulus (alpha =
alpha_ratio mu(T), the neoclassical scaling) a one-material post has the same free actuation
strain at every temperature, so softening alone cannot raise its bending; with alpha held at its
60 C value the strain, and the bending, grow as mu(60 C) / mu(T).
"""

import math

import numpy as np
import pytest

import lcewarp
from lcewarp.material import Material


def test_the_modulus_softens_exponentially_and_alpha_follows_the_coupling_rule():
    m = Material(softening=0.01)
    assert m.at_temperature(60.0) == Material(softening=0.0)
    hot = m.at_temperature(105.0)
    assert hot.mu == pytest.approx(0.57 * math.exp(-0.45)) and hot.kappa == m.kappa
    assert hot.alpha == pytest.approx(0.175 * hot.mu)  # with the modulus: alpha / mu unchanged
    fixed = Material(softening=0.01, nematic_coupling="fixed").at_temperature(105.0)
    assert fixed.alpha == pytest.approx(0.175 * 0.57)  # the coupling stress of 60 C
    assert fixed.alpha / fixed.mu == pytest.approx(0.175 * math.exp(0.45))
    assert hot.softening == 0.0  # not softened twice


def hot_post(softening, coupling="with_modulus", temperature=105.0):
    scene = {
        "simulation": {
            "name": "hot",
            "duration": 12.0,
            "dt": 2.0,
            "voxel": 3.0,
            "device": "cpu",
            "temperature": temperature,
        },
        "material": {"softening": softening, "nematic_coupling": coupling},
        "effects": {"relaxation": False},
        "structures": [{"type": "post", "size": 6.0, "height": 30.0, "director": {"theta": 55.0, "phi": 90.0}}],
        "lights": [{"direction": [-1.0, 0.0, 0.0], "intensity": 200.0}],
        "output": {"frame_every": 4.0},
    }
    return lcewarp.run(scene, write_files=False)


def test_softening_alone_cannot_raise_the_bending_of_a_one_material_post():
    """alpha following mu: the bending of the lit post is that of the unsoftened one, to within
    what the unchanged bulk modulus moves it (kappa / mu 49 -> 77); alpha held at its 60 C value:
    it grows by mu(60 C) / mu(105 C) = 1.57, as a spontaneous strain 1.57 times larger would."""
    reference = np.linalg.norm(hot_post(0.0).tip[-1, 0])
    soft = hot_post(0.01)
    assert soft.effects["softening"]["ran"] and "mu(105 C) = 0.363 MPa" in soft.effects["softening"]["why"]
    assert reference > 0.05
    assert np.linalg.norm(soft.tip[-1, 0]) == pytest.approx(reference, rel=1e-3)  # measured 4e-5
    fixed = np.linalg.norm(hot_post(0.01, "fixed").tip[-1, 0])
    assert fixed / reference == pytest.approx(math.exp(0.45), rel=0.03)  # measured 1.565 against 1.568


def test_softening_is_off_at_the_reference_temperature_and_says_so():
    result = hot_post(0.01, temperature=60.0)
    assert not result.effects["softening"]["ran"]
    assert "reference" in result.effects["softening"]["why"]
