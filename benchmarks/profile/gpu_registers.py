"""Registers, spills and stack of every lcewarp CUDA kernel, without a GPU.

    python -m benchmarks.profile.gpu_registers [--arch 90] [--ptxas ptxas]

Runs a small scene on the CPU so that Warp creates every generic kernel's overloads (float64 and
float32 stiffness), compiles lcewarp's kernel modules (every Warp module of the lcewarp package
that holds kernels) ahead of time to PTX for the given architecture
through Warp's NVRTC, and assembles that PTX with ``ptxas -v`` (CUDA toolkit; none is needed from
Python). Prints one row per kernel: registers per thread, spill stores/loads and stack frame
(bytes). Spills and a stack frame in a hot kernel mean local-memory traffic per thread and low
occupancy on the GPU; this is how the stiffness kernel's rewrite was checked before any GPU run.

If the toolkit's ptxas is older than Warp's NVRTC, the PTX ISA version line is lowered to what
ptxas accepts (the kernels use no newer instruction; ptxas refuses the file otherwise).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import warp as wp

from benchmarks.common import (
    MultigridPreconditioner,
    State,
    build,
    hex8,
    kernel_modules,
    load_scene,
    print_table,
    quiet_warp,
)


def instantiate_overloads() -> None:
    """Run a few steps of a small two-post scene on the CPU with each stiffness precision."""
    for precision in ("float64", "float32"):
        scene = load_scene(
            {
                "simulation": {
                    "name": "registers",
                    "duration": 2.0,
                    "dt": 1.0,
                    "voxel": 6.0,
                    "stiffness_precision": precision,
                },
                "structures": [
                    {
                        "type": "array",
                        "layout": "string",
                        "count": 2,
                        "spacing": 45.0,
                        "post": {"shape": "circle", "size": 18.0, "height": 90.0},
                    }
                ],  # > 120 nodes: multigrid levels
                "lights": [{"direction": [1.0, 0.0, 0.0], "intensity": 42.0, "lamp_pair": True}],
                "output": {"usd": False, "xdmf": False, "plots": False},
            }
        )
        setup = build(scene, "cpu")
        state = State(setup.model)
        setup.simulation.step(state, 1.0)
        # The CPU assembles one element per thread and forms the coarse operator from the blocks;
        # CUDA uses the 36-thread stiffness and the elements route: instantiate those too.
        solver, m = setup.simulation.solver, setup.model
        wp.launch(
            hex8.element_stiffness,
            dim=m.element_count * 36,
            inputs=[m.director, m.element_blocks, solver.material_params, solver.gauss_terms],
            outputs=[solver.values],
            device="cpu",
        )
        MultigridPreconditioner(solver, galerkin="elements")


def ptxas_version(ptxas: str) -> tuple[int, int]:
    """The highest PTX ISA version this ptxas accepts, from its CUDA release (CUDA 13.0 -> 9.0)."""
    out = subprocess.run([ptxas, "--version"], capture_output=True, text=True).stdout
    major, minor = (int(v) for v in re.search(r"release (\d+)\.(\d+)", out).groups())
    return (major - 4, minor) if major >= 13 else (8, minor)  # CUDA 12.x accepts ISA 8.x


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arch", type=int, default=90, help="SM architecture (90: H100/H200)")
    p.add_argument("--ptxas", default=shutil.which("ptxas") or "ptxas")
    a = p.parse_args()
    if not shutil.which(a.ptxas):
        sys.exit(f"ptxas not found ({a.ptxas}): install the CUDA toolkit or pass --ptxas")
    quiet_warp()
    instantiate_overloads()
    isa = ptxas_version(a.ptxas)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, module in kernel_modules("lcewarp").items():
            for path in wp.compile_aot_module(module, arch=a.arch, use_ptx=True, module_dir=tmp):
                text = path.read_bytes().replace(b"\0", b"").decode()
                text = re.sub(r"^\.version \d+\.\d+", f".version {isa[0]}.{isa[1]}", text, count=1, flags=re.M)
                fixed = Path(tmp) / "assemble.ptx"
                fixed.write_text(text)
                log = subprocess.run(
                    [a.ptxas, "-v", f"-arch=sm_{a.arch}", "-O3", str(fixed), "-o", str(Path(tmp) / "out.cubin")],
                    capture_output=True,
                    text=True,
                )
                if log.returncode != 0:
                    sys.exit(f"ptxas failed on {name}:\n{log.stderr[-2000:]}")
                kernel = None
                for line in log.stderr.splitlines():
                    m = re.search(r"Compiling entry function '(\w+?)_[0-9a-f]{8}_cuda_kernel_forward'", line)
                    if m:
                        kernel = {"module": name.rsplit(".", 1)[1], "kernel": m.group(1)}
                        continue
                    m = re.search(r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads", line)
                    if m and kernel is not None:
                        kernel.update(
                            {"stack B": m.group(1), "spill stores B": m.group(2), "spill loads B": m.group(3)}
                        )
                    m = re.search(r"Used (\d+) registers", line)
                    if m and kernel is not None:
                        kernel["registers"] = m.group(1)
                        rows.append(kernel)
                        kernel = None
    rows.sort(key=lambda r: (r["module"], r["kernel"]))
    print_table(
        f"CUDA kernels for sm_{a.arch} (warp {wp.__version__}, ptxas ISA {isa[0]}.{isa[1]})",
        [
            {k: r.get(k, "") for k in ("module", "kernel", "registers", "spill stores B", "spill loads B", "stack B")}
            for r in rows
        ],
    )


if __name__ == "__main__":
    main()
