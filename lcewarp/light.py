"""Light sources and light transport through the deformed structures.

A :class:`DirectionalLight` is an ideal distant source: a propagation direction, an intensity
(mW/cm^2) and an on/off schedule. :class:`LightTransport` computes, every step, the intensity
reaching each node through the current shape and chemistry (kernels/optics/), with a Warp BVH
over the boundary of every structure so that posts shadow each other and themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from lcewarp.device import launch_rows
from lcewarp.geometry.voxel import quad_normals
from lcewarp.kernels import optics
from lcewarp.topology import surface_numbering


@dataclass(frozen=True)
class DirectionalLight:
    """direction: propagation direction (from the source into the scene), normalized here;
    intensity: mW/cm^2 (> 0); on: on-intervals [(start, end), ...] in s, None = always on."""

    direction: tuple
    intensity: float
    on: tuple | None = None
    name: str = "light"

    def __post_init__(self):
        d = np.asarray(self.direction, dtype=np.float64)
        norm = float(np.linalg.norm(d))
        if d.shape != (3,) or not np.isfinite(norm) or norm == 0.0:
            raise ValueError(
                f"light {self.name!r}: direction must be a non-zero finite 3-vector, got {self.direction!r}"
            )
        if d[2] / norm > 1e-12:
            raise ValueError(
                f"light {self.name!r}: direction {self.direction!r} travels upwards (+z): light from below the "
                "substrate plane cannot reach the posts; use a direction with z <= 0"
            )
        if not (math.isfinite(self.intensity) and self.intensity >= 0):
            raise ValueError(f"light {self.name!r}: intensity must be >= 0 mW/cm^2, got {self.intensity!r}")
        object.__setattr__(self, "direction", tuple(float(v) for v in d / norm))
        if self.on is not None:
            intervals = tuple((float(a), float(b)) for a, b in self.on)
            for a, b in intervals:
                if not (math.isfinite(a) and b > a):
                    raise ValueError(f"light {self.name!r}: on-interval ({a}, {b}) must have start < end (s)")
            if any(intervals[k][1] > intervals[k + 1][0] for k in range(len(intervals) - 1)):
                raise ValueError(f"light {self.name!r}: on-intervals must be sorted and must not overlap")
            object.__setattr__(self, "on", intervals)

    @property
    def toward_light(self) -> np.ndarray:
        return -np.asarray(self.direction)

    def is_on(self, t: float) -> bool:
        """Whether the light is on at time t (s); intervals are half-open [start, end)."""
        return self.on is None or any(a <= t < b for a, b in self.on)

    def breakpoints(self) -> list[float]:
        """Times (s) where the light switches."""
        return [] if self.on is None else sorted({x for ab in self.on for x in ab})


def lamp_pair(
    direction, intensity: float, half_angle: float = 1.0, on=None, name: str = "lamp"
) -> list[DirectionalLight]:
    """A finite lamp approximated by two ideal sources at +-half_angle (deg) about `direction`,
    rotated about the vertical; each carries half the lamp's intensity (mW/cm^2)."""
    d = np.asarray(direction, dtype=np.float64)
    out = []
    for sign in (-1.0, 1.0):
        a = np.radians(sign * half_angle)
        rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        out.append(DirectionalLight(tuple(rot @ d), intensity / 2.0, on, name=f"{name}{'-+'[sign > 0]}"))
    return out


def scene_lights(scene) -> list[DirectionalLight]:
    """The lights of a scene's [[lights]] (lamp pairs expanded into their two sources)."""
    lights = []
    for k, section in enumerate(scene.lights):
        name = section.name or f"light{k}"
        on = [tuple(interval) for interval in section.on] if section.on is not None else None
        if section.lamp_pair:
            lights += lamp_pair(section.direction, section.intensity, section.half_angle, on, name)
        else:
            lights.append(DirectionalLight(section.direction, section.intensity, on, name))
    return lights


def ray_space(toward_light) -> optics.RaySpace:
    """kernels/optics/rays.py RaySpace (the direction and its shear) for rays along `toward_light`
    (unit 3-vector)."""
    d = np.asarray(toward_light, dtype=np.float64)
    kz = int(np.argmax(np.abs(d)))
    kx, ky = (kz + 1) % 3, (kz + 2) % 3
    if d[kz] < 0.0:
        kx, ky = ky, kx
    ray = optics.RaySpace()
    ray.direction = wp.vec3(*d)
    ray.kx, ray.ky, ray.kz = kx, ky, kz
    ray.shear = wp.vec3(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz])
    return ray


