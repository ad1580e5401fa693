"""Fidelity tiers side by side: one scene with model = "analytic", "discrete" and "fem".

    lcewarp tiers scenes/default.toml                                   # all three, one plot
    lcewarp tiers scenes/reduced/fit-pair-45um.toml --models discrete fem
    lcewarp tiers scenes/reduced/fit-*.toml --models discrete fem --fit  # least-squares fit of Model 3

:func:`run_tiers` runs the scene once per model (``--set`` overrides apply to all), plots the tip
trajectories together with each model's wall time (``<out>/<name>-tiers.png``) and writes a JSON
summary (``<name>-tiers.json``: wall times, RMS tip distance to the FE run). A model that cannot run
the scene (Model 2 on a circular post) is skipped with its reason. FE runs are stored as
``<out>/<name>-fem.h5`` and reused while the scene is unchanged.

:func:`fit_discrete` fits free parameters of the discrete model (default L_shadow, P_light and
response_time; P_light and k enter only as their ratio, so k stays at its beam-theory default) to
FE runs: Levenberg-Marquardt on the logarithms of the parameters, forward-difference Jacobian,
residuals the (x, y) tip differences at the FE frames of every post of every scene (um).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MODELS = ("analytic", "discrete", "fem")
FIT_PARAMETERS = ("l_shadow", "p_light", "response_time")
LINE_STYLES = {"analytic": ":", "discrete": "--", "fem": "-"}


@dataclass
class Tiers:
    """Runs of one scene: results[model] (lcewarp.runner.Result), skipped[model] = reason,
    files written (plot, summary), the FE Result if any."""

    name: str
    results: dict
    skipped: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Wall time (s), frames and the RMS / largest lateral tip distance to the FE run (um)."""
        out = {"scene": self.name, "models": {}, "skipped": self.skipped}
        fem = self.results.get("fem")
        for model, r in self.results.items():
            row = {
                "wall_time_s": float(r.wall_time),
                "frames": int(len(r.time)),
                "device": str(r.device),
                "final_tip_um": np.round(r.tip[-1], 4).tolist() if len(r.time) else [],
            }
            if fem is not None and model != "fem":
                d = lateral_difference(r, fem)
                row["rms_to_fem_um"] = float(np.sqrt(np.mean(d**2)))
                row["max_to_fem_um"] = float(np.max(np.abs(d)))
            out["models"][model] = row
        return out


def lateral_difference(result, reference) -> np.ndarray:
    """(T, P, 2) um: result's lateral tips, interpolated to the reference's frame times, minus the
    reference's."""
    tip = np.stack(
        [
            np.stack([np.interp(reference.time, result.time, result.tip[:, p, c]) for c in range(2)], -1)
            for p in range(result.tip.shape[1])
        ],
        1,
    )
    return tip - reference.tip[:, :, :2]


def _variant(scene, model: str, overrides=()):
    """The scene for one model: same physics, its own name, no USD/XDMF/plots (the tiers plot instead)."""
    from lcewarp.scene import load_scene

    data = scene.model_dump(mode="json", exclude_none=True)
    name = scene.simulation.name
    return load_scene(
        data,
        [
            *overrides,
            f"simulation.model={model}",
            f"simulation.name={name}-{model}",
            "output.usd=false",
            "output.xdmf=false",
            "output.plots=false",
        ],
    )


def _stored_fem(path: Path, scene):
    """A complete FE result at path written for exactly this scene, as a Result; else None."""
    from lcewarp.record.hdf5 import read_result
    from lcewarp.runner import Result
    from lcewarp.scene import scene_to_toml

    if not path.is_file():
        return None
    try:
        data = read_result(path)
    except (OSError, KeyError, ValueError):
        return None
    if str(data["attrs"].get("scene", "")) != scene_to_toml(scene) or not data["status/complete"][0]:
        return None
    names = [v.decode() if isinstance(v, bytes) else str(v) for v in data["structure_names"]]
    return Result(
        name=scene.simulation.name,
        time=data["time"],
        tip=data["tip"],
        twist=data["twist"],
        structure_names=names,
        rest_centers=data["rest_centers"],
        effects=data["effects"],
        files={"h5": path},
        wall_time=float(data["status/wall_time"][0]),
        complete=True,
        device=str(data["attrs"].get("device", "")),
    )


