"""Warp kernels of the discrete array model (Supplementary Model 3), float32 throughout; lcewarp/reduced/
discrete.py (DiscreteArrayModel) launches them.

Posts are straight cylinders (radius R_k, height h_k, base centre c_k) whose tip is displaced by
u_k (um, horizontal). Each post is a stack of N disks; disk i (0..N-2: the top disk has weight 0)
sits at height z_i = (i + 1/2) h_k / N with its centre at c_k + (z_i / h_k) u_k and enters the tip
force with weight (N - i - 1) / N^2 (the supplement: F_total = (1/N) sum_i (N - i - 1)/N F_i).

Light: per lamp (a group of nearly parallel lights) the lit crescent is taken in the lamp's
horizontal frame, xi along the propagation direction l, eta along n = (-l_y, l_x). A ray at lateral
offset eta enters the disk at xi_in = -sqrt(R^2 - eta^2) and activates the chord
[xi_in, xi_in + l_B] minus the non-responsive outer ring (radius > R - delta_non). Activated
material at cis fraction n_c pulls with a force density P_light n_c (uN/um^3): the disk's force
is F = P_light int n_c (xi, eta) dS (the first moment of the activated area, towards the lit side).

Shadows: post j's shadow is the triangle of base 2 R_j (at j's axis) and length L_shadow behind
it; at the centre of a disk of post k a distance xi behind j (0 < xi < L_shadow) it covers the
lateral interval eta_j +- R_j (1 - xi / L_shadow), eta_j the lateral offset of j's axis. Light
descending at elevation e rises towards the source: j only shadows where the ray passes below its
top (z + xi tan e < h_j), at j's axis at that height. Candidates j for each post and light come
from the host (rest positions plus a bound on the displacements).

Every disk is swept in two halves, each from its outer edge (eta = -+eta_active) to the axis, in
t = s eta (s = +1, -1), through the breakpoints of all shadow intervals: the pieces between
breakpoints have constant irradiance, integrated with a fixed Gauss rule. Sweeping both halves
outside-in makes a mirrored layout give bitwise mirrored forces, and the forces are smooth in the
positions while no shadow edge crosses the edge of the activated range.

Units: um, s, uN, mW/cm^2 (irradiance on a vertical surface: I cos e).
"""

import warp as wp

# Shadows stored per disk and lamp (more fall back to recomputing them on the fly).
MAX_SHADOWS = wp.constant(16)
shadow_bounds = wp.types.vector(length=16, dtype=wp.float32)
shadow_lights = wp.types.vector(length=16, dtype=wp.int32)


@wp.struct
class Posts:
    """Per post k: rest base centre (um), radius R and height h (um), eta_active: half-width of the
    activated lateral range (um), inner: R - delta_non (um), p_light: P_light (uN/um^3 per unit
    cis fraction), k_x, k_y (uN/um)."""

    rest: wp.array(dtype=wp.vec2)
    radius: wp.array(dtype=wp.float32)
    height: wp.array(dtype=wp.float32)
    eta_active: wp.array(dtype=wp.float32)
    inner: wp.array(dtype=wp.float32)
    p_light: wp.array(dtype=wp.float32)
    k_x: wp.array(dtype=wp.float32)
    k_y: wp.array(dtype=wp.float32)


@wp.struct
class Optics:
    """Lights and shadows. light_dir: horizontal unit propagation direction per light; light_tan:
    tan of its elevation below the horizon; light_power: irradiance I cos(e) while on, 0 while off
    (mW/cm^2); lamps: lamp_light[lamp_start[m]:lamp_start[m+1]] are lamp m's lights, lamp_dir its
    frame; cand_index[cand_start[l, k]:cand_start[l, k+1]]: posts that may shadow post k in light l.
    l_shadow, depth l_B (um); excitation Gamma (1/s per mW/cm^2), relaxation 1/tau (1/s); disks N."""

    light_dir: wp.array(dtype=wp.vec2)
    light_tan: wp.array(dtype=wp.float32)
    light_power: wp.array(dtype=wp.float32)
    lamp_start: wp.array(dtype=wp.int32)
    lamp_light: wp.array(dtype=wp.int32)
    lamp_dir: wp.array(dtype=wp.vec2)
    cand_start: wp.array2d(dtype=wp.int32)
    cand_index: wp.array(dtype=wp.int32)
    l_shadow: wp.float32
    depth: wp.float32
    excitation: wp.float32
    relaxation: wp.float32
    disks: wp.int32


