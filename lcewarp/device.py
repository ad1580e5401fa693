"""Device selection and Warp start-up, in one place."""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from lcewarp.kernels.mechanics.linalg import ROW_LANES

_initialized = False
_no_cuda_driver = False  # Warp found no CUDA driver at start-up (reported by cuda_driver_note)
_NO_DRIVER_TEXT = "Could not find or load the NVIDIA CUDA driver"


def init_warp() -> None:
    """Initialize Warp once, quietly: no start-up banner, no "Module ... load" lines (Warp >= 1.20:
    ``config.log_level``; older Warp: ``config.quiet``), and the native library's missing-driver
    warning kept from stderr (:func:`device_summary` reports it instead). The kernel cache stays in
    Warp's default place under the home directory, so CI clones reuse kernels compiled earlier."""
    global _initialized, _no_cuda_driver
    if _initialized:
        return
    if hasattr(wp.config, "log_level"):
        wp.config.log_level = wp.LOG_WARNING
    if hasattr(wp.config, "quiet"):
        wp.config.quiet = True
    captured = _native_stderr(wp.init)
    _no_cuda_driver = _NO_DRIVER_TEXT in captured
    rest = "".join(line for line in captured.splitlines(keepends=True) if _NO_DRIVER_TEXT not in line)
    if rest:
        sys.stderr.write(rest)
    _initialized = True


def _native_stderr(fn) -> str:
    """Run fn() with the process's stderr (file descriptor 2, where Warp's native library
    prints) sent to a temporary file; returns what was printed there."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            fn()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        return sink.read().decode(errors="replace")


def cuda_driver_note() -> str:
    """Why there is no CUDA device, for summaries: "no CUDA driver", "no CUDA device" or ""."""
    init_warp()
    if wp.get_cuda_device_count() > 0:
        return ""
    driver = getattr(wp, "get_cuda_driver_version", None)
    if _no_cuda_driver or (driver is not None and driver() is None):
        return "no CUDA driver"
    return "no CUDA device"


def device_summary(device: str) -> str:
    """The device of a run for a summary line: "cpu (no CUDA driver)", "cpu (16 cores)",
    "cuda:0 (NVIDIA H100 80GB HBM3, 79.1 GiB)"."""
    init_warp()
    d = wp.get_device(device)
    if d.is_cuda:
        return f"{d.alias} ({d.name}, {d.total_memory / 2**30:.1f} GiB)"
    note = cuda_driver_note()
    return f"cpu ({note})" if note else f"cpu ({cpu_cores()} cores)"


def device_memory(device: str) -> int:
    """Memory of a device (bytes): a GPU's own memory, or the CPU's physical memory."""
    init_warp()
    d = wp.get_device(device)
    if d.is_cuda:
        return int(d.total_memory)
    return host_memory()


def host_memory() -> int:
    """Physical memory of this machine (bytes)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def host_copy(array) -> np.ndarray:
    """A host array of a Warp array's values that later launches leave alone: a CUDA array's
    .numpy() is a fresh copy already, a CPU array's is a view of the live data, so copy that."""
    values = array.numpy()
    return values.copy() if array.device.is_cpu else values


def resolve_device(name: str = "auto") -> str:
    """'auto' -> the first CUDA device if there is one, else 'cpu'; 'cpu', 'cuda', 'cuda:N' as given.

    Raises ValueError naming the allowed values for anything else or an absent CUDA device.
    """
    init_warp()
    if name == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if name == "cpu":
        return "cpu"
    if name == "cuda" or name.startswith("cuda:"):
        count = wp.get_cuda_device_count()
        index = 0 if name == "cuda" else name.split(":", 1)[1]
        if not str(index).isdigit() or int(index) >= count:
            raise ValueError(
                f"device {name!r} is not available ({count} CUDA device(s) found); use auto, cpu or cuda:0.."
            )
        return f"cuda:{int(index)}"
    raise ValueError(f"device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {name!r}")


