"""Run every benchmark and print all tables with the device, GPU model and versions.

    python benchmarks/run_all.py --device cuda [--quick] [--out bench.txt]

Each script runs in its own process (a fresh Warp context); its stdout is echoed and collected.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--quick", action="store_true", help="smaller cases (a first look)")
    p.add_argument("--out", default=None)
    p.add_argument("--only", default=None, help="comma list of script stems to run")
    a = p.parse_args()
    big = not a.quick
    jobs = [
        ("bench_mechanics", ["--posts", "1", "16", "100"] + (["400"] if big else [])),
        ("bench_light", ["--posts", "1", "16"] + (["400"] if big else [])),
        ("bench_peers", ["--n", "10", "--repeats", "3"]),
        ("bench_effects", []),
        ("bench_arrays", ["--posts", "1", "16", "100"] + (["400"] if big else [])),
        ("bench_discrete", []),
    ]
    if a.only:
        keep = set(a.only.split(","))
        jobs = [j for j in jobs if j[0] in keep]
    lines = [f"# lcewarp benchmarks, {time.strftime('%Y-%m-%d %H:%M')} UTC, python {platform.python_version()}"]
    try:
        gpu = subprocess.run(
            ["nvidia-smi", "--query-gpu=name,driver_version", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=20,
        ).stdout.strip()
        lines.append(f"# GPU: {gpu}")
    except (OSError, subprocess.TimeoutExpired):
        lines.append("# GPU: none")
    print("\n".join(lines), flush=True)
    for stem, args in jobs:
        script = HERE / f"{stem}.py"
        if not script.exists():
            continue
        cmd = [sys.executable, str(script), "--device", a.device, *args]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        out = "\n".join(l for l in proc.stdout.splitlines() if not l.startswith("Module "))
        block = f"\n## {stem} {' '.join(args)} ({time.perf_counter() - t0:.0f} s, exit {proc.returncode})\n{out}"
        if proc.returncode:
            block += "\n" + proc.stderr[-2000:]
        print(block, flush=True)
        lines.append(block)
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
