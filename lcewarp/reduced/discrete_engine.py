"""The discrete array model (:mod:`lcewarp.reduced.discrete`) on the posts of a scene: its
surface of cylinders for the result file, the effects it ran, its resolved parameters and its
frames (see :class:`lcewarp.reduced.ReducedEngine`)."""

from __future__ import annotations

import numpy as np

from lcewarp.reduced.analytic import Surface, deform_tilted, material_tau
from lcewarp.reduced.discrete import DiscreteModel, gauss_tables


def cylinder_surface(centers, radii, heights, segments: int) -> Surface:
    """Cylinders as quads: per post a bottom and a top ring of `segments` nodes (node angle
    2 pi s / segments from +x, in Surface.face), the side quads and both caps split into quads;
    outward and counter-clockwise seen from outside."""
    P, S = len(centers), int(segments)
    ang = 2 * np.pi * np.arange(S) / S
    ring = np.stack([np.cos(ang), np.sin(ang)], 1)
    xy = centers[:, None, :] + radii[:, None, None] * ring[None]  # (P, S, 2)
    z = np.concatenate([np.zeros((P, S)), np.repeat(heights[:, None], S, 1)], 1)
    rest = np.concatenate([np.concatenate([xy, xy], 1), z[..., None]], 2).reshape(-1, 3)
    s = np.arange(S)
    side = np.stack([s, (s + 1) % S, S + (s + 1) % S, S + s], 1)
    k = np.arange(S // 2 - 1)
    top = S + np.stack([k, k + 1, S - 2 - k, S - 1 - k], 1)
    bottom = np.stack([S - 1 - k, S - 2 - k, k + 1, k], 1)
    local = np.concatenate([side, top, bottom])
    quads = (local[None] + 2 * S * np.arange(P)[:, None, None]).reshape(-1, 4)
    return Surface(
        rest,
        quads,
        np.repeat(np.arange(P), 2 * S),
        np.repeat(np.arange(P), len(local)),
        np.tile(np.concatenate([s, s]), P),
    )


class DiscreteEngine:
    """Model 3 on the posts of a scene (advance, snapshot, surface: see lcewarp.reduced.ReducedEngine)."""

    model = "discrete"

    def __init__(self, scene, posts, lights, material, device: str):
        from lcewarp.scene import SceneError

        r = scene.reduced
        self.scene, self.posts, self.lights, self.reduced = scene, posts, list(lights), r
        tau = material_tau(scene, material)
        try:
            self.model = DiscreteModel(
                posts,
                lights,
                material=material,
                tau=tau,
                l_shadow=r.l_shadow,
                depth=float(r.penetration_depth or scene.material.beer_length),
                delta_non=r.delta_non,
                disks=r.disks,
                cells=r.cells,
                p_light=r.p_light,
                k_x=r.k_x,
                k_y=r.k_y,
                response_time=r.resolved_response_time(),
                kinetics=r.kinetics,
                integrator=r.integrator,
                dt_max=scene.simulation.dt,
                rtol=r.rtol,
                atol=r.atol,
                lamp_angle=r.lamp_angle,
                shadowing=getattr(scene.effects, "shadowing", "auto") is not False,
                mechanics=getattr(scene.effects, "mechanics", True),
                device=device,
            )
        except ValueError as err:
            raise SceneError(f"reduced: {err}") from None
        self.surface = cylinder_surface(posts.centers, posts.sizes / 2, posts.heights, r.segments)

    @property
    def effects(self) -> dict:
        """What ran and why ({name: {"ran", "why"}}), with the step counts so far."""
        m = self.model
        tolerances = f", rtol {m.rtol:g}, atol {m.atol:g} um" if m.integrator == "adaptive" else ""
        return {
            "model": {"ran": True, "why": "simulation.model = 'discrete' (Supplementary Model 3)"},
            "mechanics": {
                "ran": m.mechanics,
                "why": "the tips follow the springs" if m.mechanics else "effects.mechanics = false: tips at rest",
            },
            "shadowing": {
                "ran": m.candidate_count > 0,
                "why": f"{m.candidate_count} candidate shadower pairs within L_shadow = {m.l_shadow:g} um"
                if m.shadowing
                else "effects.shadowing = false",
            },
            "kinetics": {
                "ran": m.kinetics,
                "why": "reduced.kinetics" + ("" if m.kinetics else " = false: photostationary activation"),
            },
            "relaxation": {
                "ran": m.relaxation > 0,
                "why": f"tau = {1 / m.relaxation:.4g} s" if m.relaxation > 0 else "effects.relaxation = false",
            },
            "integrator": {
                "ran": True,
                "why": f"{m.tableau.name}, dt <= {m.dt_max:g} s{tolerances}; {m.steps} steps, "
                f"{m.rejected} rejected, {m.evaluations} force evaluations",
            },
        }

    def parameters(self) -> dict:
        """Resolved parameters (units as in lcewarp/reduced/config.py); per-post ones as min/max."""
        m = self.model
        span = lambda v: [float(np.min(v)), float(np.max(v))]  # noqa: E731
        return {
            "l_shadow_um": m.l_shadow,
            "depth_um": m.depth,
            "delta_non_um": m.delta_non,
            "disks": m.disks,
            "cells": m.cells,
            "p_light_uN_um3": span(m.p_light),
            "k_x_uN_um": span(m.k_x),
            "k_y_uN_um": span(m.k_y),
            "response_time_s": m.response_time,
            "kinetics": m.kinetics,
            "integrator": m.tableau.name,
            "dt_max_s": m.dt_max,
            "lamps": m.lamps,
            "eta_active_um": span(m.eta_active) if len(m.posts) else [],
            "displacement_bound_um": m.displacement_bound,
        }

    def advance(self, t: float) -> None:
        self.model.advance(t)

    def snapshot(self):
        """(tip (P, 3) um, twist (P,) deg (0: no twist in this model), node positions (N, 3) um,
        node n_t (N,): 1 - the cis fraction of the cell each lit-side node faces, node irradiance (N,))."""
        m, s = self.model, self.surface
        tip = m.tips()
        cis, irr = m.cell_state()
        S = self.reduced.segments
        ang = 2 * np.pi * s.face / S
        normal = np.stack([np.cos(ang), np.sin(ang)], 1)
        node_cis = np.zeros(len(s.rest))
        node_irr = np.zeros(len(s.rest))
        edges = np.asarray(gauss_tables(m.cells)[4], dtype=np.float64)
        for lamp, members in enumerate(m.lamps):
            d = m.lamp_dir[lamp]
            facing = normal @ d < 0
            eta = (m.posts.sizes[s.post] / 2) * (normal @ np.array([-d[1], d[0]]))
            t = eta / np.maximum(m.eta_active[s.post], 1e-30)
            inside = facing & (np.abs(t) < 1) & (m.eta_active[s.post] > 0)
            g = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, m.cells - 1)
            node_cis += np.where(inside, cis[s.post, lamp, g], 0.0)
            node_irr += np.where(
                facing,
                np.where(inside, irr[s.post, lamp, g], m.power[members].sum() if m.power is not None else 0.0),
                0.0,
            )
        return (
            tip,
            np.zeros(len(tip)),
            deform_tilted(s, tip, m.posts.heights),
            1.0 - np.clip(node_cis, 0.0, 1.0),
            node_irr,
        )

    def extra_plots(self, h5_path) -> list:
        return []