def device_description(device: str) -> str:
    """Human-readable device name for results and benchmark tables (e.g. 'NVIDIA H100 80GB HBM3')."""
    init_warp()
    d = wp.get_device(device)
    return d.name if d.is_cuda else "CPU"


CPU_THREADS_ENV = "LCEWARP_CPU_THREADS"


def cpu_cores() -> int:
    """Threads the CPU kernels may use: $LCEWARP_CPU_THREADS if set (a sweep's CPU workers share
    the cores this way), else the cores this process may run on (CI's 2, a workstation's 16)."""
    if os.environ.get(CPU_THREADS_ENV, "").strip():
        return max(1, int(os.environ[CPU_THREADS_ENV]))
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


_POOL: ThreadPoolExecutor | None = None
_LOADED: set = set()  # launch signatures whose module is loaded (see run_cpu_chunks)
_RECORDING = threading.local()  # .graph: the HostGraph this thread's launch and launch_rows add to (HostGraph.capture)


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=cpu_cores(), thread_name_prefix="lcewarp-cpu")
    return _POOL


def cpu_chunks(count: int, min_chunk: int) -> list[tuple[int, int]]:
    """(first, count) ranges splitting `count` items between the available cores, at least
    min_chunk items each (one range if that leaves one)."""
    threads = max(1, min(cpu_cores(), count // max(min_chunk, 1)))
    bounds = np.linspace(0, count, threads + 1).astype(int)
    return [(int(a), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:])]


def run_cpu_chunks(signature, launch, chunks: list[tuple[int, int]]) -> None:
    """launch(chunk) for every chunk, from threads when there are several. A Warp CPU launch is
    one thread and releases the GIL, so launches over disjoint outputs run in parallel. Loading a
    module (a kernel's first launch, or a generic kernel's first with new argument types) is not
    thread-safe: the first call for a signature (the kernel, and the dtypes of its generic
    arguments) runs its first chunk here."""
    if len(chunks) == 1:
        launch(chunks[0])
        return
    if signature not in _LOADED:
        launch(chunks[0])
        _LOADED.add(signature)
        chunks = chunks[1:]
    list(_pool().map(launch, chunks))


class HostGraph:
    """The CPU's stand-in for a CUDA graph: the kernel launches of a capture-safe function (no
    host reads, no allocation, the same arrays every time), recorded once as ``wp.Launch`` objects
    and replayed. A Warp launch from Python packs its arguments each time (~20-35 us with a dozen
    arguments, plus launch_rows' chunking); a replayed one costs ~4 us. The PCG iteration of one
    post on the CPU is ~50 launches of 0.05-1 ms each: replaying it took the peers' post from
    1.38-1.42 to 1.08-1.12 s on 2 cores.

    Only launches made through :func:`launch` and :func:`launch_rows` are recorded: a function
    captured here must launch through them alone (a direct ``wp.launch`` would run once, at
    capture, and never again; the replay-equals-direct test of the PCG would catch it)."""

    def __init__(self):
        self.groups: list[list] = []  # launches in order; a group of several runs them from threads

    @staticmethod
    def capture(fn) -> HostGraph:
        """Run fn() once, recording its launches; returns the graph."""
        if _recording() is not None:
            raise RuntimeError("HostGraph.capture does not nest")
        graph = HostGraph()
        _RECORDING.graph = graph
        try:
            fn()
        finally:
            _RECORDING.graph = None
        return graph

    def replay(self) -> None:
        for group in self.groups:
            if len(group) == 1:
                group[0].launch()
            else:
                list(_pool().map(_run_recorded, group))


def _run_recorded(cmd) -> None:
    cmd.launch()


def _recording() -> HostGraph | None:
    return getattr(_RECORDING, "graph", None)


def launch(kernel, dim: int, inputs: list, outputs: list, device, **kwargs) -> None:
    """wp.launch, recorded into the HostGraph being captured, if any (CPU only)."""
    graph = _recording()
    if graph is None or wp.get_device(device).is_cuda:
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, **kwargs)
        return
    cmd = wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, record_cmd=True, **kwargs)
    cmd.launch()
    graph.groups.append([cmd])


