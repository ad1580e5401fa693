"""Model 2: the analytic light-seeking / light-avoiding bimorph of a single square post (docs/physics.md).

A square post of height h and edge a (um), director at angle theta from z in its tilt plane (the
plane of z and the director; "y" below is the horizontal axis of that plane). The light activates a
layer of depth l_B (um) behind the lit face, whose free strain is a contraction eps_a along the
director and an expansion eps_a/2 across it (volume kept):

    eps_yy = -eps_a/4 + 3 eps_a/4 cos 2theta
    eps_zz = -eps_a/4 - 3 eps_a/4 cos 2theta       (zero at the magic angle theta* = 54.74 deg)
    tau_yz = 3 eps_a/4 sin 2theta

Two modes move the tip: the shear of the layer spread over the section, y1 = h (l_B/a) tau_yz
(:func:`shear_mode`), and the bending of the bilayer formed by the layer and the passive core,
y2 (:func:`bending_mode`, the closed form of Supplementary Model 2; :func:`bilayer_balance`, the force and moment
balance it stands for). Light on the side the shear moves to: y = y1 + y2 (light seeking); on the
other side: y = y1 - y2 (light avoiding) (:func:`tip_displacement`). Signs: eps_a > 0 is a
contraction; y2 > 0 bends towards the lit face; y1 > 0 moves the tip along the shear direction
e_s = -t, t the horizontal direction the director tilts to (the top of a layer that contracts along
an up-and-over director shears back over its base: u_y = eps_yz h with eps_yz = -tau_yz).

The balance (S8-S10 of the study's supplement, derived here). Depth coordinate zeta across the
section from its centroid towards the lit face, zeta in [-a/2, a/2]; the layer is
zeta > a/2 - l_B with free axial strain e* = eps_zz and free shear gamma* = tau_yz. Plane sections
(Euler-Bernoulli): axial strain e(zeta) = e0 - kappa zeta (kappa > 0: the lit side shortens and the
post bends towards the light), stress E (e - e*), shear stress G (gamma - gamma*). A free post
carries no resultant force, moment or shear force:

    (S8)   int (e0 - kappa zeta - e*) dA = 0           axial force
    (S9)   int (e0 - kappa zeta - e*) zeta dA = 0      bending moment
    (S10)  int (gamma - gamma*) dA = 0                 shear force

linear in (e0, kappa, gamma) for small strain. The tip moves y2 = kappa h^2 / 2 (small rotation;
the circular arc gives (1 - cos kappa L)/kappa, L = h (1 + e0)) and y1 = gamma h. For the uniform
layer, s = l_B / a:

    e0 = s eps_zz,   kappa = -6 s (1 - s) eps_zz / a,   y2 = -3 s (1 - s) eps_zz h^2 / a,
    y1 = s tau_yz h  (= the printed y1 exactly).

The closed form of Supplementary Model 2 (h1, h2, y2) is not this balance. To first order in eps_a it gives
y2 = -6 s eps_zz h^2 / (a (1 + 6 s + s/(1 - s))), i.e. y2_closed / y2_balance = 2 / (1 + 6 s - 6 s^2):
2 for a thin layer (l_B/a -> 0), 1 at s = (3 - sqrt 3)/6 = 0.211 (l_B = 5 um on a 23.7 um post),
1.09 for l_B = 5 um on the study's 30 um post, 0.86 at s = 1/3 (a 15 um post). The closed form's
compatibility sets the layer's strain kappa a below the core's, where the two centroid lines of a
section of depth a are a/2 apart (strain difference kappa a/2); this is a leading-order difference
in the geometry, not a small-strain term. Beyond first order the closed form adds the factor
h/(h - dh), terms of order eps_a^2 (checked in tests/test_analytic.py). Both are offered:
``reduced.bending = "closed-form"`` (the study's, the default) or ``"balance"``.

eps_a of a scene: the free contraction along the director of fully activated material is
alpha beta n_c / (2 mu) = alpha_ratio beta n_c / 2 (Model 1 of docs/physics.md, free activated cube), with n_c
the cis fraction of the layer: photostationary n_c = (I/I_s) / (1 + I/I_s), I_s = 1/(Gamma tau),
Gamma I in 1/s = 1e-4 I[mW/cm^2] (:func:`photostationary_cis`); with ``reduced.kinetics`` it
follows dn_c/dt = Gamma I (1 - n_c) - n_c / tau exactly over each step (rate Gamma I + 1/tau).

Units: um, s, deg, mW/cm^2; strains are dimensionless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC_ANGLE = math.degrees(0.5 * math.acos(-1.0 / 3.0))  # deg: eps_zz = 0, the bending mode changes sign
# Horizontal outward normals of the four side faces of an axis-aligned square post.
FACE_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def layer_strains(theta, eps_a):
    """(eps_yy, eps_zz, tau_yz) of the activated layer for director angle theta (deg from z) and a
    free contraction eps_a along the director (arrays broadcast)."""
    two = np.radians(2.0 * np.asarray(theta, dtype=np.float64))
    eps_a = np.asarray(eps_a, dtype=np.float64)
    return (
        -eps_a / 4 + 0.75 * eps_a * np.cos(two),
        -eps_a / 4 - 0.75 * eps_a * np.cos(two),
        0.75 * eps_a * np.sin(two),
    )


def shear_mode(height, edge, depth, theta, eps_a):
    """y1 = 3 h l_B eps_a sin(2 theta) / (4 a), um: the layer's shear spread over the section, along
    the shear direction. height h, edge a, depth l_B in um; theta deg; eps_a contraction."""
    h, a, l = (np.asarray(v, dtype=np.float64) for v in (height, edge, depth))
    return h * np.minimum(l, a) / a * layer_strains(theta, eps_a)[2]


def bending_mode(height, edge, depth, theta, eps_a):
    """y2, um: the closed form of Supplementary Model 2 of the bending mode, positive towards the lit face.

        dh = -eps_zz h,  h1 = h - dh + dh / (h/(h - dh) (6 l_B/a + l_B/(a - l_B)) + 1),
        h2 = (a h - l_B (h1 + dh)) / (a - l_B),  y2 = h (h2 - h1) / a

    For l_B >= a the whole section is activated and does not bend (0). See the module docstring
    for how it compares with the force and moment balance (:func:`bilayer_balance`)."""
    h, a, l = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (height, edge, depth)))
    dh = -layer_strains(theta, eps_a)[1] * h
    thin = l < a
    ls = np.where(thin, l, 0.0)  # keeps a - l_B away from 0 where the formula does not apply
    # h - dh + dh / (X + 1) written as h - dh X / (X + 1): the same number, exactly h without a layer.
    X = h / (h - dh) * (6 * ls / a + ls / (a - ls))
    h1 = h - dh * X / (X + 1)
    h2 = (a * h - ls * (h1 + dh)) / (a - ls)
    return np.where(thin, h * (h2 - h1) / a, 0.0)


def closed_form_ratio(depth_over_edge):
    """y2_closed / y2_balance to first order in eps_a: 2 / (1 + 6 s - 6 s^2), s = l_B / a."""
    s = np.asarray(depth_over_edge, dtype=np.float64)
    return 2.0 / (1.0 + 6.0 * s - 6.0 * s * s)


@dataclass(frozen=True)
class BalanceSolution:
    """Solution of the section balance (S8-S10). axial_strain e0 and shear gamma (dimensionless);
    curvature kappa, 1/um (> 0 bends towards the lit face); y1 = gamma h, y2 = kappa h^2 / 2 and
    y2_arc = (1 - cos kappa L)/kappa (L = h (1 + e0)), um."""

    axial_strain: np.ndarray
    curvature: np.ndarray
    shear: np.ndarray
    y1: np.ndarray
    y2: np.ndarray
    y2_arc: np.ndarray


def bilayer_balance(height, edge, depth, theta, eps_a, fibres: int = 2000, profile=None) -> BalanceSolution:
    """Direct numerical solution of the force, moment and shear balance (S8-S10) of the square
    section, from fibres across its depth (no closed form used).

    height h, edge a, depth l_B in um; theta deg; eps_a contraction (arrays broadcast). fibres:
    slices through the depth, each integrated exactly (a fibre cut by the layer boundary
    contributes its activated part), so a uniform layer is solved to rounding for any count.
    profile: optional callable of the depth from the lit face (um, array) giving the activation
    (0..1) that multiplies the layer's free strain, taken at the middle of each fibre's activated
    part (default: 1 within l_B, a uniform layer). The 2 x 2 system for (e0, kappa) is solved with
    numpy.linalg.solve for every input.
    """
    h, a, l, th, ea = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (height, edge, depth, theta, eps_a))
    )
    _, eps_zz, tau_yz = layer_strains(th, ea)
    width = (a / fibres).reshape(-1, 1)
    lo = np.arange(fibres)[None, :] * width  # depth of each fibre's lit-side edge from the lit face
    hi = lo + width
    ends = np.clip(l.reshape(-1, 1), lo, hi)  # the activated part of fibre f is [lo, ends]
    activated = ends - lo
    centre = a.reshape(-1, 1) / 2
    # Exact fibre integrals per unit section width (the width a cancels): whole fibres for the
    # stiffness terms, their activated parts for the free-strain terms (zeta = a/2 - depth).
    zeta = centre - (lo + hi) / 2
    A = np.repeat(width, fibres, axis=1).sum(1)
    S = (zeta * width).sum(1)
    I = ((zeta * zeta + width * width / 12) * width).sum(1)
    weight = activated if profile is None else activated * np.asarray(profile((lo + ends) / 2), dtype=np.float64)
    zeta_act = centre - (lo + ends) / 2
    e_free, g_free = eps_zz.reshape(-1, 1), tau_yz.reshape(-1, 1)
    system = np.stack([np.stack([A, -S], -1), np.stack([S, -I], -1)], -2)
    rhs = np.stack([(e_free * weight).sum(1), (e_free * weight * zeta_act).sum(1)], -1)
    e0, kappa = np.moveaxis(np.linalg.solve(system, rhs[..., None])[..., 0], -1, 0)
    gamma = (g_free * weight).sum(1) / A
    hh = h.reshape(-1)
    length = hh * (1 + e0)
    small = np.abs(kappa * length) < 1e-8
    arc = np.where(small, kappa * length**2 / 2, (1 - np.cos(kappa * length)) / np.where(small, 1.0, kappa))
    shape = h.shape
    return BalanceSolution(
        e0.reshape(shape),
        kappa.reshape(shape),
        gamma.reshape(shape),
        (gamma * hh).reshape(shape),
        (kappa * hh**2 / 2).reshape(shape),
        arc.reshape(shape),
    )


def tip_displacement(height, edge, depth, theta, eps_a, branch: str = "seeking", bending: str = "closed-form"):
    """Tip displacement y (um) along the shear direction: y1 + y2 (light seeking) or y1 - y2 (light
    avoiding). bending: "closed-form" (the supplement) or "balance" (:func:`bilayer_balance`)."""
    if branch not in ("seeking", "avoiding"):
        raise ValueError(f"branch must be 'seeking' or 'avoiding', got {branch!r}")
    y1 = shear_mode(height, edge, depth, theta, eps_a)
    y2 = _bending(height, edge, depth, theta, eps_a, bending)
    return y1 + y2 if branch == "seeking" else y1 - y2


def _bending(height, edge, depth, theta, eps_a, bending: str):
    if bending == "closed-form":
        return bending_mode(height, edge, depth, theta, eps_a)
    if bending == "balance":
        return bilayer_balance(height, edge, depth, theta, eps_a, fibres=400).y2
    raise ValueError(f"bending must be 'closed-form' or 'balance', got {bending!r}")


def photostationary_cis(intensity, excitation_per_intensity: float = 1e-4, tau: float = 120.0):
    """Photostationary cis fraction n_c = (I/I_s)/(1 + I/I_s), I_s = 1/(Gamma tau); intensity in
    mW/cm^2, excitation_per_intensity Gamma in 1/s per mW/cm^2, tau in s (inf: 1 wherever lit)."""
    rate = excitation_per_intensity * np.asarray(intensity, dtype=np.float64)
    relax = 0.0 if math.isinf(tau) else 1.0 / tau
    total = rate + relax
    return np.where(total > 0, rate / np.where(total > 0, total, 1.0), 0.0)


def free_contraction(cis_fraction, alpha_ratio: float = 0.175, beta: float = 1.0):
    """eps_a = alpha beta n_c / (2 mu) = alpha_ratio beta n_c / 2: the free contraction along the
    director of material at cis fraction n_c (Model 1 of docs/physics.md's free activated cube)."""
    return alpha_ratio * beta * np.asarray(cis_fraction, dtype=np.float64) / 2.0


def plot_depth_curves(
    path,
    eps_a: float,
    height: float = 150.0,
    edges=(15.0, 20.0, 25.0, 30.0, 40.0, 50.0),
    thetas=(0.0, 30.0, 45.0, 52.0, 55.0, 60.0, 75.0),
    theta: float = 55.0,
    edge: float = 30.0,
    max_depth: float = 10.0,
    bending: str = "closed-form",
    title: str = "",
) -> Path:
    """The study's curves: tip displacement y (um) versus penetration depth l_B (um), both branches,
    (left) for post edges ``edges`` at director angle ``theta``, (right) for angles ``thetas`` (deg)
    at edge ``edge``; height um, eps_a the free contraction. Writes a PNG and returns its path."""
    from matplotlib.figure import Figure

    depth = np.linspace(0.0, max_depth, 151)
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    left, right = fig.subplots(1, 2, sharey=True)
    for j, a in enumerate(edges):
        c = f"C{j % 10}"
        left.plot(
            depth,
            tip_displacement(height, a, depth, theta, eps_a, "seeking", bending),
            "-",
            color=c,
            label=f"a = {a:g} um",
        )
        left.plot(depth, tip_displacement(height, a, depth, theta, eps_a, "avoiding", bending), "--", color=c)
    for j, th in enumerate(thetas):
        c = f"C{j % 10}"
        right.plot(
            depth,
            tip_displacement(height, edge, depth, th, eps_a, "seeking", bending),
            "-",
            color=c,
            label=f"theta = {th:g} deg",
        )
        right.plot(depth, tip_displacement(height, edge, depth, th, eps_a, "avoiding", bending), "--", color=c)
    left.set_title(f"theta = {theta:g} deg, h = {height:g} um")
    right.set_title(f"a = {edge:g} um, h = {height:g} um")
    for ax in (left, right):
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_xlabel("penetration depth l_B (um)")
        ax.legend(fontsize="small", loc="best")
    left.set_ylabel("tip displacement y (um): solid seeking, dashed avoiding")
    fig.suptitle(title or f"Model 2 ({bending}), eps_a = {eps_a:.4g}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


class AnalyticEngine:
    """Model 2 on the posts of a scene: every square post on its own (no shadowing), each side face
    with its own layer, lit by the horizontal part of every light (irradiance I max(0, n . -d)).

    Per face f the cis fraction n_f gives eps_a,f (:func:`free_contraction`) and the tip moves by
    y1_f e_s + y2_f n_f (branch "auto": shear along e_s, bending towards that face) or by
    (y1_f +- y2_f) e_s (branch "seeking" / "avoiding", the printed 2-D model). The post is drawn as
    a straight tilted prism; the tip sinks by h - sqrt(h^2 - |y|^2) (fixed length).
    """

    model = "analytic"

    def __init__(self, scene, posts, lights, material):
        from lcewarp.scene import SceneError

        bad = [n for n, s in zip(posts.names, posts.shapes) if s != "square"]
        if bad:
            raise SceneError(
                f"simulation.model = 'analytic' is Model 2, for square posts; {', '.join(bad)} "
                "is not square (use model = 'discrete' or 'fem')"
            )
        r = scene.reduced
        self.scene, self.posts, self.lights, self.reduced = scene, posts, list(lights), r
        self.depth = float(r.penetration_depth or scene.material.beer_length)
        self.excitation = material.excitation_per_intensity
        self.tau = material_tau(scene, material)
        self.alpha_ratio, self.beta = material.alpha_ratio, material.beta
        d = posts.directors
        self.theta = np.degrees(np.arccos(np.clip(d[:, 2], -1.0, 1.0)))
        horizontal = np.linalg.norm(d[:, :2], axis=1)
        phi = np.radians(posts.phis)
        tilt = np.where(
            horizontal[:, None] > 1e-12,
            d[:, :2] / np.maximum(horizontal, 1e-300)[:, None],
            np.stack([np.cos(phi), np.sin(phi)], 1),
        )
        self.shear_direction = -tilt  # (P, 2)
        # cos of incidence on each face for each light (L, 4), and on the top face (L,).
        dirs = np.array([l.direction for l in self.lights]).reshape(-1, 3)
        self.face_cos = np.clip(-(dirs[:, None, :2] * FACE_NORMALS[None]).sum(-1), 0.0, None)
        self.top_cos = np.clip(-dirs[:, 2], 0.0, None)
        self.cis = np.zeros((len(posts), 4))
        self.mechanics = bool(getattr(scene.effects, "mechanics", True))
        self.time = 0.0
        self.surface = prism_surface(posts.centers, posts.sizes, posts.heights)
        relax = "effects.relaxation = false" if math.isinf(self.tau) else f"tau = {self.tau:.4g} s"
        self.effects = {
            "model": {
                "ran": True,
                "why": f"simulation.model = 'analytic' (Supplementary Model 2, {r.bending}, branch {r.branch})",
            },
            "mechanics": {
                "ran": self.mechanics,
                "why": "tips from the layers" if self.mechanics else "effects.mechanics = false: tips at rest",
            },
            "kinetics": {
                "ran": r.kinetics,
                "why": "reduced.kinetics" + ("" if r.kinetics else " = false: photostationary cis fraction"),
            },
            "relaxation": {"ran": not math.isinf(self.tau), "why": relax},
            "shadowing": {"ran": False, "why": "Model 2 treats every post on its own"},
        }

    def parameters(self) -> dict:
        """Resolved parameters: layer depth (um), model variants, Gamma (1/s per mW/cm^2), tau (s)."""
        return {
            "depth_um": self.depth,
            "bending": self.reduced.bending,
            "branch": self.reduced.branch,
            "kinetics": self.reduced.kinetics,
            "excitation_per_intensity": self.excitation,
            "tau_s": None if math.isinf(self.tau) else self.tau,
        }

    def extra_plots(self, h5_path) -> list:
        """The study's y versus l_B curves at this scene's photostationary eps_a (brightest face)."""
        E = max([float(self._irradiance(b)[0].max()) for l in self.lights for b in [0.0, *l.breakpoints()]] or [0.0])
        eps_a = float(free_contraction(photostationary_cis(E, self.excitation, self.tau), self.alpha_ratio, self.beta))
        if eps_a <= 0:
            return []
        path = Path(h5_path).with_name(Path(h5_path).stem + "-depth.png")
        p = self.posts
        return [
            plot_depth_curves(
                path,
                eps_a,
                height=float(p.heights[0]),
                theta=float(self.theta[0]),
                edge=float(p.sizes[0]),
                bending=self.reduced.bending,
                title=f"{self.scene.simulation.name}: Model 2, eps_a = {eps_a:.4g} ({E:.4g} mW/cm^2 on a face)",
            )
        ]

    def _irradiance(self, t: float):
        """(face irradiance (4,), top irradiance) in mW/cm^2 at time t (s)."""
        on = np.array([l.intensity * l.is_on(t) for l in self.lights], dtype=np.float64)
        return on @ self.face_cos if len(on) else np.zeros(4), float(on @ self.top_cos) if len(on) else 0.0

    def advance(self, t_end: float) -> None:
        """Advance the faces' cis fractions to t_end (s): exact exponentials between light switches."""
        if not self.reduced.kinetics:
            self.time = t_end
            self.cis[:] = photostationary_cis(self._irradiance(t_end)[0], self.excitation, self.tau)[None, :]
            return
        cuts = sorted({b for l in self.lights for b in l.breakpoints() if self.time < b < t_end} | {t_end})
        relax = 0.0 if math.isinf(self.tau) else 1.0 / self.tau
        for b in cuts:
            E = self._irradiance(0.5 * (self.time + b))[0]
            rate = self.excitation * E + relax
            eq = np.where(rate > 0, self.excitation * E / np.where(rate > 0, rate, 1.0), 0.0)
            self.cis = eq[None, :] + (self.cis - eq[None, :]) * np.exp(-rate * (b - self.time))[None, :]
            self.time = b

    def tips(self) -> np.ndarray:
        """(P, 3) um tip displacements from the faces' cis fractions."""
        p, r = self.posts, self.reduced
        if not self.mechanics:
            return np.zeros((len(p), 3))
        eps_a = free_contraction(self.cis, self.alpha_ratio, self.beta)  # (P, 4)
        h, a, th = p.heights[:, None], p.sizes[:, None], self.theta[:, None]
        y1 = shear_mode(h, a, self.depth, th, eps_a)
        y2 = _bending(h, a, self.depth, th, eps_a, r.bending)
        if r.branch == "auto":
            xy = y1.sum(1)[:, None] * self.shear_direction + y2 @ FACE_NORMALS
        else:
            xy = ((y1 + y2) if r.branch == "seeking" else (y1 - y2)).sum(1)[:, None] * self.shear_direction
        return with_sinking(xy, p.heights)

    def snapshot(self):
        """(tip (P, 3) um, twist (P,) deg, node positions (N, 3) um, node n_t (N,), node intensity (N,) mW/cm^2)."""
        tip = self.tips()
        s = self.surface
        E, top = self._irradiance(self.time)
        trans = np.ones(len(s.rest))
        intensity = np.zeros(len(s.rest))
        side = s.face >= 0
        trans[side] = 1.0 - self.cis[s.post[side], s.face[side]]
        intensity[side] = E[s.face[side]]
        intensity[s.face == -1] = top
        return tip, np.zeros(len(tip)), deform_tilted(s, tip, self.posts.heights), trans, intensity


def material_tau(scene, material) -> float:
    """Relaxation time tau (s) at the scene's temperature; inf with effects.relaxation = false."""
    if not getattr(scene.effects, "relaxation", True):
        return math.inf
    return material.relaxation_time(scene.simulation.temperature)


def with_sinking(xy: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """(P, 3) tip displacement of straight posts of fixed length: lateral xy (P, 2) um and the
    vertical drop sqrt(h^2 - |xy|^2) - h (um)."""
    r2 = np.minimum((xy * xy).sum(1), heights**2)
    return np.concatenate([xy, (np.sqrt(heights**2 - r2) - heights)[:, None]], axis=1)


@dataclass
class Surface:
    """Surface mesh of reduced-model posts: rest (N, 3) um, quads (B, 4) into rest, post of each
    node (N,) and quad (B,), and per node its side face (0..3 for prisms, -1 top, -2 bottom) or its
    angle (rad, cylinders; NaN on the caps' own nodes)."""

    rest: np.ndarray
    quads: np.ndarray
    post: np.ndarray
    quad_post: np.ndarray
    face: np.ndarray


def prism_surface(centers, sizes, heights) -> Surface:
    """Square prisms with separate nodes per face (so that each face has its own colour): per post
    4 side faces (4 nodes each), the top and the bottom (4 nodes each); quads outward, CCW seen
    from outside."""
    P = len(centers)
    corners = np.array([[1, -1], [1, 1], [-1, 1], [-1, -1]], dtype=np.float64) / 2  # CCW from above
    # Side faces in FACE_NORMALS order: (+x, -x, +y, -y), each from its CCW-seen-from-outside edge.
    edges = {0: (0, 1), 1: (2, 3), 2: (1, 2), 3: (3, 0)}
    half = sizes[:, None, None] * corners[None]  # (P, 4, 2)
    nodes, face = [], []
    for f in range(4):
        i, j = edges[f]
        for c, z in ((i, 0), (j, 0), (j, 1), (i, 1)):
            nodes.append((c, z))
            face.append(f)
    for z, tag in ((1, -1), (0, -2)):
        for c in range(4):
            nodes.append((c, z))
            face.append(tag)
    n = len(nodes)
    cidx = np.array([c for c, _ in nodes])
    zfrac = np.array([z for _, z in nodes], dtype=np.float64)
    xy = centers[:, None, :] + half[:, cidx, :]
    rest = np.concatenate([xy, (zfrac[None, :] * heights[:, None])[..., None]], axis=2).reshape(-1, 3)
    local = [[4 * f, 4 * f + 1, 4 * f + 2, 4 * f + 3] for f in range(4)] + [[16, 17, 18, 19], [23, 22, 21, 20]]
    quads = (np.array(local)[None] + n * np.arange(P)[:, None, None]).reshape(-1, 4)
    return Surface(rest, quads, np.repeat(np.arange(P), n), np.repeat(np.arange(P), 6), np.tile(np.array(face), P))


def deform_tilted(surface: Surface, tip: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Node positions (N, 3) um of straight tilted posts: a node at height z moves by z/h of the
    tip's lateral displacement, and heights scale by (h + tip_z)/h."""
    p = surface.post
    frac = surface.rest[:, 2] / heights[p]
    out = surface.rest.copy()
    out[:, :2] += frac[:, None] * tip[p, :2]
    out[:, 2] *= (heights[p] + tip[p, 2]) / heights[p]
    return out
