"""The ray march of the light transport (lcewarp/light.py, LightTransport, launches it): each
node's ray towards the light marched hex by hex through the deformed mesh and, where it leaves
material, on through the BVH to where it strikes material again (rays.py has the geometry), in
three stages compiled from one kernel (EXACT_RAYS, SURFACE_RAYS, INTERIOR_RAYS), with the
surface march's bookkeeping (surface_stage_marches, partition_marched).
"""

import warp as wp

from ..common import ZERO, BoundarySurface, HexTopology
from .rays import (
    FACE_NODES,
    RaySpace,
    Transport,
    box_exit,
    element_exit,
    face_crossing_weights,
    first_element,
    on_lit_boundary_face,
    probe_face,
    round_off_band,
)

MAX_MARCH_STEPS = wp.constant(4096)
# A ray that advances less than the BVH offset this many steps in a row is stuck on a degenerate
# crossing (a grazing ray on a warped face or edge, where float32 round-off decides each side):
# it is moved on by STALL_SKIP offsets (attenuated by the hex it is in), which ends any cycle.
# Measured on 100 posts after one lit step (CPU, benchmarks/profile/light_in_run.py): without this guard
# and the no-way-back rule of element_exit, 7,944 rays ran into MAX_MARCH_STEPS and the light
# took 10.2 s against 4.0 s at rest; with them, no ray does (the longest takes 818 steps), 4.4 s.
MAX_STALLS = wp.constant(8)
STALL_SKIP = wp.constant(64.0)
# march_optical_depth's stages (see its docstring).
EXACT_RAYS = wp.constant(0)
SURFACE_RAYS = wp.constant(1)
INTERIOR_RAYS = wp.constant(2)
# What the surface stage gave a node (outside_ready): nothing; the node's own ray, which starts in
# air (its light is then also the light arriving from outside there); or only the light arriving
# from outside (the node's own ray, into material, is marched by the interior stage).
NOT_MARCHED = wp.constant(0)
OWN_RAY_MARCHED = wp.constant(1)
OUTSIDE_MARCHED = wp.constant(2)


@wp.kernel(enable_backward=False)
def surface_stage_marches(
    # Model:
    topology: HexTopology,
    # In:
    ray: RaySpace,
    self_shadowing: int,
    points: wp.array(dtype=wp.vec3),
    nodes: wp.array(dtype=wp.int32),
    # Out:
    marched: wp.array(dtype=wp.int32),
):
    """marched[k] = 1 if the surface march's first stage (march_optical_depth, SURFACE_RAYS)
    marches node nodes[k] at this shape: its ray starts in air, or without self-shadowing the
    node is a corner of a face rays leave through."""
    k = wp.tid()
    i = nodes[k]
    e = first_element(topology, points, i, ray.direction)
    m = wp.where(e < 0, 1, 0)
    if m == 0 and self_shadowing == 0:
        m = on_lit_boundary_face(topology, points, i, ray.direction)
    marched[k] = m


@wp.kernel(enable_backward=False)
def partition_marched(
    # In:
    nodes: wp.array(dtype=wp.int32),
    marched: wp.array(dtype=wp.int32),
    before: wp.array(dtype=wp.int32),
    first: int,
    # Out:
    order: wp.array(dtype=wp.int32),
):
    """order[first : first + n] = the n nodes, those with marched[k] = 1 first, each part in the
    order of nodes (a stable partition); before: the exclusive prefix sum of marched."""
    k = wp.tid()
    n = nodes.shape[0]
    count = before[n - 1] + marched[n - 1]
    if marched[k] != 0:
        order[first + before[k]] = nodes[k]
    else:
        order[first + count + k - before[k]] = nodes[k]


@wp.func
def surface_transmission(
    points: wp.array(dtype=wp.vec3),
    hexes: wp.array2d(dtype=wp.int32),
    outside_depth: wp.array(dtype=wp.float64),
    outside_ready: wp.array(dtype=wp.int32),
    e: int,
    f: int,
    x: wp.vec3,
) -> wp.float64:
    """Transmission exp(-tau) of the light arriving from outside at x on boundary face f of hex e,
    interpolated from the face's corners (the surface stage's outside_depth), or -1 if the stage
    did not give a corner that light: the ray then goes on exactly.

    Transmission rather than depth is interpolated: across a shadow edge a face then takes the
    mean of its lit and shadowed corners' light. With self-shadowing on, a concave corner of a
    voxel staircase has no outside light (its ray runs into the next step, which then counts), and
    rays leaving next to it go on exactly: leaving such corners out instead, and interpolating the
    others, gave the flanks of posts behind a post up to 9 % too much light under diagonal light."""
    c = wp.vec4i(
        hexes[e, FACE_NODES[f, 0]], hexes[e, FACE_NODES[f, 1]], hexes[e, FACE_NODES[f, 2]], hexes[e, FACE_NODES[f, 3]]
    )
    for k in range(4):
        if outside_ready[c[k]] == NOT_MARCHED:
            return wp.float64(-1.0)
    a = face_crossing_weights(points[c[0]], points[c[1]], points[c[2]], points[c[3]], x)
    transmission = ZERO
    for k in range(4):
        transmission += wp.float64(a[k]) * wp.exp(-outside_depth[c[k]])
    return wp.max(transmission, ZERO)


