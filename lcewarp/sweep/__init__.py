"""Parameter sweeps: one scene, a table of parameter values, one independent run per row, run on
dask.distributed (a LocalCluster on this machine, or an existing cluster).

A sweep file (TOML) names a scene and the values to vary, as ``--set``-style dotted keys::

    scene = "fig3d-base.toml"                 # relative to this sweep file
    name = "fig3d-intensities"                # optional; default: the sweep file's stem

    [sweep]
    mode = "grid"                             # "grid": every combination; "list": row k of every key
    fixed = ["output.usd=false"]              # optional: --set overrides applied to every run
    name_template = "{sweep}__I{lights.0.intensity}"   # optional run names

    [sweep.parameters]
    "lights.0.intensity" = [1.0, 2.5, 4.8]    # mW/cm^2

    [output]
    dir = "results/fig3d-intensities"         # optional; default results/<name> (from the cwd)

Every run is the scene with the fixed overrides, then its parameter values, then
``simulation.name=<run name>``; it writes ``<dir>/<run name>/<run name>.h5`` (and whatever the
scene's [output] asks for). Every expanded run's scene is validated before anything is submitted.
Run names are stable: ``<name>__<key>_<value>__...`` in the order the keys are written (the '=' of
key=value, and anything else simulation.name may not hold, becomes '_'; floats in shortest
round-trip form: 15.8, 1.0), or ``name_template`` with {sweep}, {index} and {<key>} placeholders.

A run is finished when its HDF5 file holds ``status/complete == 1`` for the same scene (the scene
TOML stored in the file): restarting a sweep reuses finished runs, resumes interrupted ones from
their last frame (also after a worker was killed mid-write) and refuses results of a different
scene. ``<dir>/<name>_summary.csv`` and ``_summary.h5`` hold per-run (and per-structure) scalars:
max |tip| (um) and its time (s), final tip (x, y, z um), max |twist| (deg), wall time (s) of the
attempt that completed the run, status, attempts, error; ``<name>_trajectories.png`` shows |tip|(t)
and the x-y tip paths of all runs, coloured by the first swept value.

Modules: :mod:`~lcewarp.sweep.spec` (the sweep file), :mod:`~lcewarp.sweep.naming` (run names and
value text), :mod:`~lcewarp.sweep.expansion` (expansion into runs), :mod:`~lcewarp.sweep.results`
(result files on disk), :mod:`~lcewarp.sweep.task` (one run in a worker),
:mod:`~lcewarp.sweep.cluster` (the dask cluster), :mod:`~lcewarp.sweep.retries` (submission and
bounded retries), :mod:`~lcewarp.sweep.run` (:func:`run_sweep`), :mod:`~lcewarp.sweep.summary`
(CSV and HDF5 summary) and :mod:`~lcewarp.sweep.plots`.
"""

from lcewarp.sweep.cluster import cluster_client, connect, cuda_device_ids, local_cluster, plan_workers
from lcewarp.sweep.expansion import Sweep, SweepRun, load_sweep
from lcewarp.sweep.naming import MAX_NAME, sanitize_name, toml_literal
from lcewarp.sweep.plots import KEY_UNITS, key_label, plot_sweep
from lcewarp.sweep.results import disk_state, read_trajectory, run_scalars
from lcewarp.sweep.run import SweepInterrupted, SweepResult, run_sweep
from lcewarp.sweep.spec import RESERVED_KEYS, SweepError, SweepFile, SweepOutput, SweepSection
from lcewarp.sweep.summary import SCALAR_UNITS, summary_rows, write_summary
from lcewarp.sweep.task import DEVICE_ENV, run_task, worker_device

__all__ = [
    "DEVICE_ENV",
    "KEY_UNITS",
    "MAX_NAME",
    "RESERVED_KEYS",
    "SCALAR_UNITS",
    "Sweep",
    "SweepError",
    "SweepFile",
    "SweepInterrupted",
    "SweepOutput",
    "SweepResult",
    "SweepRun",
    "SweepSection",
    "cluster_client",
    "connect",
    "cuda_device_ids",
    "disk_state",
    "key_label",
    "load_sweep",
    "local_cluster",
    "plan_workers",
    "plot_sweep",
    "read_trajectory",
    "run_scalars",
    "run_sweep",
    "run_task",
    "sanitize_name",
    "summary_rows",
    "toml_literal",
    "worker_device",
    "write_summary",
]
