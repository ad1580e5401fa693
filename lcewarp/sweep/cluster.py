"""The dask cluster a sweep runs on: a LocalCluster of GPU workers (one GPU each) or CPU workers,
or an existing cluster reached through its scheduler."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from lcewarp.device import CPU_THREADS_ENV, cpu_cores
from lcewarp.sweep.spec import SweepError
from lcewarp.sweep.task import DEVICE_ENV


def cuda_device_ids() -> list[str]:
    """The CUDA devices this process may use, as CUDA_VISIBLE_DEVICES entries (one per GPU)."""
    from lcewarp.device import init_warp

    init_warp()
    import warp as wp

    count = wp.get_cuda_device_count()
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible:
        # Ordinal k of this process is the k-th entry of its own CUDA_VISIBLE_DEVICES.
        return [v.strip() for v in visible.split(",") if v.strip()][:count]
    return [str(k) for k in range(count)]


def plan_workers(device: str, workers: int | None, pending: int) -> tuple[str, list]:
    """("cuda", [CUDA_VISIBLE_DEVICES entry per worker]) or ("cpu", [None] * workers) for a
    LocalCluster: one worker per GPU (at most ``workers``), else CPU workers (default: one per
    core); never more workers than runs to do."""
    if device not in ("auto", "cpu", "cuda"):
        raise SweepError(f"--device must be auto, cpu or cuda, got {device!r}")
    gpus = cuda_device_ids() if device != "cpu" else []
    if device == "cuda" and not gpus:
        raise SweepError("--device cuda: no CUDA device found; use --device cpu or auto")
    if gpus:
        if workers is not None and workers > len(gpus):
            raise SweepError(
                f"--workers {workers}: this machine has {len(gpus)} GPU(s) and a sweep runs one worker per GPU"
            )
        n = min(workers or len(gpus), max(pending, 1))
        return "cuda", gpus[:n]
    n = min(workers or os.cpu_count() or 1, max(pending, 1))
    return "cpu", [None] * n


def local_cluster(kind: str, slots: list, dashboard_address: str | None = ":8787"):
    """A cluster of worker processes (not threads: Warp state is per process), one thread each.
    GPU workers each see one GPU through CUDA_VISIBLE_DEVICES and run on its cuda:0.
    dashboard_address: where the Dask dashboard listens (None: no dashboard)."""
    from distributed import LocalCluster, Nanny, Scheduler, SpecCluster

    if kind == "cpu":
        # CPU workers see no GPU: on a GPU host, many CPU workers would otherwise each hold a
        # CUDA context once Warp starts. They share the cores: each runs its CPU kernels on
        # cores / workers threads.
        threads = max(1, cpu_cores() // max(len(slots), 1))
        return LocalCluster(
            n_workers=len(slots),
            threads_per_worker=1,
            processes=True,
            name="lcewarp-sweep",
            dashboard_address=dashboard_address,
            env={"CUDA_VISIBLE_DEVICES": "", CPU_THREADS_ENV: str(threads)},
        )
    workers = {
        f"gpu-{gpu}": {
            "cls": Nanny,
            "options": {"nthreads": 1, "env": {"CUDA_VISIBLE_DEVICES": gpu, DEVICE_ENV: "cuda:0"}},
        }
        for gpu in slots
    }
    scheduler = {
        "cls": Scheduler,
        "options": {"dashboard": dashboard_address is not None, "dashboard_address": dashboard_address},
    }
    return SpecCluster(workers=workers, scheduler=scheduler, name="lcewarp-sweep")


def connect(scheduler: str):
    """A client of an existing cluster: a scheduler address (tcp://host:8786) or scheduler file."""
    from distributed import Client

    if Path(scheduler).is_file():
        return Client(scheduler_file=scheduler)
    return Client(scheduler)


@contextmanager
def cluster_client(client, scheduler: str | None, device: str, workers: int | None, pending: int, log) -> Iterator:
    """The client the runs go to: ``client`` itself, a client of the cluster at ``scheduler``, or
    one of a LocalCluster started for ``pending`` runs (:func:`plan_workers`); whatever is started
    here is closed on leaving, also on Ctrl-C."""
    if client is not None:
        yield client
        return
    if scheduler is not None:
        own_client = connect(scheduler)
        try:
            yield own_client
        finally:
            own_client.close()
        return
    from distributed import Client

    kind, slots = plan_workers(device, workers, pending)
    cluster = local_cluster(kind, slots)
    try:
        own_client = Client(cluster)
        try:
            log(
                f"local cluster of {len(slots)} {'GPU' if kind == 'cuda' else 'CPU'} worker(s)"
                + (f", dashboard {own_client.dashboard_link}" if own_client.dashboard_link else "")
            )
            yield own_client
        finally:
            own_client.close()
    finally:
        cluster.close()