def _march_kernel(stage: int, name: str):
    """march_optical_depth specialized to one stage at compile time: each stage keeps the
    registers of its own code (sm_90, benchmarks/profile/gpu_registers.py: 128 each, two 256-thread blocks
    per SM; at 129 and above only one fits; one kernel branching on the stage at run time took 128
    where the exact march alone takes 107)."""

    @wp.kernel(enable_backward=False, name=name)
    def march_optical_depth(
        # Model:
        topology: HexTopology,
        surface: BoundarySurface,
        # In:
        transport: Transport,
        ray: RaySpace,
        points: wp.array(dtype=wp.vec3),
        attenuation: wp.array(dtype=wp.float64),
        nodes: wp.array(dtype=wp.int32),
        first_node: int,
        # Out:
        optical_depth: wp.array(dtype=wp.float64),
        path_steps: wp.array(dtype=wp.int32),
        bvh_queries: wp.array(dtype=wp.int32),
        outside_ready: wp.array(dtype=wp.int32),
        outside_depth: wp.array(dtype=wp.float64),
    ):
        """Optical depth (dimensionless) from every node to the light along ray.direction (unit),
        through the float32 deformed points (um) the BVH holds and the attenuation per hex (1/um).

        The geometry runs in float32 (ray-march throughput doubles over float64 and path lengths
        keep ~1e-6 relative accuracy); the depth sums in float64. transport.offset (um) moves the
        start of a BVH query off the surface just left. A BVH hit on another structure is followed
        only with inter_shadowing, a hit on the ray's own structure only with self_shadowing; a hit
        that is not followed is passed through (the query restarts beyond it). path_steps counts the
        hexes and bvh_queries the BVH ray casts (hits and the final miss) of each ray: what the
        march costs. Thread k marches node first_node + k (the CPU splits the nodes between threads).

        Without self-shadowing, a ray leaving an isolated structure (structure_isolated, from
        isolated_structures with pad = 2 offset) first jumps to where it leaves the structure's bounds
        grown by offset: its own faces, all it could meet there, would only be passed through, one BVH
        query each (a bent voxel post's staircase surface made some rays take hundreds). The query
        then starts within 2 offsets of the bounds, where no other structure's face can be.

        The stages (one kernel each, the others' code compiled out): EXACT_RAYS marches every ray
        to the end. The surface march runs two launches. SURFACE_RAYS, over the boundary nodes,
        marches to the end the rays that start in air (nodes of the faces towards the light) and,
        without self-shadowing, the light from outside at the concave corners of those faces (as if
        their rays started in air); outside_ready and outside_depth record what it gave.
        INTERIOR_RAYS then marches every other ray through its own material only: where it leaves
        into air, it takes the light arriving from outside there, interpolated from the exit face's
        corners (surface_transmission), instead of following the ray upstream; a ray leaving
        through a face with a corner without that light goes on exactly. nodes: the nodes
        SURFACE_RAYS marches, thread k taking nodes[first_node + k] (the other stages take node
        first_node + k).
        """
        i = first_node + wp.tid()
        if wp.static(stage == SURFACE_RAYS):
            i = nodes[i]
        if wp.static(stage == INTERIOR_RAYS):
            if outside_ready[i] == OWN_RAY_MARCHED:
                return
        w = ray.direction
        offset = transport.offset
        max_optical_depth = transport.max_optical_depth
        self_shadowing = transport.self_shadowing
        p = points[i]
        element = first_element(topology, points, i, w)
        mark = int(OWN_RAY_MARCHED)
        if wp.static(stage == SURFACE_RAYS):
            if element >= 0:
                # A ray into material at the corner of a face rays leave through (a concave corner
                # of a staircase): without self-shadowing its own faces are passed through, so the
                # light arriving there from outside is the ray's from the node as if in air.
                if self_shadowing == 0 and on_lit_boundary_face(topology, points, i, w) == 1:
                    element = -1
                    mark = OUTSIDE_MARCHED
                else:
                    outside_ready[i] = NOT_MARCHED
                    return
        depth = wp.float64(0.0)
        steps = int(0)
        queries = int(0)
        stalls = int(0)
        skip = STALL_SKIP * offset
        previous = int(-1)
        exit_face = int(-1)
        left_own_box = int(0)
        # A hex whose exit test found no exit (home): its face neighbours are tried in turn (probe).
        home = int(-1)
        home_previous = int(-1)
        probe = int(0)
        while steps + queries < MAX_MARCH_STEPS and depth < max_optical_depth:
            # Through material, hex by hex, until the ray leaves it. Marching in an inner loop keeps
            # the rays of a GPU warp together: they cast into the BVH at the same time afterwards,
            # instead of each ray's cast costing the whole warp at an iteration of its own.
            while element >= 0 and steps + queries < MAX_MARCH_STEPS and depth < max_optical_depth:
                if stalls >= MAX_STALLS:
                    depth += attenuation[element] * wp.float64(skip)
                    p = p + skip * w
                    stalls = 0
                hit = element_exit(points, topology.hexes, topology.face_neighbors, element, p, ray, previous)
                t = hit[0]
                if t < 0.0:
                    # No exit: the ray left the hex through a face it runs along (on a deformed
                    # mesh a face warped across the ray within float32), so it is in a neighbour
                    # there: try them, those across faces along the ray first (probe_face), each
                    # through this same exit test (one copy of it keeps the
                    # kernel's registers). Sent on as if in air, the ray would skip the rest of its
                    # material (5 % of the interior nodes of a 16-post array after one lit second,
                    # up to 0.54 I0 too much light).
                    if home < 0:
                        home = element
                        home_previous = previous
                        probe = int(0)
                    element = int(-1)
                    while probe < 6 and element < 0:
                        candidate = topology.face_neighbors[home, probe_face(ray, probe)]
                        probe += 1
                        if candidate >= 0 and candidate != home_previous:
                            element = candidate
                    if element >= 0:
                        previous = home
                    else:
                        home = int(-1)
                        previous = int(-1)  # degenerate crossing: continue from here as if outside
                        stalls += 1
                else:
                    home = int(-1)
                    depth += attenuation[element] * wp.float64(t)
                    p = p + t * w
                    steps += 1
                    stalls = wp.where(t < offset, stalls + 1, 0)
                    previous = element
                    exit_face = int(hit[1])
                    element = topology.face_neighbors[element, exit_face]
            if element >= 0 or depth >= max_optical_depth or steps + queries >= MAX_MARCH_STEPS:
                break
            if wp.static(stage == INTERIOR_RAYS):
                if previous >= 0:
                    outside = surface_transmission(
                        points, topology.hexes, outside_depth, outside_ready, previous, exit_face, p
                    )
                    if outside >= ZERO:
                        depth += wp.where(outside > ZERO, -wp.log(outside), max_optical_depth)
                        break
            if transport.use_bvh == 0:
                break
            # In air: where does the ray strike material again?
            if stalls >= MAX_STALLS:
                p = p + skip * w
                stalls = 0
            if self_shadowing == 0 and left_own_box == 0:
                left_own_box = 1
                s = surface.node_structure[i]
                if transport.structure_isolated[s] != 0:
                    grow = wp.vec3(offset)
                    lower = transport.structure_lower[s] - grow
                    p = p + box_exit(p, w, lower, transport.structure_upper[s] + grow) * w
            start = p + offset * w
            q = wp.mesh_query_ray(transport.bvh, start, w, 1.0e7)
            queries += 1
            if not q.result:
                break
            p = start + q.t * w
            stalls = wp.where(q.t < offset, stalls + 1, 0)
            previous = -1
            same = surface.triangle_structure[q.face] == surface.node_structure[i]
            # Only a face the ray crosses inwards is an entry (q.sign > 0: its outward normal faces
            # against the ray). A back face is a face the ray has just left, met again because the
            # exit test and the BVH's own test put the crossing a round-off apart. Entered, the hex
            # let the ray out again at once, and the next cast met the face again, each cycle
            # ~1e-3 um further: a horizontal lamp's ray along a row of posts (100 posts, after a
            # lit step) took 131 casts, 123 of them such (on an H100 +3 ms per light). The ray is
            # passed through, and on beyond that face's round-off band.
            if q.sign <= 0.0:
                p = p + round_off_band(p, q.normal, w, offset) * w
            elif (same and self_shadowing != 0) or ((not same) and transport.inter_shadowing != 0):
                element = surface.triangle_element[q.face]
        if wp.static(stage == SURFACE_RAYS):
            outside_depth[i] = depth
            outside_ready[i] = mark
        optical_depth[i] = depth
        path_steps[i] = steps
        bvh_queries[i] = queries

    return march_optical_depth


march_optical_depth = _march_kernel(EXACT_RAYS, "march_optical_depth")
march_surface_rays = _march_kernel(SURFACE_RAYS, "march_surface_rays")
march_interior_rays = _march_kernel(INTERIOR_RAYS, "march_interior_rays")
