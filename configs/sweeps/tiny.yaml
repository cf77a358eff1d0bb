# Smoke sweep on toy data (seconds per trial on a CPU):
#   .venv/bin/python -m crosshand.learn.data.synthetic --out runs/data/toy --episodes 12 --embodiments ball bar fork
kind: embodiment_scaling
base_config: configs/learn/tiny.yaml
base_overrides: [optim.epochs=2, optim.steps_per_epoch=3]
out_dir: runs/sweeps/tiny
tasks: [push]
hands: [ball, bar, fork]
targets: [ball]
data_path: runs/data/toy/sim/{hand}/push
eval_horizons: [2]
resources: {cpus: 1, gpus: 0}