@wp.struct
class Quadrature:
    """piece_x, piece_w: the positive half of a symmetric Gauss-Legendre rule on [-1, 1] (the rule
    for each lit piece); cell_x, cell_w (G,) a symmetric G-point rule and cell_edge (G+1,) the cell
    boundaries (cumulative weights, cell_edge[G/2] = 0), all on [-1, 1], scaled by eta_active;
    halves = 2."""

    piece_x: wp.array(dtype=wp.float32)
    piece_w: wp.array(dtype=wp.float32)
    cell_x: wp.array(dtype=wp.float32)
    cell_w: wp.array(dtype=wp.float32)
    cell_edge: wp.array(dtype=wp.float32)
    # 2: the two halves of each disk. A runtime count, so that the compiler cannot specialise the
    # halves' code (s = +1, -1 folded in) and fuse multiply-adds differently in each: both halves
    # run the same instructions, which keeps mirrored layouts bitwise mirrored on GPUs too.
    halves: wp.int32


@wp.func
def chord_moments(eta: wp.float32, radius: wp.float32, inner: wp.float32, depth: wp.float32) -> wp.vec2:
    """(length, first moment along xi) of the activated chord at lateral offset eta (um): within
    `depth` of the lit surface along the ray and inside the responsive core of radius `inner`."""
    e2 = eta * eta
    entry = -wp.sqrt(wp.max(radius * radius - e2, 0.0))
    core = wp.sqrt(wp.max(inner * inner - e2, 0.0))
    lo = wp.max(entry, -core)
    hi = wp.min(entry + depth, core)
    if hi <= lo:
        return wp.vec2(0.0, 0.0)
    return wp.vec2(hi - lo, 0.5 * (hi - lo) * (hi + lo))


@wp.func
def disk_height(posts: Posts, optics: Optics, k: int, i: int) -> wp.float32:
    return (wp.float32(i) + 0.5) * posts.height[k] / wp.float32(optics.disks)


@wp.func
def shadow_interval(
    posts: Posts, optics: Optics, tip: wp.array(dtype=wp.vec2), j: int, light: int, z: wp.float32, pk: wp.vec2
) -> wp.vec3:
    """(eta_lo, eta_hi, 1) of post j's shadow across the disk centred at pk (height z), in the
    light's lateral coordinate relative to pk; (0, 0, 0) where j casts none there."""
    d = optics.light_dir[light]
    hj = posts.height[j]
    pj = posts.rest[j] + tip[j] * (wp.min(z, hj) / hj)
    xi = (pk[0] - pj[0]) * d[0] + (pk[1] - pj[1]) * d[1]
    if xi <= 0.0 or xi >= optics.l_shadow:
        return wp.vec3(0.0, 0.0, 0.0)
    rise = optics.light_tan[light]
    zs = z + xi * rise
    if zs >= hj:
        return wp.vec3(0.0, 0.0, 0.0)
    if rise > 0.0:
        # The ray reaches j higher up, where j's axis is displaced further.
        pj = posts.rest[j] + tip[j] * (zs / hj)
        xi = (pk[0] - pj[0]) * d[0] + (pk[1] - pj[1]) * d[1]
        if xi <= 0.0 or xi >= optics.l_shadow:
            return wp.vec3(0.0, 0.0, 0.0)
    half = posts.radius[j] * (1.0 - xi / optics.l_shadow)
    centre = (pj[0] - pk[0]) * (-d[1]) + (pj[1] - pk[1]) * d[0]
    return wp.vec3(centre - half, centre + half, 1.0)


@wp.func
def next_breakpoint(
    posts: Posts,
    optics: Optics,
    tip: wp.array(dtype=wp.vec2),
    k: int,
    lamp: int,
    z: wp.float32,
    pk: wp.vec2,
    s: wp.float32,
    cur: wp.float32,
) -> wp.float32:
    """Smallest shadow edge t = s eta above cur, capped at 0 (the axis)."""
    best = wp.float32(0.0)
    for m in range(optics.lamp_start[lamp], optics.lamp_start[lamp + 1]):
        light = optics.lamp_light[m]
        for c in range(optics.cand_start[light, k], optics.cand_start[light, k + 1]):
            iv = shadow_interval(posts, optics, tip, optics.cand_index[c], light, z, pk)
            if iv[2] > 0.0:
                a = s * iv[0]
                b = s * iv[1]
                if a > cur and a < best:
                    best = a
                if b > cur and b < best:
                    best = b
    return best


