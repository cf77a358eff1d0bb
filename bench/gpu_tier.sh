#!/usr/bin/env bash
# The CUDA tier on a GPU node (offline: uses the bundle of bench/offline/bundle.py):
#   bash bench/gpu_tier.sh [tests|bench|all] [.whl/bundle.tar.xz]
# tests: every Taichi, coupling, collider and learning test that can run on CUDA
#        (CROSSHAND_TEST_ARCH=cuda; gpu-marked tests included, slow and hardware ones not);
# bench: the MPM, coupled-env and world-model benchmarks on cuda.
# Logs go to $OUT (the device tool's result folder) when it is set, else to runs/gpu_tier/.
what=${1:-all}
bundle=${2:-.whl/bundle.tar.xz}
out=${OUT:-runs/gpu_tier}
mkdir -p "$out"
export PYTHONUNBUFFERED=1 NCCL_NVLS_ENABLE=0
source bench/offline/install.sh "$bundle" || exit 1
python3 -c "import taichi, sapien, torch; print('taichi', taichi.__version__, 'sapien', sapien.__version__, 'torch', torch.__version__, torch.cuda.get_device_name(0))" 2>&1 | tee "$out/versions.txt"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >> "$out/versions.txt" 2>&1
rc=0
if [ "$what" = tests ] || [ "$what" = all ]; then
  # -P: the checkout's folders come from PYTHONPATH (install.sh), never from a bare cwd entry
  CROSSHAND_TEST_ARCH=cuda timeout 420 python3 -P -m pytest -q -p no:cacheprovider -m "not slow and not hardware" \
      --timeout 300 -o addopts="--import-mode=importlib" tests/sim tests/learn tests/robots 2>&1 | tee "$out/cuda_tests.log" | tail -40
  rc=${PIPESTATUS[0]}
fi
if [ "$what" = bench ] || [ "$what" = all ]; then
  python3 -P bench/mpm.py --arch cuda --stages 2>&1 | tee "$out/bench_mpm.log"
  python3 -P bench/env.py --arch cuda --batch 1 2>&1 | tee "$out/bench_env_b1.log"
  python3 -P bench/env.py --arch cuda --batch 16 --skip-push 2>&1 | tee "$out/bench_env_b16.log"
  python3 -P bench/world_model.py --device cuda --amp --skip-loop-train 2>&1 | tee "$out/bench_wm.log"
fi
exit $rc