# A march costs ~3 us per ray on the CPU: a thread is worth its dispatch from 8,192 rays on.
MIN_RAYS_PER_THREAD = 8192
# LightTransport's transports (its docstring says what each does and costs).
TRANSPORTS = ("march", "surface_march", "recursion")
# Nodes per thread of the structure bounds: 400 posts on an H100 (python -m benchmarks.profile.light)
# 0.28 ms at 256, 0.13 at 64, 0.12 at 32 and 16: at 256 too few threads (8k) fill the GPU.
BOUNDS_CHUNK = 32


def faces_along(mesh, direction, tolerance: float = 1e-6, unit_normals=None) -> np.ndarray:
    """The nodes (ascending) of the boundary faces that run along `direction` (unit) at rest:
    |n . d| below tolerance for the face's unit normal n. unit_normals: those of the boundary
    quads at rest, if already at hand (rest_unit_normals)."""
    quads = mesh.boundary_quads
    normal = rest_unit_normals(mesh) if unit_normals is None else unit_normals
    on_face = np.zeros(mesh.node_count, dtype=bool)
    on_face[quads[np.abs(normal @ np.asarray(direction, dtype=float)) < tolerance].reshape(-1)] = True
    return np.nonzero(on_face)[0].astype(quads.dtype)


def rest_unit_normals(mesh) -> np.ndarray:
    """(B, 3) outward unit normals of the boundary quads at rest."""
    normal = quad_normals(mesh.rest_positions, mesh.boundary_quads)
    return normal / np.linalg.norm(normal, axis=1, keepdims=True)


class MarchScratch:
    """A light's march buffers: its hexes and BVH casts per ray (path_steps, bvh_queries: what
    the march costs), and for the surface march what its first stage gave each node
    (outside_ready: kernels/optics/march.py NOT_MARCHED, OWN_RAY_MARCHED, OUTSIDE_MARCHED) and the light
    arriving from outside there (outside_depth, optical depth), which the second stage reads."""

    def __init__(self, n: int, surface: bool):
        self.path_steps = wp.zeros(n, dtype=wp.int32)
        self.bvh_queries = wp.zeros(n, dtype=wp.int32)
        self.outside_ready = wp.zeros(n if surface else 0, dtype=wp.int32)
        self.outside_depth = wp.zeros(n if surface else 0, dtype=wp.float64)