@wp.func
def irradiance_at(
    posts: Posts,
    optics: Optics,
    tip: wp.array(dtype=wp.vec2),
    k: int,
    lamp: int,
    z: wp.float32,
    pk: wp.vec2,
    eta: wp.float32,
) -> wp.float32:
    """Irradiance (mW/cm^2) of the lamp's lights reaching lateral offset eta of the disk."""
    total = wp.float32(0.0)
    for m in range(optics.lamp_start[lamp], optics.lamp_start[lamp + 1]):
        light = optics.lamp_light[m]
        lit = wp.float32(1.0)
        for c in range(optics.cand_start[light, k], optics.cand_start[light, k + 1]):
            iv = shadow_interval(posts, optics, tip, optics.cand_index[c], light, z, pk)
            if iv[2] > 0.0 and iv[0] < eta and eta < iv[1]:
                lit = 0.0
                break
        total += lit * optics.light_power[light]
    return total


@wp.func
def gather_shadows(
    posts: Posts,
    optics: Optics,
    tip: wp.array(dtype=wp.vec2),
    k: int,
    lamp: int,
    z: wp.float32,
    pk: wp.vec2,
    eta1: wp.float32,
):
    """The shadow intervals of the lamp's lights that reach into the activated width (-eta1, eta1)
    of the disk: (lo, hi, light, count); count = MAX_SHADOWS + 1 flags more than fit."""
    lo = shadow_bounds()
    hi = shadow_bounds()
    who = shadow_lights()
    n = int(0)
    for m in range(optics.lamp_start[lamp], optics.lamp_start[lamp + 1]):
        light = optics.lamp_light[m]
        for c in range(optics.cand_start[light, k], optics.cand_start[light, k + 1]):
            iv = shadow_interval(posts, optics, tip, optics.cand_index[c], light, z, pk)
            if iv[2] > 0.0 and iv[1] > -eta1 and iv[0] < eta1:
                if n < MAX_SHADOWS:
                    lo[n] = iv[0]
                    hi[n] = iv[1]
                    who[n] = light
                    n += 1
                else:
                    n = MAX_SHADOWS + 1
    return lo, hi, who, n


@wp.func
def stored_breakpoint(lo: shadow_bounds, hi: shadow_bounds, n: int, s: wp.float32, cur: wp.float32) -> wp.float32:
    """next_breakpoint over stored intervals."""
    best = wp.float32(0.0)
    for q in range(n):
        a = s * lo[q]
        b = s * hi[q]
        if a > cur and a < best:
            best = a
        if b > cur and b < best:
            best = b
    return best


@wp.func
def stored_irradiance(
    optics: Optics, lamp: int, lo: shadow_bounds, hi: shadow_bounds, who: shadow_lights, n: int, eta: wp.float32
) -> wp.float32:
    """irradiance_at over stored intervals."""
    total = wp.float32(0.0)
    for m in range(optics.lamp_start[lamp], optics.lamp_start[lamp + 1]):
        light = optics.lamp_light[m]
        lit = wp.float32(1.0)
        for q in range(n):
            if who[q] == light and lo[q] < eta and eta < hi[q]:
                lit = 0.0
                break
        total += lit * optics.light_power[light]
    return total


@wp.func
def sweep_step(
    posts: Posts,
    optics: Optics,
    tip: wp.array(dtype=wp.vec2),
    k: int,
    lamp: int,
    z: wp.float32,
    pk: wp.vec2,
    lo: shadow_bounds,
    hi: shadow_bounds,
    who: shadow_lights,
    n: int,
    s: wp.float32,
    cur: wp.float32,
) -> wp.vec2:
    """(end of the piece starting at t = cur, its irradiance): from the stored shadows, or on the fly
    when they did not fit."""
    nxt = wp.float32(0.0)
    power = wp.float32(0.0)
    if n <= MAX_SHADOWS:
        nxt = stored_breakpoint(lo, hi, n, s, cur)
        power = stored_irradiance(optics, lamp, lo, hi, who, n, s * (0.5 * (cur + nxt)))
    else:
        nxt = next_breakpoint(posts, optics, tip, k, lamp, z, pk, s, cur)
        power = irradiance_at(posts, optics, tip, k, lamp, z, pk, s * (0.5 * (cur + nxt)))
    return wp.vec2(nxt, power)


@wp.func
def piece_moments(
    quad: Quadrature,
    t0: wp.float32,
    t1: wp.float32,
    s: wp.float32,
    radius: wp.float32,
    inner: wp.float32,
    depth: wp.float32,
) -> wp.vec2:
    """Gauss integral over t in [t0, t1] (eta = s t) of the chord's (first moment along xi,
    eta x length): the piece's contribution to int (xi, eta) dS, um^3."""
    half = 0.5 * (t1 - t0)
    mid = 0.5 * (t0 + t1)
    fx = wp.float32(0.0)
    fy = wp.float32(0.0)
    for q in range(quad.piece_x.shape[0]):
        w = quad.piece_w[q]
        e1 = s * (mid - half * quad.piece_x[q])
        e2 = s * (mid + half * quad.piece_x[q])
        g1 = chord_moments(e1, radius, inner, depth)
        g2 = chord_moments(e2, radius, inner, depth)
        fx += w * (g1[1] + g2[1])
        fy += w * (e1 * g1[0] + e2 * g2[0])
    return wp.vec2(fx * half, fy * half)