def launch_element_groups(kernel, groups: list, inputs: list, outputs: list, device, min_chunk: int) -> None:
    """Launch a kernel whose first input is a list of elements once per group of Model.element_groups
    (CPU: elements that share no node), each group split between the cores from threads: the
    threads' adds into node arrays never meet, and every node receives its elements' terms in the
    same order whatever the number of threads."""
    signature = (kernel, tuple(getattr(a, "dtype", type(a)) for a in inputs + outputs))
    for group in groups:
        run_cpu_chunks(
            signature,
            lambda c, group=group: wp.launch(
                kernel, dim=c[1], inputs=[group[c[0] : c[0] + c[1]]] + inputs, outputs=outputs, device=device
            ),
            cpu_chunks(len(group), min_chunk),
        )


# Rows per CPU thread below which launch_rows stays on one thread (a threaded launch costs ~0.1 ms more).
MIN_ROWS_PER_THREAD = 16384

# On CUDA, up to this many rows a kernel with a "_lanes" twin (kernels/mechanics/linalg.py ROW_LANES) runs a row
# per warp: on small meshes a thread per row leaves most of the GPU idle and each kernel waits on a
# thread's chain of 27 dependent block loads; on large ones the thread-per-row kernels read the
# slot-major blocks coalesced, near the copy bandwidth. Measured on an H100 (2026-12-14, warm
# multigrid solves, python -m benchmarks.run -f mechanics/spmv; benchmarks/results), ms with
# the lanes off / on up to 131,072 rows / on everywhere: 1 post (6,171 rows) 31.5 / 12.6 / 17.7,
# 4 posts 38.6 / 21.0 / 21.9, 16 posts (99k rows) 56.0 / 57.4 / 57.7, 36 posts 90.6 / 85.7 / 120,
# 100 posts 197 / 219 / 328: they win up to ~30k rows (36 posts' first coarse level) and lose from
# ~80k (100 posts' first coarse level). 0 turns them off (benchmarks.profile.newton --no-lanes).
LANES_MAX_ROWS = 32768


def launch_rows(
    kernel, rows: int, inputs: list, outputs: list, device, min_rows: int | None = None, lanes=None
) -> None:
    """Launch a kernel of independent rows whose last input is its first row (thread k handles
    row first + k): one launch on CUDA (also inside a captured graph); on the CPU one launch per
    core from threads once there are min_rows (default MIN_ROWS_PER_THREAD) rows per core (16
    posts, 2 cores: a V-cycle 150 -> 105 ms, a matrix product 15 -> 7.3 ms).

    lanes: the kernel's twin taking a row on linalg.ROW_LANES threads (same inputs), which CUDA
    launches instead for up to LANES_MAX_ROWS rows."""
    if wp.get_device(device).is_cuda:
        if lanes is not None and rows <= LANES_MAX_ROWS:
            wp.launch(
                lanes, dim=(rows, ROW_LANES), inputs=inputs + [0], outputs=outputs, device=device, block_dim=ROW_LANES
            )
            return
        wp.launch(kernel, dim=rows, inputs=inputs + [0], outputs=outputs, device=device)
        return
    min_rows = MIN_ROWS_PER_THREAD if min_rows is None else min_rows
    if rows < 2 * min_rows:  # one thread: skip the chunking's bookkeeping (this is most launches)
        launch(kernel, rows, inputs + [0], outputs, device)
        return
    signature = (kernel, tuple(getattr(a, "dtype", type(a)) for a in inputs + outputs))
    chunks = cpu_chunks(rows, min_rows)
    graph = _recording()
    if graph is None:
        run_cpu_chunks(
            signature,
            lambda c: wp.launch(kernel, dim=c[1], inputs=inputs + [c[0]], outputs=outputs, device=device),
            chunks,
        )
        return
    cmds = [
        wp.launch(kernel, dim=c[1], inputs=inputs + [c[0]], outputs=outputs, device=device, record_cmd=True)
        for c in chunks
    ]
    run_cpu_chunks(signature, lambda k: cmds[k].launch(), list(range(len(cmds))))
    graph.groups.append(cmds)
