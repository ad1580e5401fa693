"""Model 3: the discrete array model (docs/physics.md), Warp kernels over posts and disks (kernels/reduced/discrete.py).

Each post is a cylinder of diameter a = size (square and polygon posts are modelled as cylinders of
that diameter) and height h, a stack of N disks, straight and tilted: the tip is displaced by
u = (u, v) and disk i (height z_i = (i + 1/2) h / N) by (z_i / h) u. On each disk the light
activates the crescent within l_B (``reduced.penetration_depth`` or material.beer_length) of the
lit surface along the rays, except the outer non-responsive ring of thickness delta_non and the
parts in the triangular shadows (length L_shadow) of other posts. The activated area S pulls with

    F_i = P_light int_S n_c (x', y') dS        (x', y' about the disk centre, light-aligned)
    F_total = (1/N) sum_i ((N - i - 1)/N) F_i

and the tip follows the springs k_x u = F_x, k_y v = F_y with a first-order lag,

    du/dt = (F_x / k_x - u) / t_r,  dv/dt = (F_y / k_y - v) / t_r      (t_r = response_time),

integrated with classic RK4 (``integrator = "rk4"``, steps of min(simulation.dt, t_r), inside the
RK4 stability bound 2.78 t_r) or Dormand-Prince 5(4) with error control (``"adaptive"``, rtol,
atol um). Steps are cut at the lights' switching times. The cis fraction n_c of lit material is
photostationary, Gamma E / (Gamma E + 1/tau) for the irradiance E = I cos(elevation) reaching it
(``kinetics = false``), or, with ``kinetics = true``, one state per Gauss cell of each disk that
follows dn/dt = Gamma E (1 - n) - n/tau exactly for E held over each half step (Strang splitting
around the RK step: exact exponential, RK, exact exponential).

Defaults from beam theory (uniform modulus E = material's small-strain Young's modulus): the
activated area S of a disk with free axial contraction e n_c bends the section with curvature
kappa = e int_S n_c r dA / I about its centroid (I = pi a^4 / 64); summed over the height, the tip
moves sum_i kappa_i (h - z_i) h / N. The printed sum (N - i - 1)/N ~ (h - z_i)/h is this with
P_light / k = e h^2 / I, so the defaults k = 3 E I / h^3 (the cantilever's tip stiffness) and
P_light = 3 E e / h, e = alpha_ratio beta (1 + 3 cos 2 theta) / 8 the axial contraction per unit cis
fraction of a layer with director angle theta (> 0 below the magic angle: towards the light).

Shadows depend on positions: every right-hand side evaluates them from the current disk centres.
The candidate shadowers of each post come from the rest layout plus twice a bound on the tip
displacement (|F| <= |P_light| int_A |r| dA over the whole activated area A); the bound is checked
at every frame and the candidates rebuilt if it is ever exceeded.

Units: um, s, uN, mW/cm^2, deg.
"""

from __future__ import annotations

import math

import numpy as np

from lcewarp.reduced.analytic import with_sinking
from lcewarp.reduced.integrators import DORMAND_PRINCE, RK4


def gauss_tables(cells: int, piece_order: int = 8):
    """(piece_x, piece_w, cell_x, cell_w, cell_edge) float32 on [-1, 1] (see kernels/reduced/discrete.py):
    exactly symmetric Gauss-Legendre rules (nodes negated, weights equal, cell_edge[cells/2] = 0)
    so that mirrored layouts give bitwise mirrored forces."""
    x, w = np.polynomial.legendre.leggauss(cells)
    x, w = (x - x[::-1]) / 2, (w + w[::-1]) / 2
    edge = np.concatenate([[-1.0], -1.0 + np.cumsum(w)])
    edge = (edge - edge[::-1]) / 2
    px, pw = np.polynomial.legendre.leggauss(piece_order)
    px, pw = (px - px[::-1]) / 2, (pw + pw[::-1]) / 2
    half = px > 0
    f32 = lambda v: np.ascontiguousarray(v, dtype=np.float32)  # noqa: E731
    return f32(px[half]), f32(pw[half]), f32(x), f32(w), f32(edge)