@wp.func
def to_plane(f: wp.vec2, l: wp.vec2) -> wp.vec2:
    """Light-frame (xi, eta) components to (x, y): f_xi l + f_eta n, n = (-l_y, l_x)."""
    return wp.vec2(f[0] * l[0] + f[1] * (-l[1]), f[0] * l[1] + f[1] * l[0])


@wp.kernel(enable_backward=False)
def disk_forces_photostationary(
    # Model:
    posts: Posts,
    optics: Optics,
    quad: Quadrature,
    # State in:
    tip: wp.array(dtype=wp.vec2),
    # Out:
    out: wp.array3d(dtype=wp.vec2),
):
    """Weighted force (uN) of disk i of post k from lamp m, with the lit material at its
    photostationary cis fraction n_c = Gamma E / (Gamma E + 1/tau) for the irradiance E reaching it."""
    k, i, lamp = wp.tid()
    z = disk_height(posts, optics, k, i)
    pk = posts.rest[k] + tip[k] * (z / posts.height[k])
    eta1 = posts.eta_active[k]
    radius = posts.radius[k]
    inner = posts.inner[k]
    lo, hi, who, n = gather_shadows(posts, optics, tip, k, lamp, z, pk, eta1)
    total = wp.vec2(0.0, 0.0)
    for half in range(quad.halves):
        s = wp.float32(1 - 2 * half)
        part = wp.vec2(0.0, 0.0)  # each half on its own, then added: mirror-exact
        cur = -eta1
        while cur < 0.0:
            step = sweep_step(posts, optics, tip, k, lamp, z, pk, lo, hi, who, n, s, cur)
            nxt = step[0]
            power = step[1]
            if power > 0.0:
                rate = optics.excitation * power
                cis = rate / (rate + optics.relaxation)
                part += cis * piece_moments(quad, cur, nxt, s, radius, inner, optics.depth)
            cur = nxt
        total += part
    n = optics.disks
    weight = wp.float32(n - i - 1) / wp.float32(n * n)
    out[k, i, lamp] = (posts.p_light[k] * weight) * to_plane(total, optics.lamp_dir[lamp])


