#!/usr/bin/env bash
# The GPU runs behind the README's performance numbers, in stages that each fit one 10-minute
# device call (warp, and the wheels each stage lists, already installed on PYTHONPATH):
#   bash benchmarks/gpu_session.sh mechanics OUT    # bench_mechanics 1/16/100 (+400 multigrid), peers' problem n = 10/20/40
#   bash benchmarks/gpu_session.sh peers OUT PEERS  # refinement test on CUDA, torch-fem and warp.fem on CUDA (PEERS: ../shared/peers)
#   bash benchmarks/gpu_session.sh arrays OUT       # bench_arrays 1/16/100/400, bench_light 1/16/400
#   bash benchmarks/gpu_session.sh profile OUT      # bench_mechanics 1/16/100 (float64, float32 stiffness), V-cycle profile 1/100
#   bash benchmarks/gpu_session.sh mech400 OUT      # bench_mechanics 400 posts, multigrid, float64 and float32 stiffness
#   bash benchmarks/gpu_session.sh showcase OUT     # 400-post showcase (6 um, 120 s lit + 120 s dark), 16-post string study
# Each writes its tables to OUT/<stage>.txt.
set -u
stage=$1; out=$2
log="$out/$stage.txt"
run() { echo "### $*" | tee -a "$log"; timeout "$T" "$@" 2>&1 | grep -v "^Module " | tee -a "$log"; }
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$log"
case $stage in
mechanics)
  T=200 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 16 100
  T=200 run python3 benchmarks/bench_mechanics.py --device cuda --posts 400 --preconditioners multigrid
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  T=90 run python3 benchmarks/bench_peers.py --device cuda --n 40 --repeats 1 --preconditioners multigrid
  ;;
peers)
  peers=$3
  T=240 run python3 -m pytest -q -p no:cacheprovider -m slow tests/test_mechanics.py -k "refinement and cuda"
  PYTHONPATH="$peers/gpu-stubs:$PYTHONPATH" T=120 run python3 "$peers/bench_torchfem.py" --device cuda --n 10 --repeats 3
  T=200 run python3 "$peers/bench_warpfem.py" --device cuda --n 10 --repeats 3 --solver cg
  ;;
profile)
  T=200 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 16 100 --precisions float64,float32
  T=120 run python3 benchmarks/profile_multigrid.py --device cuda --posts 1 100
  ;;
mech400)
  T=450 run python3 benchmarks/bench_mechanics.py --device cuda --posts 400 --preconditioners multigrid --precisions float64,float32
  ;;
arrays)
  T=420 run python3 benchmarks/bench_arrays.py --device cuda --posts 1 16 100 400 --steps 3 --warmup 2
  T=120 run python3 benchmarks/bench_light.py --device cuda --posts 1 16 400
  ;;
showcase)
  T=300 run python3 -m lcewarp run scenes/arrays/showcase-20x20-lamp-pair.toml --device cuda \
    --set simulation.voxel=6.0 --set simulation.duration=240.0 --set 'lights.0.on=[[0.0, 120.0]]' \
    --set output.dir=\"$HOME/showcase\" --set output.xdmf=false --set output.frame_every=8.0
  T=120 run python3 - "$out" <<'PY'
import sys, pathlib
from lcewarp.record.plots import plot_pattern, plot_snapshot
out = pathlib.Path(sys.argv[1])
run_dir = pathlib.Path.home() / "showcase"
h5 = next(run_dir.glob("*.h5"))
for png in run_dir.glob("*_trajectory.png"):
    (out / png.name).write_bytes(png.read_bytes())
plot_snapshot(h5, 120.0, out / "showcase_snapshot_120s.png")
plot_pattern(h5, [0.0, 40.0, 120.0, 240.0], out / "showcase_pattern.png")
from pxr import Usd
for usd in run_dir.glob("*.usd*"):
    st = Usd.Stage.Open(str(usd))
    print(usd.name, usd.stat().st_size // 2**20, "MiB", "time codes", st.GetStartTimeCode(), st.GetEndTimeCode(),
          "prims", sum(1 for _ in st.Traverse()))
PY
  T=330 run timeout -s INT 320 python3 -m lcewarp study scenes/arrays/string-16-78um.toml --device cuda \
    --knobs voxel,dt,coupling,preconditioner --out "$out/study16"
  ;;
esac
# The kernel cache, so that the next fresh machine can skip compiling (carry it back in .device/kcache).
cache=$(python3 -c "import warp as wp; wp.config.quiet = True; wp.init(); print(wp.config.kernel_cache_dir)" 2>/dev/null | tail -1)
[ -d "$cache" ] && tar -C "$cache" -czf "$out/kcache.tar.gz" . && ls -l "$out/kcache.tar.gz"
