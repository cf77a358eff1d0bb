#!/usr/bin/env bash
# World-model acceptance at the generator's particle counts (300 object + 600 hand particles) on a
# GPU node, offline (issue 17: "train at the generator's particle counts, on a GPU where the CPU is
# too slow"). The CPU rounds of docs/results.md keep 64 hand particles; this keeps all of them.
#   bash bench/gpu_acceptance.sh [.whl/bundle.tar.xz]
# (bundle "none": this checkout's .venv, e.g. a CPU smoke run: ACC_DEVICE=cpu ACC_TRAIN_EPISODES=4
#  ACC_HELDOUT_EPISODES=2 ACC_SHARDS=2 ACC_STEPS=4 bash bench/gpu_acceptance.sh none)
# Settings (environment): ACC_TRAIN_EPISODES (per training hand, default 128), ACC_HELDOUT_EPISODES
# (allegro, default 64), ACC_SHARDS (generator processes per hand, default 4), ACC_STEPS (optimiser
# steps per model, default 1200), ACC_TRAIN_S (time cap of the trainings, default 300), ACC_DEVICE (default cuda).
# Push: trained on ability + xhand, allegro held out; ours (configs/learn/push.yaml) and the paper's
# DPI-Net configuration side by side on one GPU, then one merged table. Results go to $OUT (the
# device tool's result folder) when it is set, else to runs/gpu_acceptance/.
bundle=${1:-.whl/bundle.tar.xz}
out=${OUT:-runs/gpu_acceptance}
work=${ACC_WORK:-/tmp/crosshand-acceptance}
train_eps=${ACC_TRAIN_EPISODES:-128}
held_eps=${ACC_HELDOUT_EPISODES:-64}
shards=${ACC_SHARDS:-4}
steps=${ACC_STEPS:-1200}
mkdir -p "$out" "$work"
export PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1
t0=$(date +%s)
if [ "$bundle" = none ]; then  # a smoke run here: the checkout's venv, no bundle
  py=${ACC_PYTHON:-.venv/bin/python}
else
  source bench/offline/install.sh "$bundle" || exit 1
  py=python3
fi
echo "install: $(( $(date +%s) - t0 )) s" | tee "$out/acceptance_full.log"

# Generation: every hand in `shards` processes (the local backend is one process), each its own
# root (a generate root belongs to one config) and seed, then the files gathered under one root with
# the shard in their names.
gen() {  # gen <hand> <episodes per shard> <shard>
  "$py" -P -m crosshand.cli generate --config configs/data/tiny.yaml out="$work/shard_$1_$3" "hands=[$1]" \
    "tasks=[push]" episodes="$2" seed=$(( 1000 * $3 )) backend=local progress=false \
    episode.n_primitives=2 episode.steps_per_primitive=10 \
    envs.push.preset=configs/envs/push.yaml envs.push.articulation.convex=hull \
    > "$work/gen_$1_$3.log" 2>&1
}
for k in $(seq 0 $(( shards - 1 ))); do
  gen ability $(( train_eps / shards )) "$k" &
  gen xhand $(( train_eps / shards )) "$k" &
  gen allegro $(( held_eps / shards )) "$k" &
done
wait
for k in $(seq 0 $(( shards - 1 ))); do
  for d in "$work/shard_"*"_$k"/*/push; do
    hand=$(basename "$(dirname "$d")")
    mkdir -p "$work/data/$hand/push"
    for f in "$d"/*.h5; do mv "$f" "$work/data/$hand/push/s${k}_$(basename "$f")"; done
  done
done
echo "generate: $(( $(date +%s) - t0 )) s; episodes: $(ls "$work"/data/*/push/*.h5 | wc -l)" | tee -a "$out/acceptance_full.log"
tail -3 "$work"/gen_allegro_0.log >> "$out/acceptance_full.log"

# The two trainings side by side (one GPU holds both), then one table from their rows.
acc() {  # acc <label> <json> <model>
  timeout "${ACC_TRAIN_S:-300}" "$py" -P bench/acceptance.py --data "$work/data" --tasks push \
    --hands ability xhand allegro --held-out allegro --models "$3" --steps "$steps" --epochs 4 \
    --batch 8 --hand-points 0 --device "${ACC_DEVICE:-cuda}" --seed 0 --threads 1 --work "$work/train_$1" \
    --out "$work/$1.md" --json "$out/$2" > "$out/acceptance_$1.log" 2>&1
  echo "$1: exit $? after $(( $(date +%s) - t0 )) s" | tee -a "$out/acceptance_full.log"
}
acc ours ours.json ours &
acc dpi dpi.json "DPI-Net config" &
wait
"$py" -P bench/acceptance.py --data "$work/data" --tasks push --hands ability xhand allegro \
  --held-out allegro --merge "$out/ours.json" "$out/dpi.json" --out "$out/acceptance_full.md" \
  --json "$out/merged.json" >> "$out/acceptance_full.log" 2>&1
echo "total: $(( $(date +%s) - t0 )) s" | tee -a "$out/acceptance_full.log"
cat "$out/acceptance_full.md" 2>/dev/null
