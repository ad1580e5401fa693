"""The reproduction: plan every chosen panel's runs (all scenes validated before any work), run
them one after the other on one device, then measure, judge and plot every panel and write the
report. Panels not chosen appear with what their complete results on disk give (else "not run"),
so that panels run one at a time build up one report."""

from __future__ import annotations

import datetime
import subprocess
from pathlib import Path

from lcewarp.reproduce import runs as run_plans
from lcewarp.reproduce.panel import MeasureError, ReproduceError
from lcewarp.reproduce.registry import PANELS, select
from lcewarp.reproduce.report import NOT_RUN, PanelReport, Report

REPO = Path(__file__).resolve().parents[2]
DEFAULT_OUT = Path("results/reproduce")
DEFAULT_REPORT = Path("docs/reproduction.md")


def default_scenes_dir() -> Path:
    """scenes/paper/ of the repository lcewarp runs from, else of the current directory."""
    here = REPO / "scenes" / "paper"
    return here if here.is_dir() else Path("scenes/paper")


def figure_dir(report: Path) -> Path:
    """Where the figures of a report go: beside it, in a folder of its name (docs/reproduction/)."""
    return report.with_suffix("")


def commit() -> str:
    """The lcewarp commit (short hash, "+ changes" when the tree differs from it), or "unknown"."""
    try:
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return head.stdout.strip() + (" + changes" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _device(device: str | None) -> str:
    from lcewarp.device import resolve_device

    try:
        return resolve_device(device or "auto")
    except ValueError as err:
        raise ReproduceError(f"--device: {err}") from None


def reproduce(
    panels=None,
    device: str | None = None,
    voxel: float | None = None,
    out_dir: str | Path = DEFAULT_OUT,
    report: str | Path | None = DEFAULT_REPORT,
    scenes_dir: str | Path | None = None,
    overrides=(),
    log=print,
    progress: bool = False,
) -> Report:
    """Run, measure, judge and plot the chosen panels (ids; None: every panel) and write the
    report (None: no report file; the figures then go to <out_dir>/figures).

    device: auto | cpu | cuda | cuda:N (default auto); voxel: um, overrides simulation.voxel of
    every run (results then go to <out_dir>/<voxel>um/); out_dir: the results; scenes_dir: the
    panel scene files (default scenes/paper/); overrides: ``--set``-style KEY=VALUE applied to
    every run (e.g. a shorter simulation.duration); log: where the one line per run goes.
    Raises ReproduceError (an unknown panel, a missing scene file, a bad device) and SceneError
    (a bad scene) before any run; Ctrl-C stops between frames, and the next call continues."""
    import warp as wp

    from lcewarp.device import device_summary

    chosen = select(panels)
    scenes_dir = Path(scenes_dir) if scenes_dir is not None else default_scenes_dir()
    if not scenes_dir.is_dir():
        raise ReproduceError(f"--scenes: {scenes_dir} is not a folder (the panels' scene files)")
    resolved = _device(device)
    out_dir = Path(out_dir)
    plans = {p.id: run_plans.plan_panel(p, scenes_dir, out_dir, voxel, overrides) for p in chosen}
    done = _execute(plans, resolved, progress, log)
    for panel in PANELS.values():
        if panel.id not in plans:
            done[panel.id] = _finished(panel, scenes_dir, out_dir, voxel, overrides)
    figures = figure_dir(Path(report)) if report is not None else out_dir / "figures"
    reports = [_panel_report(panel, done[panel.id], figures, voxel) for panel in PANELS.values()]
    result = Report(
        panels=reports,
        started=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        commit=commit(),
        warp_version=wp.__version__,
        device=device_summary(resolved),
        voxel=voxel,
        voxels=sorted({r.params["voxel"] for p in reports for r in p.runs}),
        scenes=_shown(scenes_dir),
        path=Path(report) if report is not None else None,
    )
    if report is not None:
        Path(report).parent.mkdir(parents=True, exist_ok=True)
        Path(report).write_text(result.markdown(), encoding="utf-8")
        log(f"report: {report}")
    return result


def _shown(path: Path) -> str:
    """A folder as the report names it: relative to the repository when inside it."""
    try:
        return Path(path).resolve().relative_to(REPO).as_posix()
    except ValueError:
        return str(Path(path).resolve())


def _execute(plans: dict, device: str, progress: bool, log) -> dict:
    """Panel id -> its PanelRuns, every planned run done in turn (one line each)."""
    total = sum(len(v) for v in plans.values())
    done, k = {}, 0
    for panel_id, planned in plans.items():
        done[panel_id] = []
        for plan in planned:
            k += 1
            run = run_plans.execute(plan, device, progress, log)
            done[panel_id].append(run)
            if run.result is None:
                log(f"[{k}/{total}] {panel_id}: {run.name}: {run.status}")
            else:
                wall, frames = run.result.wall_time, len(run.result.time)
                log(f"[{k}/{total}] {panel_id}: {run.name}: {run.status}, {wall:.1f} s wall, {frames} frames")
    return done


def _finished(panel, scenes_dir: Path, out_dir: Path, voxel, overrides) -> list | None:
    """The PanelRuns of a panel not chosen, if every one of its runs is complete on disk."""
    from lcewarp.scene import SceneError

    try:
        planned = run_plans.plan_panel(panel, scenes_dir, out_dir, voxel, overrides)
    except (ReproduceError, SceneError):
        return None
    runs = [run_plans.finished(p) for p in planned]
    return runs if runs and all(r is not None for r in runs) else None


def _panel_report(panel, runs: list | None, figures: Path, voxel: float | None) -> PanelReport:
    """Measures, criteria, verdict and figure of a panel's runs (or why there are none)."""
    if runs is None:
        command = f"lcewarp reproduce {panel.id}" + (f" --voxel {voxel:g}" if voxel else "")
        return PanelReport(panel, reason=f"no complete results on disk: `{command}` runs it")
    failed = [r for r in runs if r.result is None]
    if failed:
        return PanelReport(panel, runs, reason=f"run {failed[0].name} {failed[0].status}")
    try:
        measures = panel.measure(runs)
    except MeasureError as err:
        return PanelReport(panel, runs, reason=f"cannot be measured: {err}")
    checks = panel.checks(measures)
    verdict, reason = panel.verdict(measures)
    figure = panel.plot(runs, figures / f"{panel.id}.png")
    return PanelReport(panel, runs, measures, checks, verdict, reason, figure)


__all__ = ["DEFAULT_OUT", "DEFAULT_REPORT", "NOT_RUN", "default_scenes_dir", "reproduce"]
