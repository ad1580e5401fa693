#!/usr/bin/env bash
# Build here, from the project root, everything a GPU session carries (.device/, ignored by git):
#   .device/part1, part2, boot  warp-lang in two parts (../shared/tools/device/prepare.sh)
#   .device/kcache              this checkout's kernels compiled for sm_90 (benchmarks/prebuild_cuda.py)
#   .device/peers               the peers' scripts and stubs, with the torch-fem and pyamg wheels for
#                               the GPU machine's Python 3.12 (torch itself is there)
# Then follow benchmarks/gpu_session.sh's header: two calls, the second running a stage.
#   bash benchmarks/prepare_device.sh [PYTHON]   (PYTHON: one with warp-lang, default python3)
set -euo pipefail
py=${1:-python3}
bash ../shared/tools/device/prepare.sh
mkdir -p .device/kcache
"$py" benchmarks/prebuild_cuda.py --arch 90 --out .device/kcache/kcache.tar.gz
rm -rf .device/peers && mkdir -p .device/peers && cp -r ../shared/peers/. .device/peers/
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  -d .device/peers torch-fem==0.14.0 pyamg==5.4.1
du -sh .device/part1 .device/part2 .device/kcache .device/peers