def run_tiers(
    scene, models=MODELS, overrides=(), out_dir="results", device=None, reuse: bool = True, plot: bool = True
) -> Tiers:
    """Run `scene` (path, dict or Scene) with each of `models`; plot and summarise (module docstring)."""
    import lcewarp
    from lcewarp.scene import Scene, SceneError, load_scene

    base = scene if isinstance(scene, Scene) else load_scene(scene, list(overrides))
    out_dir = Path(out_dir)
    tiers = Tiers(base.simulation.name, {})
    for model in models:
        try:
            variant = _variant(base, model, overrides if isinstance(scene, Scene) else ())
            if model == "fem":
                stored = _stored_fem(out_dir / f"{variant.simulation.name}.h5", variant) if reuse else None
                tiers.results[model] = stored or lcewarp.run(
                    variant, device=device, out_dir=out_dir, write_files=True, overwrite=True
                )
            else:
                tiers.results[model] = lcewarp.run(variant, device=device, write_files=False)
        except SceneError as err:
            tiers.skipped[model] = str(err).splitlines()[0]
    if plot and tiers.results:
        out_dir.mkdir(parents=True, exist_ok=True)
        tiers.files["plot"] = plot_tiers(tiers, out_dir / f"{tiers.name}-tiers.png")
        path = out_dir / f"{tiers.name}-tiers.json"
        path.write_text(json.dumps(tiers.summary(), indent=2))
        tiers.files["summary"] = path
    return tiers


def plot_tiers(tiers: Tiers, path, max_posts: int = 4) -> Path:
    """Tip x and y (um) versus time (s) and the top view, one colour per post, one line style per
    model (solid FE, dashed discrete, dotted analytic), wall times in the legend."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4.4), layout="constrained")
    ax_x, ax_y, ax_top = fig.subplots(1, 3)
    for model, r in tiers.results.items():
        P = min(r.tip.shape[1], max_posts)
        for p in range(P):
            colour = f"C{p % 10}"
            label = f"{model} ({r.wall_time:.3g} s wall)" if p == 0 else None
            style = LINE_STYLES.get(model, "-")
            ax_x.plot(r.time, r.tip[:, p, 0], style, color=colour, label=label)
            ax_y.plot(r.time, r.tip[:, p, 1], style, color=colour)
            ax_top.plot(
                r.tip[:, p, 0],
                r.tip[:, p, 1],
                style,
                color=colour,
                label=(r.structure_names[p] if model == next(iter(tiers.results)) else None),
            )
    ax_x.set(xlabel="time (s)", ylabel="tip x (um)", title="tip x")
    ax_y.set(xlabel="time (s)", ylabel="tip y (um)", title="tip y")
    ax_top.set(xlabel="tip x (um)", ylabel="tip y (um)", title="top view")
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_x.legend(fontsize="small", loc="best")
    ax_top.legend(fontsize="small", loc="best")
    skipped = "; ".join(f"{m} skipped" for m in tiers.skipped)
    fig.suptitle(
        f"{tiers.name}: fidelity tiers (solid FE, dashed discrete, dotted analytic)"
        + (f" - {skipped}" if skipped else "")
    )
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


@dataclass
class FitResult:
    """Fitted values (units as in lcewarp/reduced/config.py), rms tip residual (um) before and after,
    per scene, and the work done."""

    parameters: dict
    rms_um: float
    initial: dict
    initial_rms_um: float
    per_scene_rms_um: dict
    iterations: int
    evaluations: int
    wall_time_s: float

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _discrete_defaults(scene) -> dict:
    """The discrete model's resolved values of the fit parameters for a scene."""
    from lcewarp.material import Material
    from lcewarp.reduced import scene_posts
    from lcewarp.reduced.discrete import beam_defaults

    posts = scene_posts(scene)
    thetas = np.degrees(np.arccos(np.clip(np.abs(posts.directors[:, 2]), 0.0, 1.0)))
    p_light, _ = beam_defaults(posts.sizes, posts.heights, thetas, Material.from_section(scene.material))
    r = scene.reduced
    return {
        "l_shadow": r.l_shadow,
        "p_light": float(r.p_light if r.p_light is not None else np.mean(p_light)),
        "response_time": r.resolved_response_time(),
        "delta_non": r.delta_non,
        "k_x": r.k_x,
        "k_y": r.k_y,
    }


