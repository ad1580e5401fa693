#!/usr/bin/env bash
# The benchmark runner on a GPU machine, from the project root:
#   bash benchmarks/device.sh [--boot INSTALL_SH] RUNNER_ARGS...   (e.g. --filter light/400 --device cuda --out FILE)
# --boot: the Warp install script to source first (.device/boot/install.sh, see prepare_device.sh).
# Restores .device/kcache/kcache.tar.gz into Warp's kernel cache; with OUT set, saves the cache to $OUT.
set -u
if [ "${1:-}" = "--boot" ]; then source "$2" || exit $?; shift 2; fi
python3 -c "import lcewarp.device" 2>/dev/null ||
  python3 -m pip install -q --no-deps --no-build-isolation --no-index -e . >/dev/null 2>&1
cache=$(python3 -c "import warp as wp; wp.config.log_level = 40; wp.init(); print(wp.config.kernel_cache_dir)" 2>/dev/null | tail -1)
[ -f .device/kcache/kcache.tar.gz ] && mkdir -p "$cache" && tar -C "$cache" -xzf .device/kcache/kcache.tar.gz
PYTHONUNBUFFERED=1 python3 -m benchmarks.run "$@"
status=$?
[ -n "${OUT:-}" ] && [ -d "$cache" ] && tar -C "$cache" -czf "$OUT/kcache.tar.gz" .
exit $status
