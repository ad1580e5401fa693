#!/usr/bin/env bash
# The GPU runs behind the README's performance numbers, in stages that fit 10-minute device calls
# (warp, and the wheels a stage lists, already installed on PYTHONPATH):
#   bash benchmarks/gpu_session.sh mechanics OUT     # bench_mechanics 1/16/100 multigrid (float64, float32 stiffness), 1 post Jacobi
#   bash benchmarks/gpu_session.sh mech400 OUT       # bench_mechanics 400 posts, multigrid, float64 and float32 stiffness
#   bash benchmarks/gpu_session.sh peers OUT PEERS   # the peers' post on CUDA: lcewarp, torch-fem, warp.fem (PEERS: ../shared/peers)
#   bash benchmarks/gpu_session.sh refinement OUT    # the slow refinement test on CUDA
#   bash benchmarks/gpu_session.sh profile OUT       # V-cycle kernel profile, 1 and 100 posts
#   bash benchmarks/gpu_session.sh arrays OUT        # bench_arrays 1/16/100/400 posts (light / chemistry / mechanics split), 400 in float32
#   bash benchmarks/gpu_session.sh arrays1000 OUT    # bench_arrays 1000 posts
#   bash benchmarks/gpu_session.sh light OUT         # bench_light 1/16/400 posts, march and recursion
#   bash benchmarks/gpu_session.sh showcase OUT      # 400-post showcase (6 um, 120 s lit + 120 s dark), pictures to OUT
#   bash benchmarks/gpu_session.sh target OUT        # the same at 3 um, dt = 1 s, no USD: issue 5's 5-minute target
#   bash benchmarks/gpu_session.sh lightdiag OUT     # the light in a run, step by step, against bench_light
#   bash benchmarks/gpu_session.sh study16 OUT       # the 16-post string study on CUDA
#   bash benchmarks/gpu_session.sh lightprofile OUT  # light_profile 400 posts (kernel by kernel, BVH settings), bvh_check
#   OLD=tarball bash benchmarks/gpu_session.sh versus OUT  # an older main beside this one: bench_light 400, bench_peers, profile_newton
#   bash benchmarks/gpu_session.sh light400 OUT      # issue 3 in one call: bench_light 400 (run's scene, sah and lbvh; bench_light's own),
#                                                    # light_in_run 400, bvh_check, the CUDA light tests
#   bash benchmarks/gpu_session.sh peersnow OUT PEERS  # issue 7's GPU peers on one card, and the warm one-post solve's kernels
#   bash benchmarks/gpu_session.sh first OUT PEERS   # the most wanted numbers of issues 3 and 7 in one 10-minute call
#   bash benchmarks/gpu_session.sh short OUT PEERS   # bench_light 400 (both marches) and the peers on one card, ~6 min
#   bash benchmarks/gpu_session.sh tiny OUT          # bench_light 400 (run's scene, both marches), CUDA surface-march tests, ~2.5 min
#   bash benchmarks/gpu_session.sh second OUT        # bench_arrays 400 with the march and the surface march, CUDA light tests
#   bash benchmarks/gpu_session.sh open1 OUT PEERS   # issues 3 and 7 open items, call 1 of 2 (~8 min): tiny, the peers on one card,
#                                                    # the warm solve's kernels, the light's roofline
#   bash benchmarks/gpu_session.sh open2 OUT         # call 2 of 2 (~9 min): the CUDA mechanics tests, light in the run with the
#                                                    # surface march, the 16-post string study on CUDA
#   bash benchmarks/gpu_session.sh last OUT          # onepost's first half (~3 min)
#   bash benchmarks/gpu_session.sh lanes OUT PEERS   # the peers on one card, the row lanes' crossover by size, the dancing
#                                                    # post's study on CUDA, ~7 min
#   bash benchmarks/gpu_session.sh streams OUT       # the lamp pair's lights on their own streams, light in a run, the row lanes'
#                                                    # threshold, ~4 min
#   bash benchmarks/gpu_session.sh final OUT         # streams' most wanted first, ~5 min
#   bash benchmarks/gpu_session.sh issue3 OUT        # final's light runs and CUDA light tests alone, ~5 min
#   BASELINE=DIR bash benchmarks/gpu_session.sh issue3ab OUT  # the light of bent posts, this tree against an older
#                                                    # one (its lcewarp package in DIR), the CUDA light tests, issue3's rest, ~5 min
#   bash benchmarks/gpu_session.sh onepost OUT       # the CUDA mechanics tests, the one-post GPU solve kernel by kernel (row
#                                                    # lanes on and off), its multigrid settings, and the 400-post light in a
#                                                    # run (surface march) by kernel and light, ~6 min
# Each writes its tables to OUT/<stage>.txt and the kernel cache to OUT/kcache.tar.gz.
# Through the device tool (warp in two parts, the kernel cache and the peers' wheels and scripts,
# all built by `bash benchmarks/prepare_device.sh /work/venv/bin/python`): call 1 carries .device/part1, .device/boot and .device/peers,
#   source .device/boot/install.sh; cp -r .device/peers $HOME/peers
# and within 30 s call 2 carries .device/part2, .device/boot and .device/kcache (first
#   python benchmarks/prebuild_cuda.py: this checkout's kernels compiled for sm_90 here),
#   source .device/boot/install.sh && python3 -m pip install -q --no-deps --no-build-isolation --no-index -e . \
#     >/dev/null 2>&1; export PYTHONUNBUFFERED=1; bash benchmarks/gpu_session.sh first $OUT $HOME/peers
set -u
stage=$1; out=$2
log="$out/$stage.txt"
run() { echo "### $*" | tee -a "$log"; timeout "$T" "$@" 2>&1 | grep -v "^Module " | tee -a "$log"; }
# The 400-post run's light once the posts have bent (three lit steps of 20 s: t = 0, 20, 40, 60 s);
# arguments before the command (e.g. env PYTHONPATH=...) run it under another tree.
bent_light() {
  T=150 run "$@" python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 3 --dt 20 --transport surface_march
}
# Its breakdown: the lights in turn (streams off), kernel by kernel with the structure bounds' nodes
# per thread, and why the first stage grows after a lit step (without casts, rest shape, BVH
# rebuilt, by block).
light_breakdown() {
  T=90 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march --one-light-at-a-time
  T=120 run python3 benchmarks/light_profile.py --device cuda --posts 400 --constructors none
  T=120 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march --decompose
}
# The 400-post showcase, 120 s lit + 120 s dark, into $HOME/<dir> (extra --set arguments after it),
# then its pictures to OUT. --resume: a call cut short by its limit leaves a valid file; the next
# call continues it.
showcase_run() {
  local dir=$1; shift
  run python3 -m lcewarp run scenes/arrays/showcase-20x20-lamp-pair.toml --device cuda --resume \
    --set simulation.duration=240.0 --set 'lights.0.on=[[0.0, 120.0]]' --set output.dir=\"$HOME/$dir\" \
    --set output.xdmf=false --set output.frame_every=8.0 "$@"
  T=120 run python3 benchmarks/showcase_pictures.py "$HOME/$dir" "$out"
}
# The peers' post on this card (torch is on the GPU machine; torch-fem and pyamg come as wheels in
# PEERS, pip download --no-deps): peer_runs PEERS SECONDS_EACH.
peer_runs() {
  local peers=$1
  if ls "$peers"/*.whl >/dev/null 2>&1; then
    python3 -m pip install -q --no-index --no-deps --target "$HOME/peers-site" "$peers"/*.whl 2>&1 | tail -2
  fi
  PYTHONPATH="$peers/gpu-stubs:$HOME/peers-site:$PYTHONPATH" T=$2 run python3 "$peers/bench_torchfem.py" --device cuda --n 10 --repeats 3
  T=$2 run python3 "$peers/bench_warpfem.py" --device cuda --n 10 --repeats 3 --solver cg
}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$log"
# The carried kernel cache (benchmarks/prebuild_cuda.py, or the last session's), into Warp's cache
# directory, so that this machine compiles only what changed since.
cache=$(python3 -c "import warp as wp; wp.config.quiet = True; wp.init(); print(wp.config.kernel_cache_dir)" 2>/dev/null | tail -1)
if [ -f .device/kcache/kcache.tar.gz ] && [ -n "$cache" ]; then
  mkdir -p "$cache" && tar -C "$cache" -xzf .device/kcache/kcache.tar.gz && echo "kernel cache restored: $(ls "$cache" | wc -l) entries"
fi
case $stage in
mechanics)
  T=200 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 16 100 --preconditioners multigrid --precisions float64,float32
  T=60 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 --preconditioners jacobi
  ;;
mech400)
  T=450 run python3 benchmarks/bench_mechanics.py --device cuda --posts 400 --preconditioners multigrid --precisions float64,float32
  ;;
peers)
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  peer_runs "$3" 120
  ;;
refinement)
  T=240 run python3 -m pytest -q -p no:cacheprovider -m slow tests/test_mechanics.py -k "refinement and cuda"
  ;;
profile)
  T=60 run python3 benchmarks/profile_multigrid.py --device cuda --posts 1 100
  ;;
arrays)
  T=300 run python3 benchmarks/bench_arrays.py --device cuda --posts 1 16 100 400 --steps 3 --warmup 2
  T=150 run python3 benchmarks/bench_arrays.py --device cuda --posts 400 --steps 3 --warmup 2 --rtol 1e-4
  T=150 run python3 benchmarks/bench_arrays.py --device cuda --posts 400 --steps 3 --warmup 2 --rtol 1e-4 --stiffness-precision float32
  ;;
arrays1000)
  T=500 run python3 benchmarks/bench_arrays.py --device cuda --posts 1000 --steps 2 --warmup 2 --rtol 1e-4
  ;;
light)
  T=120 run python3 benchmarks/bench_light.py --device cuda --posts 1 16 400
  ;;
showcase)
  # 6 um, with its USD (too large to return: the stage prints its size).
  T=${SHOWCASE_T:-420} showcase_run showcase --set simulation.voxel=6.0
  ;;
target)
  # Issue 5's target: the 400-post array at 3 um, 120 s lit + 120 s dark at dt = 1 s (< 5 min on
  # an H100). No USD; the wall time and frames come back, and the pictures.
  T=${TARGET_T:-540} showcase_run target --set output.usd=false
  ;;
lightdiag)
  # The run's light (circular posts, horizontal lamp, fresh material, self-shadowing off) step by
  # step with its ray lengths, then bench_light moved towards it one setting at a time. Session 5
  # found with it the grazing rays caught in zero-length cycles (563 ms instead of 29 ms on an H100).
  T=200 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport march --light-cutoff 1e-11
  T=60 run python3 benchmarks/bench_light.py --device cuda --posts 400 --transports march --direction 1 0 0
  T=60 run python3 benchmarks/bench_light.py --device cuda --posts 400 --transports march --direction 1 0 0 --fresh --shape circle
  T=60 run python3 benchmarks/bench_light.py --device cuda --posts 400 --transports march --direction 1 0 0 --fresh --shape circle --no-self-shadowing
  T=60 run python3 benchmarks/bench_light.py --device cuda --posts 400 --transports march --direction 1 0 0 --fresh --shape circle --no-self-shadowing --bvh sah
  ;;
versus)
  # OLD: a `git archive <commit> lcewarp kernels benchmarks | gzip` of an earlier main, run beside
  # this one on the same card (its package shadows this one's through PYTHONPATH, from $HOME).
  rm -rf "$HOME/old" "$HOME/oldpkg" && mkdir -p "$HOME/old" "$HOME/oldpkg" && tar -xzf "$OLD" -C "$HOME/old"
  cp -r "$HOME/old/lcewarp" "$HOME/oldpkg/" && cp -r "$HOME/old/kernels" "$HOME/oldpkg/lcewarp/kernels"
  light="--device cuda --posts 400 --transports march --direction 1 0 0 --fresh --shape circle --no-self-shadowing"
  (cd "$HOME" && PYTHONPATH="$HOME/oldpkg:$PYTHONPATH" T=90 run python3 "$HOME/old/benchmarks/bench_light.py" $light)
  T=90 run python3 benchmarks/bench_light.py $light
  T=90 run python3 benchmarks/light_profile.py --device cuda --posts 400 --repeats 5 --constructors lbvh
  (cd "$HOME" && PYTHONPATH="$HOME/oldpkg:$PYTHONPATH" T=60 run python3 "$HOME/old/benchmarks/bench_peers.py" --device cuda --n 10 --repeats 3)
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  T=45 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
  T=45 run python3 benchmarks/profile_newton.py --device cuda --case peers --repeats 3
  ;;
light400)
  light="--device cuda --posts 400 --transports march --direction 1 0 0 --fresh --shape circle --no-self-shadowing"
  T=120 run python3 benchmarks/bench_light.py $light --light-cutoffs 1e-11,1e-6,1e-5
  T=90 run python3 benchmarks/bench_light.py $light --bvh lbvh
  T=90 run python3 benchmarks/bench_light.py --device cuda --posts 400 --transports march
  T=120 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport march --light-cutoff 1e-11
  T=60 run python3 benchmarks/bvh_check.py --device cuda
  T=150 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda"
  ;;
first)
  light="--device cuda --posts 400 --direction 1 0 0 --fresh --shape circle --no-self-shadowing"
  T=120 run python3 benchmarks/bench_light.py $light --transports march,surface_march --light-cutoffs 1e-11,1e-5
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  peer_runs "$3" 90
  T=40 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
  T=80 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport march
  T=50 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march
  T=30 run python3 benchmarks/bvh_check.py --device cuda
  ;;
short)
  # Issue 3's light at 400 posts with each transport and issue 7's peers on one card, for a
  # session with little device time left (~6 minutes).
  light="--device cuda --posts 400 --direction 1 0 0 --fresh --shape circle --no-self-shadowing"
  T=150 run python3 benchmarks/bench_light.py $light --transports march,surface_march
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  peer_runs "$3" 80
  ;;
tiny)
  # Issue 3's 10 ms target alone, for a session with ~3 minutes of device time left.
  light="--device cuda --posts 400 --direction 1 0 0 --fresh --shape circle --no-self-shadowing"
  T=100 run python3 benchmarks/bench_light.py $light --transports surface_march,march --light-cutoffs 1e-11,1e-5
  T=60 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda and surface"
  exit 0
  ;;
second)
  # The whole step at 400 posts with each transport (session 5: the run's light was 160 ms of a
  # 517 ms step, against bench_light's 23-28 ms), and the CUDA light tests (CPU and CUDA agree).
  for t in march surface_march; do
    T=150 run python3 benchmarks/bench_arrays.py --device cuda --posts 400 --steps 2 --warmup 2 --rtol 1e-4 --light-transport $t
  done
  T=150 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda"
  ;;
open1)
  # What issues 3 and 7 still lack, in the order most wanted (a call cut short keeps what ran).
  light="--device cuda --posts 400 --direction 1 0 0 --fresh --shape circle --no-self-shadowing"
  T=100 run python3 benchmarks/bench_light.py $light --transports surface_march,march --light-cutoffs 1e-11,1e-5
  T=60 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda and surface"
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  peer_runs "$3" 90
  T=40 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
  T=60 run python3 benchmarks/light_profile.py --device cuda --posts 400 --repeats 5 --constructors none
  ;;
open2)
  T=120 run python3 -m pytest -q -p no:cacheprovider tests/test_mechanics.py tests/test_light.py -k "cuda and not surface"
  T=50 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march
  T=330 run timeout -s INT 320 python3 -m lcewarp study scenes/arrays/string-16-78um.toml --device cuda \
    --knobs voxel,dt,coupling,preconditioner,precision --out "$out/study16"
  ;;
last)
  # onepost's first half, for ~3 minutes of device time: the CUDA mechanics tests (the row-lanes
  # kernels against their twins), the peers' post, its kernels with the lanes on and off (they are
  # off by default until this has run), the run's light at cutoff 1e-5.
  T=60 run python3 -m pytest -q -p no:cacheprovider tests/test_mechanics.py -k "lane or cuda"
  T=35 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  T=45 run python3 benchmarks/profile_newton.py --device cuda --case peers --repeats 5 --no-lanes
  T=45 run python3 benchmarks/profile_newton.py --device cuda --case peers --repeats 5
  T=60 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march --light-cutoff 1e-5
  ;;
onepost)
  bash "$0" last "$out"
  T=70 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march --light-cutoff 1e-11
  T=90 run python3 benchmarks/multigrid_settings.py --device cuda --repeats 3
  T=50 run python3 benchmarks/bench_light.py --device cuda --posts 400 --direction 1 0 0 --fresh --shape circle \
    --no-self-shadowing --transports surface_march --light-cutoffs 1e-6
  T=40 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
  ;;
peersnow)
  bash "$0" peers "$out" "$3"
  T=45 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
  T=60 run python3 benchmarks/light_profile.py --device cuda --posts 400 --repeats 5 --constructors lbvh,sah
  ;;
lightprofile)
  T=240 run python3 benchmarks/light_profile.py --device cuda --posts 400
  T=60 run python3 benchmarks/bvh_check.py --device cuda
  T=120 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda"
  ;;
lanes)
  # Session 11, with the row lanes on by default: the peers on one card (issue 7's 10x), the lanes'
  # crossover by mesh size, and the dancing post's study on CUDA (~7 min).
  T=60 run python3 benchmarks/bench_peers.py --device cuda --n 10 --repeats 3
  peer_runs "$3" 120
  T=200 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 4 16 36 100 --preconditioners multigrid \
    --lanes-max-rows 0,131072,100000000
  T=150 run timeout -s INT 140 python3 -m lcewarp study scenes/default.toml --device cuda \
    --knobs voxel,dt,rtol,coupling --set simulation.duration=30.0 --out "$out/study-dancing"
  ;;
streams)
  # Session 11: the lights of a lamp pair on streams of their own (the light's tails overlap), the
  # run's light at the default cutoff, and the row lanes at their measured threshold (~4 min).
  T=90 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda or streams"
  T=90 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march
  T=90 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march --one-light-at-a-time
  T=40 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
  T=40 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5 --no-lanes
  T=150 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 16 36 100 --preconditioners multigrid \
    --lanes-max-rows 0,32768
  T=60 run python3 benchmarks/bench_light.py --device cuda --posts 400 --direction 1 0 0 --fresh --shape circle \
    --no-self-shadowing --transports surface_march,march --light-cutoffs 1e-5
  ;;
issue3ab)
  # Issue 3's last item against an older tree (BASELINE: a folder holding its lcewarp package,
  # e.g. git archive REV lcewarp kernels, kernels moved into lcewarp/): the light of bent posts,
  # this tree's then the older one's, the CUDA light tests, then issue3's breakdown (~5 min).
  bent_light
  T=90 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda or streams or where_the_posts"
  bent_light env PYTHONPATH="$BASELINE${PYTHONPATH:+:$PYTHONPATH}"
  light_breakdown
  ;;
final|issue3)
  # streams' most wanted first, for a short device call: the run's light with session 11's light
  # fixes, the CUDA light tests, the light of bent posts, the streams off, the light kernel by kernel
  # (issue3 stops there, ~5 min), then the mechanics' A/Bs (final, ~6 min).
  T=90 run python3 benchmarks/light_in_run.py --device cuda --posts 400 --steps 1 --transport surface_march
  T=90 run python3 -m pytest -q -p no:cacheprovider tests/test_light.py -k "cuda or streams or where_the_posts"
  bent_light
  light_breakdown
  if [ "$stage" = final ]; then
    T=40 run python3 benchmarks/profile_newton.py --device cuda --case warm --repeats 5
    T=90 run python3 benchmarks/bench_mechanics.py --device cuda --posts 1 100 --preconditioners multigrid --lanes-max-rows 0,32768
  fi
  ;;
study16)
  T=330 run timeout -s INT 320 python3 -m lcewarp study scenes/arrays/string-16-78um.toml --device cuda \
    --knobs voxel,dt,coupling,preconditioner,precision --out "$out/study16"
  ;;
esac
# The kernel cache, so that the next fresh machine can skip compiling (carry it back in .device/kcache).
[ -n "$cache" ] && [ -d "$cache" ] && tar -C "$cache" -czf "$out/kcache.tar.gz" . && ls -l "$out/kcache.tar.gz"
