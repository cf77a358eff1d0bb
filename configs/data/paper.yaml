# Paper scale (Sec. IV): 100 random-action episodes per hand per task, six simulated hands,
# plasticine reshaping and box pushing.
#   crosshand generate --config configs/data/paper.yaml            # local Ray, all cores
#   crosshand generate --config configs/data/paper.yaml --ray-address auto arch=cuda gpus_per_worker=0.25
# Writes runs/data/sim/<hand>/<task>/, where configs/learn/push.yaml, configs/learn/cotrain.yaml and
# configs/sweeps/*.yaml read the simulated data.
out: runs/data/sim
hands: [ability, allegro, xhand, leap, shadow, shadow_no_forearm]
tasks: [plasticine, push]
episodes: 100
seed: 0
batch: 4
episode:
  n_primitives: 1
  steps_per_primitive: 30
envs:
  plasticine: {preset: configs/envs/plasticine.yaml}
  push: {preset: configs/envs/push.yaml}
backend: ray
compression: lzf
