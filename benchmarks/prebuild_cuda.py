"""Compile every Warp module of lcewarp, its benchmarks and its tests for a CUDA architecture here,
without a GPU (Warp's NVRTC), into a kernel-cache tarball that benchmarks/device.sh restores into
Warp's kernel cache on a fresh GPU machine:

    python -m benchmarks.prebuild_cuda --arch 90 --out .device/kcache/kcache.tar.gz

A GPU machine's minutes are scarce: kernels compiled here are not compiled there (Warp finds them
by the module's content hash, which does not depend on the device), and a kernel that does not
compile for CUDA fails here first. Entries already in the tarball are kept. Modules whose kernels
are generic (typed at launch) are compiled for the overloads created so far, so some kernels may
still compile on the device.
"""

from __future__ import annotations

import argparse
import importlib
import io
import pkgutil
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import warp as wp

import benchmarks
from benchmarks.common import ROOT, kernel_modules, quiet_warp


def import_all() -> list[str]:
    """Import the benchmark and test modules (defining their kernels); lcewarp's own modules are
    imported by kernel_modules. Returns the modules that could not be imported."""
    sys.path.insert(0, str(ROOT / "tests"))
    names = [m.name for m in pkgutil.walk_packages(benchmarks.__path__, "benchmarks.")]
    names += [p.stem for p in sorted((ROOT / "tests").glob("test_*.py"))]
    failed = []
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as exc:  # noqa: BLE001 (a benchmark needing a peer package, say)
            failed.append(f"{name}: {type(exc).__name__}")
    return failed


def block_dims(module) -> list[int]:
    """The block sizes the module's kernels are launched with: its default, and linalg.ROW_LANES
    for a module with a row kernel's "_lanes" twin (lcewarp.device.launch_rows)."""
    from lcewarp.kernels.mechanics.linalg import ROW_LANES

    dims = [module.options["block_dim"]]
    if any(key.endswith("_lanes") for key in module.kernels):
        dims.append(int(ROW_LANES))
    return dims


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arch", type=int, default=90, help="CUDA compute capability x 10 (H100 and H200: 90)")
    p.add_argument("--out", type=Path, default=ROOT / ".device" / "kcache" / "kcache.tar.gz")
    a = p.parse_args()
    quiet_warp()
    failed = import_all()

    suffix = f".sm{a.arch}.cubin"
    entries: dict[str, bytes] = {}
    if a.out.exists():
        with tarfile.open(a.out, "r:gz") as old:
            for member in old.getmembers():
                if member.isfile():
                    entries[member.name.lstrip("./")] = old.extractfile(member).read()
    built, skipped = 0, []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as scratch:
        for name, module in kernel_modules("").items():
            default = module.options["block_dim"]
            for block_dim in block_dims(module):
                # A launch with its own block_dim loads the module compiled for it, under another hash.
                module.options["block_dim"] = block_dim
                identifier = module.get_module_identifier()
                try:
                    if f"{identifier}/{identifier}{suffix}" in entries:
                        continue
                    target = Path(scratch) / identifier
                    wp.compile_aot_module(module, arch=a.arch, module_dir=target)
                except Exception as exc:  # noqa: BLE001 (reported: a kernel that does not compile for CUDA)
                    skipped.append(f"{name} (block_dim {block_dim}): {type(exc).__name__}: {exc}"[:200])
                    continue
                finally:
                    module.options["block_dim"] = default
                for f in target.iterdir():
                    entries[f"{identifier}/{f.name}"] = f.read_bytes()
                built += 1
    a.out.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(a.out, "w:gz") as tar:
        for path, data in sorted(entries.items()):
            info = tarfile.TarInfo(f"./{path}")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    print(
        f"sm{a.arch}: {built} modules compiled in {time.perf_counter() - t0:.1f} s; {a.out} holds "
        f"{sum(1 for k in entries if k.endswith(suffix))} cubins ({a.out.stat().st_size / 2**20:.1f} MiB)"
    )
    for line in failed:
        print("not imported:", line)
    for line in skipped:
        print("not compiled:", line)
    sys.exit(1 if skipped else 0)


if __name__ == "__main__":
    main()
