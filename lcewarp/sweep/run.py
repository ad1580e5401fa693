"""Running a sweep (the client): every unfinished run submitted to the cluster, finished runs
reused, and the summary written, also when Ctrl-C stops the sweep."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lcewarp.sweep.cluster import cluster_client
from lcewarp.sweep.expansion import Sweep, load_sweep
from lcewarp.sweep.results import disk_state, read_trajectory
from lcewarp.sweep.retries import execute
from lcewarp.sweep.spec import SweepError
from lcewarp.sweep.summary import summary_rows, write_summary


@dataclass
class SweepResult:
    """What a sweep did. statuses: run name -> "ran" | "reused" | "failed" | "interrupted";
    errors: run name -> error messages of its attempts; attempts: run name -> tasks submitted for it;
    rows: the summary table (one row per run and structure; "resumed": continued from an
    interrupted run's last frame); files: "csv", "h5", "plot" paths; submitted: tasks submitted."""

    sweep: Sweep
    statuses: dict
    errors: dict
    attempts: dict
    rows: list
    files: dict
    submitted: int

    @property
    def failed(self) -> list:
        return [n for n, s in self.statuses.items() if s in ("failed", "interrupted")]


def run_sweep(
    sweep: Sweep | str | Path,
    out_dir: str | Path | None = None,
    scheduler: str | None = None,
    client=None,
    workers: int | None = None,
    device: str = "auto",
    retries: int = 2,
    progress: bool = True,
    log=print,
) -> SweepResult:
    """Run every unfinished run of a sweep on dask.distributed and write the summary.

    client: an existing ``distributed.Client``; else ``scheduler`` (address or scheduler file)
    connects to an existing cluster; else a LocalCluster is started (see
    :func:`~lcewarp.sweep.cluster.plan_workers`) and closed at the end. No cluster is started when
    every run is finished on disk.
    device: auto | cpu | cuda, resolved on each worker (a pinned GPU worker uses its GPU).
    retries: a run whose task fails (an exception other than a SceneError, or its worker died
    more often than the scheduler's ``allowed-failures``) is submitted again at most this many
    times, resuming from its last frame. A worker that dies mid-run needs no retry: the scheduler
    moves its task to another worker, where the run resumes from its last frame on disk.
    Ctrl-C cancels the sweep after writing the summary of what finished (runs "interrupted")."""
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep, out_dir)
    elif out_dir is not None:
        sweep = load_sweep(sweep.path, out_dir)
    _check_arguments(scheduler, client, workers, device, retries)
    states = _states_on_disk(sweep)

    statuses = {r.name: "reused" for r in sweep.runs if states[r.name] == "complete"}
    reports = {r.name: read_trajectory(r.h5) for r in sweep.runs if r.name in statuses}
    pending = [r for r in sweep.runs if r.name not in statuses]
    errors: dict[str, list] = {r.name: [] for r in sweep.runs}
    attempts: dict[str, int] = {r.name: 0 for r in sweep.runs}
    interrupted = None

    if pending:
        try:
            with cluster_client(
                client, scheduler, device, workers, len(pending), lambda text: log(f"sweep {sweep.name}: {text}")
            ) as runs_client:
                execute(runs_client, sweep, pending, device, retries, progress, statuses, reports, errors, attempts)
        except KeyboardInterrupt as err:
            interrupted = err
        finally:
            for r in pending:
                statuses.setdefault(r.name, "interrupted")

    statuses = {r.name: statuses[r.name] for r in sweep.runs}  # expansion order, not completion order
    rows = summary_rows(sweep, statuses, reports, errors, attempts)
    files = write_summary(sweep, rows, reports)
    result = SweepResult(sweep, statuses, errors, attempts, rows, files, sum(attempts.values()))
    if interrupted is not None:
        raise SweepInterrupted(result) from interrupted
    return result


def _check_arguments(scheduler, client, workers, device: str, retries: int) -> None:
    """One line naming the option and what it allows."""
    if retries < 0:
        raise SweepError(f"--retries must be >= 0, got {retries}")
    if device not in ("auto", "cpu", "cuda"):
        raise SweepError(f"--device must be auto, cpu or cuda, got {device!r}")
    if workers is not None and (scheduler is not None or client is not None):
        raise SweepError("--workers sizes the local cluster; an existing cluster (--scheduler) runs on its own workers")


def _states_on_disk(sweep: Sweep) -> dict:
    """Run name -> the state of its result file (:func:`disk_state`); refuses a sweep that would
    overwrite results of a different scene."""
    states = {r.name: disk_state(r.h5, sweep.scene_texts[r.name]) for r in sweep.runs}
    stale = [r for r in sweep.runs if states[r.name] == "stale"]
    if stale:
        shown = "\n".join(f"  {r.h5}" for r in stale[:10]) + (
            f"\n  ... and {len(stale) - 10} more" if len(stale) > 10 else ""
        )
        raise SweepError(
            f"sweep {sweep.name}: {len(stale)} result file(s) under {sweep.out_dir} were written for a different "
            f"scene; remove them or use another output dir (--out):\n{shown}"
        )
    return states


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a sweep; ``result`` holds the summary written for what had finished."""

    def __init__(self, result: SweepResult):
        super().__init__(f"sweep {result.sweep.name} interrupted; {len(result.failed)} run(s) unfinished")
        self.result = result
