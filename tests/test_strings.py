"""Strings of shadowed posts under the lamp pair (Fig. 4b): the instability behind the undulation.

Each source of the +-1 deg pair leaves a shadowed post a sliver 78 um x tan 1 deg = 1.36 um wide on
one side. A post off the string's axis by less than that keeps the same boundary nodes in the light
on both sides, so it is lit as one on the axis is and stays put; beyond it one side is in the
shadow of the post in front, and the post bends off the axis (light-seeking): a positive feedback,
whose threshold is the sliver. A post seeded beyond it shades the next one on its side, which
bends the other way: the alternation of Fig. 4b.
"""

import numpy as np
import pytest

import lcewarp


def string(offsets, duration, spacing=78.0):
    """z-aligned circular posts along x at 78 um, post k at y = offsets[k] um, the +-1 deg lamp pair
    along the string; 6 um voxels."""
    centers = [[spacing * k, float(y)] for k, y in enumerate(offsets)]
    scene = {
        "simulation": {"name": "string", "duration": duration, "dt": 2.0, "voxel": 6.0, "device": "cpu",
                       "light_transport": "march"},
        "structures": [{"type": "array", "layout": "custom", "centers": centers,
                        "post": {"shape": "circle", "size": 30.0, "height": 150.0}}],
        "lights": [{"direction": [1.0, 0.0, 0.0], "intensity": 42.0, "lamp_pair": True, "half_angle": 1.0}],
        "output": {"frame_every": 4.0, "fields": []},
    }  # fmt: skip
    return lcewarp.run(scene, write_files=False)


@pytest.mark.parametrize("offset", [0.0, 0.5, 2.0])
def test_a_shadowed_post_moves_off_the_axis_only_beyond_the_lamps_sliver(offset):
    """Measured at 6 um (and the same at 3 um): rear tip y 1e-5, 4e-5, 1.23 um for 0, 0.5, 2 um."""
    rear_y = string([0.0, offset], 40.0).tip[-1, 1, 1]
    if offset < 78.0 * np.tan(np.radians(1.0)):
        assert abs(rear_y) < 0.01
    else:
        assert rear_y > 0.5  # further off the axis: positive feedback


def test_a_seeded_post_makes_the_next_one_bend_the_other_way():
    """Post 1 seeded 2 um off the axis: it bends on off (+y) and post 2 to the other side (-y),
    as in the undulating line of Fig. 4b (measured +1.67 and -1.28 um after 60 s)."""
    result = string([0.0, 2.0, 0.0], 60.0)
    y = result.tip[-1, :, 1]
    assert y[1] > 0.5 and y[2] < -0.5
    assert abs(y[0]) < 0.01  # the first post, lit on the axis, bends along it (towards the light)
    assert result.tip[-1, 0, 0] < -1.0
