#!/usr/bin/env bash
# Build here, from the project root, what a GPU machine without network needs (in .device/, which the
# prepare script adds to .git/info/exclude), then run the suite there with benchmarks/device.sh (README, "On a GPU"):
#   .device/part1, part2, boot  warp-lang in parts and its install script, written by the script that
#                               LCEWARP_DEVICE_PREPARE names (it takes extra wheels as NAME==VERSION)
#   .device/kcache              this checkout's kernels compiled for sm_90 (benchmarks/prebuild_cuda.py)
#   .device/peers               only if LCEWARP_PEERS names the peers' benchmark folder: its scripts
#                               and stubs, with torch-fem and pyamg wheels for the GPU machine's Python 3.12
# Usage:
#   LCEWARP_DEVICE_PREPARE=PATH/prepare.sh WARP_PYTHON=PYTHON bash benchmarks/prepare_device.sh PYTHON [NAME==VERSION ...]
# PYTHON: one with warp-lang and lcewarp installed (default python3); WARP_PYTHON picks the Warp version carried.
set -euo pipefail
py=${1:-python3}
[ $# -gt 0 ] && shift
prepare=${LCEWARP_DEVICE_PREPARE:-}
if [ -z "$prepare" ] || [ ! -f "$prepare" ]; then
  echo "prepare_device.sh: set LCEWARP_DEVICE_PREPARE to the script that splits warp-lang into .device/part1," \
    "part2 and boot (got '${prepare}')" >&2
  exit 2
fi
bash "$prepare" "$@"
mkdir -p .device/kcache
"$py" -m benchmarks.prebuild_cuda --arch 90 --out .device/kcache/kcache.tar.gz
if [ -n "${LCEWARP_PEERS:-}" ]; then
  rm -rf .device/peers && mkdir -p .device/peers && cp -r "$LCEWARP_PEERS"/. .device/peers/
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
    -d .device/peers torch-fem==0.14.0 pyamg==5.4.1
fi
du -sh .device/*
