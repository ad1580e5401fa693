"""Light transport through the deformed hex mesh (docs/physics.md, "Light transport").

Per element attenuation lambda_e = (1 / l_B) * mean of its 8 nodal trans fractions (1/um):
bleached (cis-rich) material becomes transparent, which makes the front travel.

The intensity at a node is I0 exp(-tau) with tau the optical depth along the ray from the node
towards the light. The ray is marched element by element through the current (deformed)
configuration: inside a hex the exit point is the farthest crossing of the ray with the hex's
12 face triangles (each quad split along its 0-2 diagonal), the next hex is the face neighbour
across the exit face, and tau accumulates lambda_e times the path length in each hex, so a
shadow edge is as sharp as the elements (no interpolation blur). Where the ray leaves a
structure, a Warp BVH over the triangulated boundary faces of every structure (refit each step)
finds where it strikes material again: another post, or the same structure once deformed into a
non-convex shape. Air does not attenuate.

Directions: a light's ``RaySpace.direction`` (``toward_light`` in lcewarp/light.py) is the
unit vector from a node to the light (minus the propagation direction). Ties (a ray exactly along
a face or an edge: grazing light, light down the post axis) are resolved towards the material
side, the limit of rays just inside it.

Launched by lcewarp/light.py (LightTransport), which imports this package; its modules:

- ``rays``: a ray in a hex (ray space, exit face, first hex of a node's ray) and the structs of a
  light (RaySpace) and of the transport's settings (Transport).
- ``march``: the march of every node's ray, in its three stages, and the surface march's order.
- ``recursion``: the upstream recursion and its Jacobi sweeps.
- ``fields``: attenuation, float32 points, structure bounds, intensity.
"""

from .fields import (
    accumulate_intensity,
    boundary_points_f32,
    element_attenuation,
    isolated_structures,
    structure_bounds,
)
from .march import (
    EXACT_RAYS,
    INTERIOR_RAYS,
    MAX_MARCH_STEPS,
    NOT_MARCHED,
    OUTSIDE_MARCHED,
    OWN_RAY_MARCHED,
    SURFACE_RAYS,
    march_interior_rays,
    march_optical_depth,
    march_surface_rays,
    partition_marched,
    surface_stage_marches,
)
from .rays import FACE_NODES, RaySpace, Transport, element_exit, first_element
from .recursion import transmission_to_depth, upstream_sweep, upstream_system

__all__ = [
    "EXACT_RAYS",
    "FACE_NODES",
    "INTERIOR_RAYS",
    "MAX_MARCH_STEPS",
    "NOT_MARCHED",
    "OUTSIDE_MARCHED",
    "OWN_RAY_MARCHED",
    "SURFACE_RAYS",
    "RaySpace",
    "Transport",
    "accumulate_intensity",
    "boundary_points_f32",
    "element_attenuation",
    "element_exit",
    "first_element",
    "isolated_structures",
    "march_interior_rays",
    "march_optical_depth",
    "march_surface_rays",
    "partition_marched",
    "structure_bounds",
    "surface_stage_marches",
    "transmission_to_depth",
    "upstream_sweep",
    "upstream_system",
]
