"""Device selection and Warp start-up, in one place."""

from __future__ import annotations

import warp as wp

_initialized = False


def init_warp() -> None:
    """Initialize Warp once, quietly. The kernel cache stays in Warp's default place under the
    home directory, so CI clones reuse kernels compiled in earlier runs."""
    global _initialized
    if not _initialized:
        wp.config.quiet = True
        wp.init()
        _initialized = True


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
            raise ValueError(f"device {name!r} is not available ({count} CUDA device(s) found); use auto, cpu or cuda:0..")
        return f"cuda:{int(index)}"
    raise ValueError(f"device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {name!r}")


def device_description(device: str) -> str:
    """Human-readable device name for results and benchmark tables (e.g. 'NVIDIA H100 80GB HBM3')."""
    init_warp()
    d = wp.get_device(device)
    return d.name if d.is_cuda else "CPU"