def active_half_width(radius, inner, depth):
    """Half-width (um) of the lateral range where a disk of radius R with responsive core `inner`
    has an activated chord for penetration depth l_B: sqrt(R^2 - A^2) where the chord
    [-sqrt(R^2 - eta^2), + l_B] just reaches the core (A = ((R^2 - inner^2)/l_B + l_B)/2), or the
    core's radius when the chord still exists there; 0 when l_B <= delta_non."""
    R, Ra = np.broadcast_arrays(np.asarray(radius, dtype=np.float64), np.asarray(inner, dtype=np.float64))
    l = float(depth)
    out = np.zeros(R.shape)
    live = (Ra > 0) & (l > R - Ra)
    A = ((R * R - Ra * Ra) / l + l) / 2
    out = np.where(live & (A >= l), np.sqrt(np.clip(R * R - A * A, 0.0, None)), out)
    return np.where(live & (A < l), Ra, out)


def chord(eta, radius, inner, depth):
    """(lo, hi) of the activated chord along xi at lateral offset eta (um, numpy; empty: hi <= lo)."""
    e2 = np.asarray(eta, dtype=np.float64) ** 2
    entry = -np.sqrt(np.clip(radius**2 - e2, 0.0, None))
    core = np.sqrt(np.clip(inner**2 - e2, 0.0, None))
    return np.maximum(entry, -core), np.minimum(entry + depth, core)


def moment_bound(radius, inner, depth, samples: int = 4096):
    """Upper bound (um^3) of int_S |r| dA over any subset S of a disk's activated crescent: the
    chords' length times their largest |r| (midpoint sum, with a 2 % margin for the rule)."""
    eta1 = active_half_width(radius, inner, depth)
    t = (np.arange(samples) + 0.5) / samples * 2 - 1
    eta = eta1[..., None] * t
    lo, hi = chord(eta, np.asarray(radius)[..., None], np.asarray(inner)[..., None], depth)
    length = np.clip(hi - lo, 0.0, None)
    far = np.sqrt(np.maximum(lo * lo, hi * hi) + eta * eta)
    return 1.02 * (length * far).sum(-1) * (2 * eta1 / samples)


def shadow_candidates(centers, radii, reach, direction, l_shadow: float, margin: float):
    """CSR (start (P+1,), index) of the posts j that may shadow post k for a light of horizontal
    propagation direction `direction`: j ahead of k by -margin < xi < L_shadow + margin and within
    R_j + reach_k + margin sideways (reach: half-width of k's activated range), at rest positions
    (um). Sorted by k, then j."""
    centers = np.asarray(centers, dtype=np.float64)
    P = len(centers)
    d = np.asarray(direction, dtype=np.float64)[:2]
    d = d / np.linalg.norm(d)
    xi, eta = centers @ d, centers @ np.array([-d[1], d[0]])
    order = np.argsort(eta, kind="stable")
    sorted_eta = eta[order]
    width = float(np.max(radii) + np.max(reach) + margin)
    lo = np.searchsorted(sorted_eta, eta - width, side="left")
    hi = np.searchsorted(sorted_eta, eta + width, side="right")
    counts = hi - lo
    k = np.repeat(np.arange(P), counts)
    j = order[np.repeat(lo, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))]
    behind = xi[k] - xi[j]
    keep = (
        (j != k)
        & (np.abs(eta[j] - eta[k]) < radii[j] + reach[k] + margin)
        & (behind > -margin)
        & (behind < l_shadow + margin)
    )
    k, j = k[keep], j[keep]
    idx = np.lexsort((j, k))
    start = np.concatenate([[0], np.cumsum(np.bincount(k, minlength=P))])
    return start.astype(np.int32), j[idx].astype(np.int32)


def group_lamps(directions, angle_deg: float) -> list[list[int]]:
    """Lights (horizontal unit directions (L, 2)) grouped into lamps: a light joins the first lamp
    whose first light lies within angle_deg of it (in light order)."""
    lamps: list[list[int]] = []
    cos_max = math.cos(math.radians(angle_deg))
    for l, d in enumerate(directions):
        for lamp in lamps:
            if float(np.dot(directions[lamp[0]], d)) >= cos_max - 1e-12:
                lamp.append(l)
                break
        else:
            lamps.append([l])
    return lamps