@wp.kernel(enable_backward=False)
def cell_irradiance(
    # Model:
    posts: Posts,
    optics: Optics,
    quad: Quadrature,
    # State in:
    tip: wp.array(dtype=wp.vec2),
    # Out:
    out: wp.array4d(dtype=wp.float32),
):
    """Mean irradiance (mW/cm^2) over each Gauss cell of disk i of post k from lamp m."""
    k, i, lamp = wp.tid()
    z = disk_height(posts, optics, k, i)
    pk = posts.rest[k] + tip[k] * (z / posts.height[k])
    eta1 = posts.eta_active[k]
    cells = quad.cell_x.shape[0]
    for g in range(cells):
        out[k, i, lamp, g] = 0.0
    lo, hi, who, n = gather_shadows(posts, optics, tip, k, lamp, z, pk, eta1)
    for half in range(quad.halves):
        s = wp.float32(1 - 2 * half)
        cur = -eta1
        while cur < 0.0:
            step = sweep_step(posts, optics, tip, k, lamp, z, pk, lo, hi, who, n, s, cur)
            nxt = step[0]
            power = step[1]
            if power > 0.0:
                for c in range(cells // 2):
                    left = eta1 * quad.cell_edge[c]
                    right = eta1 * quad.cell_edge[c + 1]
                    overlap = wp.min(nxt, right) - wp.max(cur, left)
                    if overlap > 0.0:
                        g = c
                        if half == 1:
                            g = cells - 1 - c
                        out[k, i, lamp, g] += power * overlap / (right - left)
            cur = nxt


@wp.kernel(enable_backward=False)
def advance_cis(
    # State in:
    cis: wp.array4d(dtype=wp.float32),
    # In:
    irradiance: wp.array4d(dtype=wp.float32),
    excitation: wp.float32,
    relaxation: wp.float32,
    dt: wp.float32,
    # State out:
    out: wp.array4d(dtype=wp.float32),
):
    """Exact cis fraction after dt (s) of dn/dt = Gamma E (1 - n) - n / tau, E held over the step."""
    k, i, lamp, g = wp.tid()
    rate = excitation * irradiance[k, i, lamp, g] + relaxation
    n = cis[k, i, lamp, g]
    if rate > 0.0:
        eq = excitation * irradiance[k, i, lamp, g] / rate
        n = eq + (n - eq) * wp.exp(-rate * dt)
    out[k, i, lamp, g] = n


@wp.kernel(enable_backward=False)
def disk_forces_cis(
    # Model:
    posts: Posts,
    optics: Optics,
    quad: Quadrature,
    # State in:
    cis: wp.array4d(dtype=wp.float32),
    # Out:
    out: wp.array3d(dtype=wp.vec2),
):
    """Weighted force (uN) of disk i of post k from lamp m, from the cis fractions of its cells
    (the G-point Gauss rule over the activated width, each half summed outside-in)."""
    k, i, lamp = wp.tid()
    eta1 = posts.eta_active[k]
    radius = posts.radius[k]
    inner = posts.inner[k]
    cells = quad.cell_x.shape[0]
    total = wp.vec2(0.0, 0.0)
    for half in range(quad.halves):
        part = wp.vec2(0.0, 0.0)
        for c in range(cells // 2):
            g = c
            if half == 1:
                g = cells - 1 - c
            eta = eta1 * quad.cell_x[g]
            chord = chord_moments(eta, radius, inner, optics.depth)
            w = quad.cell_w[g] * cis[k, i, lamp, g]
            part += wp.vec2(w * chord[1], w * eta * chord[0])
        total += part
    n = optics.disks
    weight = wp.float32(n - i - 1) / wp.float32(n * n)
    out[k, i, lamp] = (posts.p_light[k] * weight * eta1) * to_plane(total, optics.lamp_dir[lamp])


@wp.kernel(enable_backward=False)
def tip_rates(
    # Model:
    posts: Posts,
    # State in:
    tip: wp.array(dtype=wp.vec2),
    # In:
    disk_force: wp.array3d(dtype=wp.vec2),
    response_rate: wp.float32,
    stage: int,
    # Out:
    rates: wp.array2d(dtype=wp.vec2),
    force: wp.array(dtype=wp.vec2),
):
    """Total tip force F_k (uN, disks summed in order) and du/dt = (F/k - u) / t_r (um/s) at `tip`."""
    k = wp.tid()
    f = wp.vec2(0.0, 0.0)
    for i in range(disk_force.shape[1]):
        for lamp in range(disk_force.shape[2]):
            f += disk_force[k, i, lamp]
    force[k] = f
    u = tip[k]
    rates[stage, k] = wp.vec2(
        (f[0] / posts.k_x[k] - u[0]) * response_rate, (f[1] / posts.k_y[k] - u[1]) * response_rate
    )


@wp.kernel(enable_backward=False)
def rk_combine(
    # State in:
    tip: wp.array(dtype=wp.vec2),
    # In:
    rates: wp.array2d(dtype=wp.vec2),
    coefficients: wp.array2d(dtype=wp.float32),
    row: int,
    count: int,
    dt: wp.float32,
    # Out:
    out: wp.array(dtype=wp.vec2),
):
    """out = tip + dt sum_{j < count} coefficients[row, j] rates[j] (a Runge-Kutta stage or update)."""
    k = wp.tid()
    acc = wp.vec2(0.0, 0.0)
    for j in range(count):
        acc += coefficients[row, j] * rates[j, k]
    out[k] = tip[k] + dt * acc


@wp.kernel(enable_backward=False)
def rk_error(
    # State in:
    tip: wp.array(dtype=wp.vec2),
    # In:
    tip_new: wp.array(dtype=wp.vec2),
    rates: wp.array2d(dtype=wp.vec2),
    coefficients: wp.array2d(dtype=wp.float32),
    row: int,
    count: int,
    dt: wp.float32,
    rtol: wp.float32,
    atol: wp.float32,
    # Out:
    err: wp.array(dtype=wp.float32),
):
    """Largest scaled local error |dt sum e_j rates_j| / (atol + rtol |u|) of the embedded pair."""
    k = wp.tid()
    acc = wp.vec2(0.0, 0.0)
    for j in range(count):
        acc += coefficients[row, j] * rates[j, k]
    e = dt * acc
    a = tip[k]
    b = tip_new[k]
    sx = atol + rtol * wp.max(wp.abs(a[0]), wp.abs(b[0]))
    sy = atol + rtol * wp.max(wp.abs(a[1]), wp.abs(b[1]))
    wp.atomic_max(err, 0, wp.max(wp.abs(e[0]) / sx, wp.abs(e[1]) / sy))