class LightTransport:
    """Intensity (mW/cm^2) at every node from every light, through the deformed mesh.

    inter_shadowing: follow light that leaves a structure and strikes another one (posts
    shadowing their neighbours); self_shadowing: follow light that leaves a structure and strikes
    the same structure again (a non-convex or strongly bent shape). Either needs the BVH over the
    boundary of all structures; with neither, no BVH is built and a ray ends where it leaves its
    structure. ``shadowing=True`` is shorthand for both.
    photobleaching: attenuation from the current trans fraction (True) or frozen at the fresh
    value 1/l_B (False). max_optical_depth: rays stop beyond this depth: exp(-25) ~ 1e-11 of the
    incident light, which would change n_t by < 1e-7 over 10^4 s at 1000 mW/cm^2.
    transport: "march" (each node's ray marched hex by hex to the light: exact path lengths),
    "surface_march" (the rays of the boundary nodes that start in air, on the faces towards the
    light, marched to the light; every other ray marched through its own structure only, taking
    where it leaves the light arriving at the surface there, interpolated on the face from those
    nodes: exact where rays leave through nodes, as for light along the voxel lattice on an
    undeformed mesh; elsewhere it blurs the light arriving at a surface over one face. 400 posts
    on the CPU: 5x faster, BVH casts per ray 4.27 -> 0.54, up to 0.087 I0 off the march at shadow
    edges) or "recursion" (the study's upstream recursion: each node takes the light interpolated on
    the exit face of its first hex, damped by exp(-lambda_e l); a sparse linear system in the nodal
    transmissions, solved by Jacobi sweeps on the device until the largest change is below
    recursion_tol; the interpolation blurs shadow edges over a voxel per hex crossed).
    bvh_constructor: Warp's BVH builder, on every device. The SAH tree is built once on the host
    (0.6 s for 400 posts) and refit each step; on an H100 it made the 400-post march 22.6 ms
    against 28.4 ms with Warp's CUDA default (LBVH), and its refit 0.19 against 0.29 ms.
    """

    def __init__(
        self,
        model,
        lights,
        shadowing: bool | None = None,
        photobleaching: bool = True,
        max_optical_depth: float = 25.0,
        inter_shadowing: bool = True,
        self_shadowing: bool = True,
        transport: str = "march",
        recursion_tol: float = 1e-12,
        bvh_constructor: str = "sah",
    ):
        if transport not in TRANSPORTS:
            raise ValueError(f"light transport must be one of {', '.join(map(repr, TRANSPORTS))}, got {transport!r}")
        self.transport = transport
        self.recursion_tol = recursion_tol
        if shadowing is not None:
            inter_shadowing = self_shadowing = bool(shadowing)
        self.model = model
        self.lights = list(lights)
        self.inter_shadowing = inter_shadowing
        self.self_shadowing = self_shadowing
        self.photobleaching = photobleaching
        self.max_optical_depth = max_optical_depth
        n, e = model.node_count, model.element_count
        with wp.ScopedDevice(model.device):
            self.attenuation = wp.zeros(e, dtype=wp.float64)
            self.optical_depth = [wp.zeros(n, dtype=wp.float64) for _ in self.lights]
            # float32 deformed positions: what the ray march and the BVH work on.
            self.points = wp.zeros(n, dtype=wp.vec3)
            wp.launch(optics.boundary_points_f32, dim=n, inputs=[model.rest_positions], outputs=[self.points])
            if transport == "recursion":
                self.upstream = wp.zeros((n, 4), dtype=wp.int32)
                self.coefficient = wp.zeros((n, 4), dtype=wp.float64)
                self.source = wp.zeros(n, dtype=wp.float64)
                # Per-light transmission (warm start of the next solve) and a sweep buffer.
                self.transmission = [wp.ones(n, dtype=wp.float64) for _ in self.lights]
                self._sweep_buffer = wp.zeros(n, dtype=wp.float64)
                self._change = wp.zeros(1, dtype=wp.float64)
                self.recursion_sweeps = 0
            needs_bvh = inter_shadowing or self_shadowing
            self.bvh = (
                wp.Mesh(points=self.points, indices=model.boundary_triangles, bvh_constructor=bvh_constructor)
                if needs_bvh
                else None
            )
            # Bounds of each structure, and whether they meet no other's: without self-shadowing a
            # ray leaving an isolated structure starts its BVH query where it leaves the bounds.
            self.skips_own_bounds = self.bvh is not None and not self_shadowing
            structures = model.mesh.structure_count if self.skips_own_bounds else 1
            self.structure_lower = wp.zeros(structures, dtype=wp.vec3)
            self.structure_upper = wp.zeros(structures, dtype=wp.vec3)
            self.structure_isolated = wp.zeros(structures, dtype=wp.int32)
            # Without a BVH no ray goes beyond its structure's surface: the surface march is then
            # the march, run as one stage.
            surface = transport == "surface_march" and self.bvh is not None
            self.surface_stages = surface
            # On CUDA the lights march at once, each on a stream of its own: a march ends with a
            # tail of a few long rays (grazing ones that cross a whole row of posts), during which
            # the other light's rays fill the idle GPU. Each light then needs its own scratch.
            self.concurrent = wp.get_device(model.device).is_cuda and len(self.lights) > 1 and transport != "recursion"
            self._scratch = [MarchScratch(n, surface) for _ in range(len(self.lights) if self.concurrent else 1)]
            self._streams = [wp.Stream(model.device) for _ in self.lights] if self.concurrent else []
            self._last_marched = 0
            self._all_nodes = wp.zeros(0, dtype=wp.int32)
        # The surface march's first-stage nodes, per light: the boundary nodes (those whose ray
        # starts in air are marched).
        self.surface_nodes = []
        self._ties = []
        if surface:
            self.order_first_stage(gpu_order=wp.get_device(model.device).is_cuda)
        # A BVH query starts this far (um) beyond the surface it leaves, clear of float32 round-off.
        self.offset = 1e-4 * float(np.max(model.mesh.voxel_sizes))
        self._fresh = [False] * len(self.lights)
        self._ray_spaces = [ray_space(light.toward_light) for light in self.lights]
        self.kernel_launches = {"attenuation": 0, "march": 0, "refit": 0, "bounds": 0, "order": 0, "recursion": 0}

    def order_first_stage(self, gpu_order: bool) -> None:
        """Each light's first-stage nodes (surface_nodes): the boundary nodes, in index order or,
        with gpu_order, in three blocks, each in index order: those the stage marches at rest
        (optics.surface_stage_marches) and are on no face along the light, then the ties: the
        nodes of faces along the light (which of them the stage marches, the deformation decides),
        then the rest. On a GPU this keeps the long rays together in warps instead of one in every
        few threads: after one lit step of the 100-post array 5,420 top-face rays (the lamp runs in
        the top faces' plane) turn into long grazing rays, and kept among the rest they raised the
        first stage's cost in a warp model (per warp its longest ray, a BVH cast weighing 8 hexes)
        from 1.33e5 to 2.32e5; in their own block, to 1.64e5 (1.37e5 at rest). Each update then
        sorts the ties again, those the stage marches at the current shape first
        (_order_ties): in the warp model after 20 s lit the ties' warps cost 2.48e4 instead of
        4.29e4 (6.9e3 against 1.82e4 at rest), the stage 1.49e5 instead of 1.69e5. The CPU keeps
        index order, which splits the work evenly between its threads."""
        m = self.model
        boundary = surface_numbering(m.mesh)[0].astype(np.int32)
        normals = rest_unit_normals(m.mesh) if gpu_order else None
        self.surface_nodes, self._ties = [], []
        for k, light in enumerate(self.lights):
            if not gpu_order:
                self.surface_nodes.append(wp.array(boundary, dtype=wp.int32, device=m.device))
                continue
            block = self._surface_blocks(boundary, light, normals)
            self.surface_nodes.append(
                wp.array(boundary[np.argsort(block, kind="stable")], dtype=wp.int32, device=m.device)
            )
            if (block == 1).any():
                self._ties.append(
                    (k, int((block == 0).sum()), wp.array(boundary[block == 1], dtype=wp.int32, device=m.device))
                )
        ties = max((len(t[2]) for t in self._ties), default=0)
        self._tie_marched = wp.zeros(ties, dtype=wp.int32, device=m.device)
        self._tie_before = wp.zeros(ties, dtype=wp.int32, device=m.device)

    def _order_ties(self, which) -> None:
        """Sort the tie block of the first-stage nodes of the lights in `which` (see
        order_first_stage): those the stage marches at the current points first, each part in
        index order. On the current stream, one light after the other (they share the scratch)."""
        m = self.model
        for k, first, ties in self._ties:
            if k not in which:
                continue
            n = ties.shape[0]
            marched, before = self._tie_marched[:n], self._tie_before[:n]
            self._first_stage_marches(ties, self.lights[k], marched)
            wp.utils.array_scan(marched, before, inclusive=False)
            wp.launch(
                optics.partition_marched,
                dim=n,
                inputs=[ties, marched, before, first],
                outputs=[self.surface_nodes[k]],
                device=m.device,
            )
            self.kernel_launches["order"] += 1

    def _first_stage_marches(self, nodes: wp.array, light, marched: wp.array) -> None:
        """marched[k] = 1 if the first stage marches nodes[k] for `light` at the current points
        (optics.surface_stage_marches)."""
        m = self.model
        wp.launch(
            optics.surface_stage_marches,
            dim=nodes.shape[0],
            inputs=[m.topology, ray_space(light.toward_light), int(self.self_shadowing), self.points, nodes],
            outputs=[marched],
            device=m.device,
        )

    def _surface_blocks(self, boundary: np.ndarray, light, unit_normals: np.ndarray) -> np.ndarray:
        """Each boundary node's block in the first stage's GPU order (see order_first_stage) at the
        current points: 0 marched and on no face along the light, 1 on a face along it, 2 the rest."""
        m = self.model
        marched = wp.zeros(len(boundary), dtype=wp.int32, device=m.device)
        self._first_stage_marches(wp.array(boundary, dtype=wp.int32, device=m.device), light, marched)
        along = np.zeros(m.node_count, dtype=bool)
        along[faces_along(m.mesh, light.toward_light, unit_normals=unit_normals)] = True
        return np.where(along[boundary], 1, np.where(marched.numpy() == 1, 0, 2))

    def _scratch_of(self, k: int) -> MarchScratch:
        return self._scratch[k if self.concurrent else 0]

    @property
    def path_steps(self) -> wp.array:
        """Hexes per ray of the last light marched (its cost; see benchmarks/profile/light.py)."""
        return self._scratch_of(self._last_marched).path_steps

    @property
    def bvh_queries(self) -> wp.array:
        """BVH casts per ray of the last light marched."""
        return self._scratch_of(self._last_marched).bvh_queries

    @property
    def outside_ready(self) -> wp.array:
        """What the surface march's first stage gave each node for the last light marched."""
        return self._scratch_of(self._last_marched).outside_ready

    def invalidate(self) -> None:
        """The shape or the chemistry changed: optical depths must be recomputed when next needed."""
        self._fresh = [False] * len(self.lights)

    def _prepare(self, state) -> None:
        m = self.model
        wp.launch(
            optics.element_attenuation,
            dim=m.element_count,
            inputs=[m.hexes, state.trans_fraction, 1.0 / m.material.beer_length, int(self.photobleaching)],
            outputs=[self.attenuation],
            device=m.device,
        )
        self.kernel_launches["attenuation"] += 1
        wp.launch(
            optics.boundary_points_f32,
            dim=m.node_count,
            inputs=[state.positions],
            outputs=[self.points],
            device=m.device,
        )
        if self.bvh is not None:
            self.bvh.refit()
            self.kernel_launches["refit"] += 1
        if self.skips_own_bounds:
            self._structure_bounds()
            wp.launch(
                optics.isolated_structures,
                dim=len(self.structure_isolated),
                inputs=[self.structure_lower, self.structure_upper, 2.0 * float(self.offset)],
                outputs=[self.structure_isolated],
                device=m.device,
            )
            self.kernel_launches["bounds"] += 1

    def _structure_bounds(self, chunk: int = BOUNDS_CHUNK) -> None:
        """Each structure's axis-aligned bounds (um) of the current points, `chunk` nodes a thread."""
        m = self.model
        self.structure_lower.fill_(wp.vec3(np.inf))
        self.structure_upper.fill_(wp.vec3(-np.inf))
        wp.launch(
            optics.structure_bounds,
            dim=(m.node_count + chunk - 1) // chunk,
            inputs=[m.structure_of_node, self.points, chunk],
            outputs=[self.structure_lower, self.structure_upper],
            device=m.device,
        )

    def optical_depths(self, state, which) -> None:
        """Recompute the optical depth of the lights with indices in `which` if stale."""
        stale = [k for k in which if not self._fresh[k]]
        if not stale:
            return
        self._prepare(state)
        self._order_ties(stale)
        if self.transport == "recursion":
            for k in stale:
                self._solve_recursion(k)
                self._fresh[k] = True
            return
        if self.concurrent and len(stale) > 1:
            main = wp.get_stream(self.model.device)
            for k in stale:
                # sync_enter: the light's stream waits for _prepare's refit and attenuation on main.
                with wp.ScopedStream(self._streams[k], sync_enter=True):
                    self._march(k)
            for k in stale:
                main.wait_stream(self._streams[k])
        else:
            for k in stale:
                self._march(k)
        self.kernel_launches["march"] += len(stale)
        for k in stale:
            self._fresh[k] = True

    def _march(self, k: int) -> None:
        """Light k's optical depths by the march: one launch per stage on CUDA; on the CPU one launch
        per core from threads once there are MIN_RAYS_PER_THREAD rays per core (the rays of a stage
        are independent)."""
        m = self.model
        if not self.surface_stages:
            stages = [(optics.march_optical_depth, optics.EXACT_RAYS, m.node_count)]
        else:
            stages = [
                (optics.march_surface_rays, optics.SURFACE_RAYS, self.surface_nodes[k].shape[0]),
                (optics.march_interior_rays, optics.INTERIOR_RAYS, m.node_count),
            ]
        for kernel, stage, rows in stages:
            launch_rows(
                kernel,
                rows,
                self.march_inputs(k, stage=stage),
                self.march_outputs(k),
                m.device,
                min_rows=MIN_RAYS_PER_THREAD,
            )
        self._last_marched = k

    def march_inputs(self, k: int, use_bvh: bool | None = None, stage: int = optics.EXACT_RAYS) -> list:
        """The inputs of kernels/optics/march.py march_optical_depth (or a surface-march stage's
        kernel) for light k but its last, the first row: the model's topology and boundary surface,
        the transport's settings (a fresh optics.Transport; use_bvh=False: rays end where they leave
        their structure, for profiling), the light's RaySpace, the float32 points, the attenuation
        and the nodes list (the first stage's for SURFACE_RAYS)."""
        m = self.model
        return [
            m.topology,
            m.surface,
            self._transport(use_bvh),
            self._ray_spaces[k],
            self.points,
            self.attenuation,
            self.surface_nodes[k] if stage == optics.SURFACE_RAYS else self._all_nodes,
        ]

    def _transport(self, use_bvh: bool | None = None) -> optics.Transport:
        """The settings the ray kernels take (kernels/optics/rays.py Transport)."""
        settings = optics.Transport()
        settings.bvh = self.bvh.id if self.bvh is not None else 0
        settings.use_bvh = int(self.bvh is not None if use_bvh is None else use_bvh and self.bvh is not None)
        settings.inter_shadowing = int(self.inter_shadowing)
        settings.self_shadowing = int(self.self_shadowing)
        settings.offset = float(self.offset)
        settings.max_optical_depth = float(self.max_optical_depth)
        settings.structure_lower = self.structure_lower
        settings.structure_upper = self.structure_upper
        settings.structure_isolated = self.structure_isolated
        return settings

    def march_outputs(self, k: int) -> list:
        """The outputs of march_optical_depth for light k."""
        scratch = self._scratch_of(k)
        return [
            self.optical_depth[k],
            scratch.path_steps,
            scratch.bvh_queries,
            scratch.outside_ready,
            scratch.outside_depth,
        ]

    def _solve_recursion(self, k: int, check_every: int = 8, max_sweeps: int = 100_000) -> None:
        """Optical depth of light k from the upstream recursion (Jacobi sweeps from the last
        solution; the system is triangular along the ray for lattice-aligned light, so it is
        exact after as many sweeps as the longest upstream chain)."""
        m = self.model
        wp.launch(
            optics.upstream_system,
            dim=m.node_count,
            inputs=[m.topology, m.surface, self._transport(), self._ray_spaces[k], self.points, self.attenuation],
            outputs=[self.upstream, self.coefficient, self.source],
            device=m.device,
        )
        self.kernel_launches["recursion"] += 1
        old, new = self.transmission[k], self._sweep_buffer
        sweeps = 0
        while True:
            self._change.zero_()
            for _ in range(check_every):
                wp.launch(
                    optics.upstream_sweep,
                    dim=m.node_count,
                    inputs=[self.upstream, self.coefficient, self.source, old],
                    outputs=[new, self._change],
                    device=m.device,
                )
                old, new = new, old
            sweeps += check_every
            if float(self._change.numpy()[0]) <= self.recursion_tol or sweeps >= max_sweeps:
                break
        if sweeps >= max_sweeps:
            raise RuntimeError(
                f"light {self.lights[k].name!r}: upstream recursion not converged in {max_sweeps} sweeps"
            )
        self.transmission[k], self._sweep_buffer = old, new
        self.recursion_sweeps = sweeps
        wp.launch(
            optics.transmission_to_depth,
            dim=m.node_count,
            inputs=[old, float(self.max_optical_depth)],
            outputs=[self.optical_depth[k]],
            device=m.device,
        )

    def lights_on(self, t: float) -> list[int]:
        return [k for k, light in enumerate(self.lights) if light.is_on(t) and light.intensity > 0]

    def update(self, state, t: float) -> list[int]:
        """state.intensity = sum over lights on at t of I0 exp(-tau); returns the lights used."""
        on = self.lights_on(t)
        state.intensity.zero_()
        if on:
            self.optical_depths(state, on)
            for k in on:
                wp.launch(
                    optics.accumulate_intensity,
                    dim=self.model.node_count,
                    inputs=[self.optical_depth[k], float(self.lights[k].intensity)],
                    outputs=[state.intensity],
                    device=self.model.device,
                )
        return on
