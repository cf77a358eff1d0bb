# Trains in seconds on a CPU: smoke tests and CLI checks on toy data.
# Toy data: .venv/bin/python -m crosshand.learn.data.synthetic --out runs/data/toy_push --episodes 30
data:
  sources:
    - {path: runs/data/toy_push/sim, domain: sim, weight: 1.0}
  val_fraction: 0.25
  rotate_z: false
model:
  radius_object: 0.015
  radius_hand: 0.02
  max_neighbors: 8
  n_clusters: 2
  hidden: 32
  pre_steps: 2
  cluster_steps: 1
  post_steps: 1
optim:
  lr: 0.003
  batch_size: 16
  epochs: 4
  steps_per_epoch: 10
eval:
  horizons: [2, 3]
run_dir: runs/tiny
device: cpu
cpu_threads: 1
early_stopping_patience: 0
