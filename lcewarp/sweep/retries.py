"""Submitting a sweep's runs to the cluster and resubmitting failed ones, a bounded number of
times; a run whose input is wrong (a SceneError) is not retried."""

from __future__ import annotations

import uuid

from lcewarp.scene import SceneError
from lcewarp.sweep.expansion import SweepRun
from lcewarp.sweep.task import run_task


def execute(client, sweep, pending, device, retries, progress, statuses, reports, errors, attempts) -> None:
    """Submit the pending runs, resubmit failed ones (bounded), fill statuses/reports/errors and
    attempts (tasks submitted per run)."""
    from distributed import as_completed
    from tqdm import tqdm

    futures = {}

    def submit(run: SweepRun):
        attempts[run.name] += 1
        # pure=False and a unique key: a resubmitted run is a new task, never a cached result.
        key = f"{run.name}-attempt{attempts[run.name]}-{uuid.uuid4().hex[:8]}"
        fut = client.submit(
            run_task, sweep.scene_data, list(run.overrides), str(run.out_dir), device, key=key, pure=False, retries=0
        )
        futures[fut] = run
        return fut

    bar = tqdm(
        total=len(sweep.runs), initial=len(sweep.runs) - len(pending), unit="run", desc=sweep.name, disable=not progress
    )
    try:
        done = as_completed([submit(r) for r in pending])
        for fut in done:
            run = futures.pop(fut)
            if fut.status == "finished":
                reports[run.name] = fut.result()
                statuses[run.name] = "ran" if reports[run.name]["ran"] else "reused"
                bar.update(1)
            else:
                exc = fut.exception() if fut.status == "error" else None
                message = _failure(fut.status, exc)
                errors[run.name].append(message)
                # A SceneError is a property of the run's input (e.g. a mesh too large for the
                # device): another attempt would fail the same way.
                if attempts[run.name] <= retries and not isinstance(exc, SceneError):
                    bar.write(f"{run.name}: attempt {attempts[run.name]} failed ({message.splitlines()[0]}); retrying")
                    done.add(submit(run))
                else:
                    bar.write(f"{run.name}: failed after {attempts[run.name]} attempt(s): {message.splitlines()[0]}")
                    statuses[run.name] = "failed"
                    bar.update(1)
                    bar.set_postfix(failed=sum(s == "failed" for s in statuses.values()))
            fut.release()
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise
    finally:
        bar.close()


def _failure(status: str, exc: BaseException | None) -> str:
    """What a failed attempt reports: its exception, or how the scheduler lost the task."""
    return f"{type(exc).__name__}: {exc}" if exc is not None else f"the task was {status} (lost by the scheduler)"