def beam_defaults(sizes, heights, thetas, material):
    """(P_light (P,) uN/um^3 per unit cis fraction, k (P,) uN/um) from beam theory (module docstring):
    k = 3 E I / h^3 with I = pi a^4 / 64, P_light = 3 E e / h with e = alpha_ratio beta (1 + 3 cos 2theta) / 8."""
    E = material.youngs_modulus
    I = np.pi * np.asarray(sizes, dtype=np.float64) ** 4 / 64
    h = np.asarray(heights, dtype=np.float64)
    e = (
        material.alpha_ratio
        * material.beta
        * (1 + 3 * np.cos(np.radians(2 * np.asarray(thetas, dtype=np.float64))))
        / 8
    )
    return 3 * E * e / h, 3 * E * I / h**3


class DiscreteModel:
    """The discrete model on a device: posts (:class:`lcewarp.reduced.PostArray`), lights
    (:class:`lcewarp.light.DirectionalLight` list) and the model parameters (see the module and
    lcewarp/reduced/config.py for units and defaults); p_light, k_x, k_y: None (beam theory), a
    number or one value per post. ``advance(t)`` integrates to t (s); ``tips()`` gives (P, 3) um."""

    def __init__(
        self,
        posts,
        lights,
        *,
        material=None,
        tau: float = 120.0,
        l_shadow: float = 300.0,
        depth: float = 5.0,
        delta_non: float = 1.0,
        disks: int = 10,
        cells: int = 16,
        p_light=None,
        k_x=None,
        k_y=None,
        response_time: float = 10.0,
        kinetics: bool = False,
        integrator: str = "rk4",
        dt_max: float = 1.0,
        rtol: float = 1e-4,
        atol: float = 1e-3,
        lamp_angle: float = 10.0,
        shadowing: bool = True,
        mechanics: bool = True,
        device: str = "cpu",
    ):
        import warp as wp

        from lcewarp.device import init_warp
        from lcewarp.kernels.reduced import discrete as kd
        from lcewarp.material import Material

        init_warp()
        self.wp, self.kd = wp, kd
        material = material or Material()
        if integrator not in ("rk4", "adaptive"):
            raise ValueError(f"integrator must be 'rk4' or 'adaptive', got {integrator!r}")
        if disks < 2 or cells < 2 or cells % 2:
            raise ValueError(f"disks >= 2 and an even cells >= 2 are needed (got {disks}, {cells})")
        self.posts, self.lights, self.device = posts, list(lights), device
        self.kinetics, self.integrator = bool(kinetics), integrator
        self.shadowing, self.mechanics = bool(shadowing), bool(mechanics)
        # Without mechanics the tips stay at rest (zero response rate) while the chemistry runs.
        self.response_rate = 1.0 / float(response_time) if mechanics else 0.0
        self.tableau = RK4 if integrator == "rk4" else DORMAND_PRINCE
        self.response_time, self.rtol, self.atol = float(response_time), float(rtol), float(atol)
        self.dt_max = float(min(dt_max, response_time)) if integrator == "rk4" else float(dt_max)
        self.excitation = material.excitation_per_intensity
        self.relaxation = 0.0 if math.isinf(tau) else 1.0 / tau
        self.l_shadow, self.depth, self.delta_non, self.disks, self.cells = (
            float(l_shadow),
            float(depth),
            float(delta_non),
            int(disks),
            int(cells),
        )
        radius, inner = self._set_post_parameters(posts, material, p_light, k_x, k_y)
        self._set_light_geometry(lamp_angle)
        self._set_displacement_bound(radius, inner)
        self._allocate(radius, inner)
        self.time = 0.0
        self.power = None  # irradiance per light now held on the device (None: not set yet)
        self.fsal = False  # rates[S-1] holds f at the current tip (Dormand-Prince first-same-as-last)
        self.h_next = self.dt_max  # adaptive step proposal, s
        self.steps = self.rejected = self.evaluations = 0
        self._graphs = {}
        self.use_graphs = True  # CUDA: replay fixed RK4 steps as captured graphs

    # -- set-up pieces ------------------------------------------------------------------------
    def _set_post_parameters(self, posts, material, p_light, k_x, k_y):
        """P_light, k_x, k_y per post (beam-theory defaults where not given) and the active
        half-width; returns the posts' radii and inner (responsive) radii, um."""
        delta_non = self.delta_non
        P = len(posts)
        radius = posts.sizes / 2
        if np.any(delta_non >= radius):
            raise ValueError(
                f"delta_non = {delta_non} um must be smaller than every post radius (smallest {radius.min()} um)"
            )
        inner = radius - delta_non
        thetas = np.degrees(np.arccos(np.clip(np.abs(posts.directors[:, 2]), 0.0, 1.0)))
        p_default, k_default = beam_defaults(posts.sizes, posts.heights, thetas, material)

        def per_post(v, default):
            return default if v is None else np.broadcast_to(np.asarray(v, dtype=np.float64), (P,)).copy()

        self.p_light, self.k_x, self.k_y = (
            per_post(p_light, p_default),
            per_post(k_x, k_default),
            per_post(k_y, k_default),
        )
        self.eta_active = active_half_width(radius, inner, self.depth)

        return radius, inner

    def _set_light_geometry(self, lamp_angle: float) -> None:
        """The lights' horizontal directions, elevations and irradiances, grouped into lamps."""
        # Horizontal direction, tan of the elevation, irradiance on vertical surfaces.
        dirs = np.array([l.direction for l in self.lights], dtype=np.float64).reshape(-1, 3)
        horizontal = np.linalg.norm(dirs[:, :2], axis=1)
        if np.any(horizontal < 1e-9):
            raise ValueError(
                "the discrete model needs lights with a horizontal component (a vertical light lights no side)"
            )
        self.light_dir = dirs[:, :2] / horizontal[:, None] if len(dirs) else np.zeros((0, 2))
        self.light_tan = -dirs[:, 2] / horizontal if len(dirs) else np.zeros(0)
        self.light_irradiance = np.array([l.intensity for l in self.lights], dtype=np.float64) * horizontal
        self.lamps = group_lamps(self.light_dir, lamp_angle) if len(dirs) else []
        lamp_dir = np.array([np.sum(self.light_dir[m], axis=0) for m in self.lamps]).reshape(-1, 2)
        self.lamp_dir = lamp_dir / np.maximum(np.linalg.norm(lamp_dir, axis=1, keepdims=True), 1e-300)
        self.lamp_count = max(len(self.lamps), 1)  # one dark lamp keeps the arrays non-empty without lights

    def _set_displacement_bound(self, radius, inner) -> None:
        """A bound on any tip displacement, um, for the shadow candidates (module docstring)."""
        disks, P = self.disks, len(self.posts)
        lamp_cis = [self._photostationary(self.light_irradiance[m].sum()) for m in self.lamps]
        force_bound = (
            np.abs(self.p_light)
            * moment_bound(radius, inner, self.depth)
            * float(np.sum(lamp_cis))
            * (disks - 1)
            / (2 * disks)
        )
        self.displacement_bound = float(np.max(force_bound / np.minimum(self.k_x, self.k_y))) if P else 0.0

    def _allocate(self, radius, inner) -> None:
        """The posts, quadrature and optics structs and the state arrays on the device."""
        wp, kd, posts, device = self.wp, self.kd, self.posts, self.device
        P, disks, cells = len(posts), self.disks, self.cells
        f32 = lambda v: np.ascontiguousarray(v, dtype=np.float32)  # noqa: E731
        with wp.ScopedDevice(device):
            p = kd.Posts()
            p.rest = wp.array(f32(posts.centers), dtype=wp.vec2)
            p.radius, p.height = wp.array(f32(radius)), wp.array(f32(posts.heights))
            p.eta_active, p.inner = wp.array(f32(self.eta_active)), wp.array(f32(inner))
            p.p_light, p.k_x, p.k_y = wp.array(f32(self.p_light)), wp.array(f32(self.k_x)), wp.array(f32(self.k_y))
            self.posts_struct = p
            q = kd.Quadrature()
            q.piece_x, q.piece_w, q.cell_x, q.cell_w, q.cell_edge = (wp.array(v) for v in gauss_tables(cells))
            q.halves = wp.int32(2)
            self.quad = q
            o = kd.Optics()
            o.light_dir = wp.array(f32(self.light_dir).reshape(-1, 2), dtype=wp.vec2)
            o.light_tan = wp.array(f32(self.light_tan))
            o.light_power = wp.zeros(max(len(self.lights), 1), dtype=wp.float32)
            members = [l for m in self.lamps for l in m]
            starts = np.concatenate([[0], np.cumsum([len(m) for m in self.lamps])]) if self.lamps else np.zeros(2)
            o.lamp_start = wp.array(starts.astype(np.int32))
            o.lamp_light = wp.array(np.array(members or [0], dtype=np.int32))
            o.lamp_dir = wp.array(f32(self.lamp_dir if self.lamps else [[1.0, 0.0]]), dtype=wp.vec2)
            o.l_shadow, o.depth = wp.float32(self.l_shadow), wp.float32(self.depth)
            o.excitation, o.relaxation, o.disks = (
                wp.float32(self.excitation),
                wp.float32(self.relaxation),
                wp.int32(disks),
            )
            self.optics = o
            self._build_candidates(self.displacement_bound)
            D, M, G, S = disks - 1, self.lamp_count, cells, self.tableau.stages
            self.tip = wp.zeros(P, dtype=wp.vec2)
            self.tip_stage = wp.zeros(P, dtype=wp.vec2)
            self.tip_new = wp.zeros(P, dtype=wp.vec2)
            self.rates = wp.zeros((S, P), dtype=wp.vec2)
            self.force = wp.zeros(P, dtype=wp.vec2)
            self.disk_force = wp.zeros((P, D, M), dtype=wp.vec2)
            self.irradiance = wp.zeros((P, D, M, G), dtype=wp.float32)
            self.cis = wp.zeros((P, D, M, G), dtype=wp.float32) if self.kinetics else None
            self.cis_half = wp.zeros((P, D, M, G), dtype=wp.float32) if self.kinetics else None
            self.coefficients = wp.array(f32(self.tableau.coefficients()))
            self.err = wp.zeros(1, dtype=wp.float32)

    def _photostationary(self, irradiance):
        rate = self.excitation * np.asarray(irradiance, dtype=np.float64)
        total = rate + self.relaxation
        return np.where(total > 0, rate / np.where(total > 0, total, 1.0), 0.0)

    def _build_candidates(self, bound: float) -> None:
        """Candidate shadowers of every post for every light, for tip displacements up to `bound` um."""
        wp = self.wp
        self.margin_bound = float(bound)
        margin = 2.0 * bound + 1.0
        P, L = len(self.posts), len(self.lights)
        starts = np.zeros((max(L, 1), P + 1), dtype=np.int32)
        index = []
        offset = 0
        for l in range(L if self.shadowing else 0):
            s, j = shadow_candidates(
                self.posts.centers, self.posts.sizes / 2, self.eta_active, self.light_dir[l], self.l_shadow, margin
            )
            starts[l] = s + offset
            index.append(j)
            offset += len(j)
        flat = np.concatenate(index) if index and offset else np.zeros(1, dtype=np.int32)
        with wp.ScopedDevice(self.device):
            self.optics.cand_start = wp.array(starts)
            self.optics.cand_index = wp.array(flat.astype(np.int32))
        self.candidate_count = int(offset)
        self._graphs = {}

    def _set_lights(self, t: float) -> None:
        """Hold each light's irradiance (on at time t) on the device; drops the FSAL rate on a change."""
        power = np.array(
            [irr if l.is_on(t) else 0.0 for l, irr in zip(self.lights, self.light_irradiance)], dtype=np.float32
        )
        if self.power is None or not np.array_equal(power, self.power):
            self.power = power
            self.optics.light_power.assign(power if len(power) else np.zeros(1, dtype=np.float32))
            self.fsal = False

    # -- right-hand side and steps ---------------------------------------------------------------
    def _disk_launch_dim(self):
        return (len(self.posts), self.disks - 1, self.lamp_count)

    def _evaluate(self, tip, stage: int) -> None:
        """rates[stage] = du/dt at tip positions `tip` (photostationary: forces from the shadows at `tip`)."""
        wp, kd = self.wp, self.kd
        if not self.kinetics:
            wp.launch(
                kd.disk_forces_photostationary,
                dim=self._disk_launch_dim(),
                inputs=[self.posts_struct, self.optics, self.quad, tip],
                outputs=[self.disk_force],
                device=self.device,
            )
        wp.launch(
            kd.tip_rates,
            dim=len(self.posts),
            inputs=[self.posts_struct, tip, self.disk_force, self.response_rate, stage],
            outputs=[self.rates, self.force],
            device=self.device,
        )
        self.evaluations += 1

    def _kinetic_half(self, tip, cis_in, cis_out, h: float) -> None:
        """Exact activation over h (s) with the irradiance reaching the cells at `tip`; forces from it."""
        wp, kd = self.wp, self.kd
        wp.launch(
            kd.cell_irradiance,
            dim=self._disk_launch_dim(),
            inputs=[self.posts_struct, self.optics, self.quad, tip],
            outputs=[self.irradiance],
            device=self.device,
        )
        wp.launch(
            kd.advance_cis,
            dim=self.irradiance.shape,
            inputs=[cis_in, self.irradiance, self.excitation, self.relaxation, h],
            outputs=[cis_out],
            device=self.device,
        )
        wp.launch(
            kd.disk_forces_cis,
            dim=self._disk_launch_dim(),
            inputs=[self.posts_struct, self.optics, self.quad, cis_out],
            outputs=[self.disk_force],
            device=self.device,
        )

    def _rk_stages(self, h: float) -> None:
        """Every stage of one RK step of size h (s) from self.tip; the new solution in self.tip_new."""
        wp, kd, tab = self.wp, self.kd, self.tableau
        S = tab.stages
        first = 1 if (tab.fsal and self.fsal) else 0
        if first:
            wp.copy(self.rates[0], self.rates[S - 1])
        for s in range(first, S):
            if s == 0:
                self._evaluate(self.tip, 0)
                continue
            if tab.fsal and s == S - 1:
                break  # evaluated at the new solution below
            wp.launch(
                kd.rk_combine,
                dim=len(self.posts),
                inputs=[self.tip, self.rates, self.coefficients, s, s, h],
                outputs=[self.tip_stage],
                device=self.device,
            )
            self._evaluate(self.tip_stage, s)
        wp.launch(
            kd.rk_combine,
            dim=len(self.posts),
            inputs=[self.tip, self.rates, self.coefficients, S, S, h],
            outputs=[self.tip_new],
            device=self.device,
        )
        if tab.fsal:
            self._evaluate(self.tip_new, S - 1)

    def _fixed_step(self, h: float) -> None:
        """One RK4 step of h (s) (Strang-split with the activation when kinetics is on), in place."""
        wp = self.wp
        if self.kinetics:
            self._kinetic_half(self.tip, self.cis, self.cis_half, 0.5 * h)
        self._rk_stages(h)
        if self.kinetics:
            self._kinetic_half(self.tip_new, self.cis_half, self.cis, 0.5 * h)
        wp.copy(self.tip, self.tip_new)

    def _run_fixed(self, h: float, count: int) -> None:
        """count RK4 steps of h; on CUDA one captured graph per step size replays them."""
        wp = self.wp
        if not (self.use_graphs and wp.get_device(self.device).is_cuda) or count < 3:
            for _ in range(count):
                self._fixed_step(h)
            self.steps += count
            return
        graph = self._graphs.get(h)
        if graph is None:
            evaluations = self.evaluations
            with wp.ScopedCapture(device=self.device) as capture:
                self._fixed_step(h)
            graph = self._graphs[h] = (capture.graph, self.evaluations - evaluations)
            self.evaluations = evaluations
        for _ in range(count):
            wp.capture_launch(graph[0])
        self.evaluations += graph[1] * count
        self.steps += count

    def _adaptive_until(self, t_end: float) -> None:
        """Dormand-Prince 5(4) steps to t_end (s), with step control on the scaled local error."""
        wp, kd, tab = self.wp, self.kd, self.tableau
        S = tab.stages
        while self.time < t_end - 1e-12 * max(1.0, abs(t_end)):
            h = min(self.h_next, self.dt_max, t_end - self.time)
            if self.kinetics:
                self._kinetic_half(self.tip, self.cis, self.cis_half, 0.5 * h)
                self.fsal = False  # the activation moved: the forces at the old tip changed
            self._rk_stages(h)
            self.err.zero_()
            wp.launch(
                kd.rk_error,
                dim=len(self.posts),
                inputs=[self.tip, self.tip_new, self.rates, self.coefficients, S + 1, S, h, self.rtol, self.atol],
                outputs=[self.err],
                device=self.device,
            )
            err = float(self.err.numpy()[0])
            if not np.isfinite(err):
                raise FloatingPointError(f"discrete model: non-finite tip at t = {self.time:.6g} s")
            grow = 0.9 * max(err, 1e-10) ** (-1.0 / tab.order)
            if err <= 1.0:
                if self.kinetics:
                    self._kinetic_half(self.tip_new, self.cis_half, self.cis, 0.5 * h)
                wp.copy(self.tip, self.tip_new)
                self.fsal = not self.kinetics
                self.time += h
                self.steps += 1
                self.h_next = h * min(5.0, max(0.2, grow))
            else:
                self.rejected += 1
                self.fsal = False
                self.h_next = h * max(0.2, min(1.0, grow))
                if self.h_next < 1e-9 * max(1.0, self.dt_max):
                    raise FloatingPointError(f"discrete model: step size underflow at t = {self.time:.6g} s")

    def advance(self, t_end: float) -> None:
        """Integrate to t_end (s), cutting steps at the lights' switching times."""
        cuts = sorted({b for l in self.lights for b in l.breakpoints() if self.time < b < t_end} | {float(t_end)})
        for b in cuts:
            if b <= self.time:
                continue
            self._set_lights(0.5 * (self.time + b))
            if self.integrator == "rk4":
                count = max(1, int(math.ceil((b - self.time) / self.dt_max - 1e-9)))
                self._run_fixed((b - self.time) / count, count)
                self.time = b
            else:
                self._adaptive_until(b)
                self.time = b
        self._check_bound()

    def _check_bound(self) -> None:
        """Rebuild the shadow candidates if a tip went beyond the displacement they were built for."""
        largest = float(np.max(np.linalg.norm(self.tip.numpy(), axis=1))) if len(self.posts) else 0.0
        if largest > self.margin_bound:
            self._build_candidates(2.0 * largest)

    # -- observables --------------------------------------------------------------------------
    def tip_xy(self) -> np.ndarray:
        """(P, 2) um lateral tip displacement."""
        return self.tip.numpy().astype(np.float64)

    def tips(self) -> np.ndarray:
        """(P, 3) um tip displacement of the straight posts (fixed length: the tip sinks)."""
        return with_sinking(self.tip_xy(), self.posts.heights)

    def forces(self) -> np.ndarray:
        """(P, 2) uN total tip force F_total at the current positions and activation."""
        if not self.kinetics:
            self._set_lights(self.time)
            self._evaluate(self.tip, 0)
        else:
            self.wp.launch(
                self.kd.tip_rates,
                dim=len(self.posts),
                inputs=[self.posts_struct, self.tip, self.disk_force, self.response_rate, 0],
                outputs=[self.rates, self.force],
                device=self.device,
            )
        return self.force.numpy().astype(np.float64)

    def cell_state(self):
        """(cis (P, M, G), irradiance (P, M, G) mW/cm^2): per lamp and Gauss cell, averaged over the
        disks: the cis fraction (kinetics: the state; else photostationary) and the irradiance."""
        self._set_lights(self.time)
        self.wp.launch(
            self.kd.cell_irradiance,
            dim=self._disk_launch_dim(),
            inputs=[self.posts_struct, self.optics, self.quad, self.tip],
            outputs=[self.irradiance],
            device=self.device,
        )
        irr = self.irradiance.numpy().astype(np.float64)
        cis = self.cis.numpy().astype(np.float64) if self.kinetics else self._photostationary(irr)
        return cis.mean(axis=1), irr.mean(axis=1)