def fit_discrete(
    references,
    parameters=FIT_PARAMETERS,
    start: dict | None = None,
    max_iterations: int = 15,
    device: str | None = "cpu",
) -> FitResult:
    """Least-squares fit of discrete-model parameters to reference runs.

    references: list of (scene, reference Result) - typically the FE runs of pairs and strings (the
    scene is run with model = "discrete"; the residuals are its lateral tips minus the reference's at
    the reference's frames, um). parameters: names of positive [reduced] fields. start: initial
    values (default: the first scene's resolved defaults). Returns a :class:`FitResult`.
    """
    import lcewarp
    from lcewarp.scene import load_scene

    started = time.perf_counter()
    names = list(parameters)
    defaults = _discrete_defaults(references[0][0])
    x0 = {n: float((start or {}).get(n, defaults[n])) for n in names}
    if any(not v > 0 for v in x0.values()):
        raise ValueError(f"fit parameters must start positive, got {x0}")
    evaluations = 0

    def residuals(log_x):
        nonlocal evaluations
        values = dict(zip(names, np.exp(log_x)))
        out = []
        for scene, reference in references:
            overrides = ['simulation.model="discrete"', "output.usd=false", "output.xdmf=false", "output.plots=false"]
            overrides += [f"reduced.{n}={float(v)!r}" for n, v in values.items()]
            variant = load_scene(scene.model_dump(mode="json", exclude_none=True), overrides)
            out.append(lateral_difference(lcewarp.run(variant, device=device, write_files=False), reference).ravel())
        evaluations += 1
        return np.concatenate(out)

    def rms(r):
        return float(np.sqrt(np.mean(r * r)))

    x = np.log(np.array([x0[n] for n in names]))
    r = residuals(x)
    initial_rms = rms(r)
    damping, iterations, step = 1e-2, 0, 0.02
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (the count is reported after the loop)
        # Forward differences in log-parameters (2 %: above the float32 model's noise, below its scales).
        J = np.stack([(residuals(x + step * np.eye(len(x))[i]) - r) / step for i in range(len(x))], 1)
        g, H = J.T @ r, J.T @ J
        improved = False
        while damping < 1e8:
            delta = np.linalg.solve(H + damping * np.diag(np.diag(H) + 1e-12), -g)
            trial = residuals(x + delta)
            if rms(trial) < rms(r):
                gain = 1 - rms(trial) / rms(r)
                x, r, damping, improved = x + delta, trial, max(damping / 3, 1e-6), True
                break
            damping *= 4
        if not improved or gain < 1e-4 or np.max(np.abs(delta)) < 1e-4:
            break
    per_scene, offset = {}, 0
    for scene, reference in references:
        n = reference.tip[:, :, :2].size
        per_scene[scene.simulation.name] = rms(r[offset : offset + n])
        offset += n
    return FitResult(
        dict(zip(names, np.exp(x).tolist())),
        rms(r),
        x0,
        initial_rms,
        per_scene,
        iterations,
        evaluations,
        time.perf_counter() - started,
    )
