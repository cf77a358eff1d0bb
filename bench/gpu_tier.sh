#!/usr/bin/env bash
# The CUDA tier on a GPU node (offline: uses the bundle of bench/offline/bundle.py):
#   bash bench/gpu_tier.sh [tests|bench|all|"bench tests"] [.whl/bundle.tar.xz]
# (the stages run in the order named; all = tests then bench)
# tests: every Taichi, coupling, collider and learning test that can run on CUDA
#        (CROSSHAND_TEST_ARCH=cuda; gpu-marked tests included, slow and hardware ones not);
# bench: the MPM, coupled-env, world-model and replan benchmarks on cuda.
# Logs go to $OUT (the device tool's result folder) when it is set, else to runs/gpu_tier/.
# Time caps (seconds), so that one stage running long leaves the others their turn:
#   TIER_TEST_S (tests, default 300), TIER_BENCH_S (each benchmark, default 120);
#   TIER_WORKERS: pytest-xdist workers for the tests (default 8; 0 runs them in one process);
#   TIER_BENCHES: which benchmarks, in the order to run them (default "mpm env_b1 env_b16 wm plan").
# If the checkout holds .gl/*.deb (the Vulkan/EGL loaders, see the device notes), they are unpacked
# first so SAPIEN's renderer finds a loader.
what=${1:-all}
[ "$what" = all ] && what="tests bench"
bundle=${2:-.whl/bundle.tar.xz}
out=${OUT:-runs/gpu_tier}
mkdir -p "$out"
export PYTHONUNBUFFERED=1 NCCL_NVLS_ENABLE=0
if compgen -G ".gl/*.deb" >/dev/null; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done; ldconfig
fi
t0=$(date +%s)
source bench/offline/install.sh "$bundle" || exit 1
echo "install: $(( $(date +%s) - t0 )) s" | tee "$out/versions.txt"
python3 -c "import numpy, taichi, sapien, torch; print('numpy', numpy.__version__, 'taichi', taichi.__version__, 'sapien', sapien.__version__, 'torch', torch.__version__, torch.cuda.get_device_name(0))" 2>&1 | tee -a "$out/versions.txt"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >> "$out/versions.txt" 2>&1
rc=0
run_tests() {
  workers=${TIER_WORKERS:-8}
  xdist=()
  [ "$workers" -gt 0 ] && python3 -c "import xdist" 2>/dev/null && xdist=(-n "$workers")
  # -P: the checkout's folders come from PYTHONPATH (install.sh), never from a bare cwd entry.
  # -rfE: the failures' one-line reasons in the summary; -v with xdist prints each result as it
  # lands, so a log cut by the cap still says which tests passed and failed.
  CROSSHAND_TEST_ARCH=cuda timeout "${TIER_TEST_S:-300}" python3 -P -m pytest -v -rfE -p no:cacheprovider \
      -m "not slow and not hardware" --timeout 240 -o addopts="--import-mode=importlib" "${xdist[@]}" \
      tests/sim tests/learn tests/robots > "$out/cuda_tests.log" 2>&1
  rc=$?
  echo "cuda tests: exit $rc after $(( $(date +%s) - t0 )) s (124: cut by the cap)"
  tail -25 "$out/cuda_tests.log"
}
run_benches() {
  # in the order TIER_BENCHES names them, so that a short device budget goes to what matters first
  cap=${TIER_BENCH_S:-120}
  for name in ${TIER_BENCHES:-mpm env_b1 env_b16 wm plan}; do
    case $name in
      mpm) args=(bench/mpm.py --arch cuda --stages) ;;
      env_b1) args=(bench/env.py --arch cuda --batch 1) ;;
      env_b16) args=(bench/env.py --arch cuda --batch 16 --skip-push) ;;
      wm) args=(bench/world_model.py --device cuda --amp --skip-loop-train) ;;
      plan) args=(bench/plan.py latency --device cuda --samples 300 --iterations 10 --horizon 3) ;;
      *) echo "gpu_tier.sh: unknown benchmark '$name' (mpm env_b1 env_b16 wm plan)" >&2; rc=2; continue ;;
    esac
    timeout "$cap" python3 -P "${args[@]}" > "$out/bench_$name.log" 2>&1
    echo "== bench_$name.log: exit $? after $(( $(date +%s) - t0 )) s"; tail -15 "$out/bench_$name.log"
  done
}
for stage in $what; do
  case $stage in
    tests) run_tests ;;
    bench) run_benches ;;
    *) echo "gpu_tier.sh: unknown stage '$stage' (tests, bench, all)" >&2; exit 2 ;;
  esac
done
exit $rc
