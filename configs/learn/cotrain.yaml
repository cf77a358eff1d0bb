# Co-training on simulated robot hands and measured human data (the paper's Fig. 4 recipe):
# cotrain_ratio = amount of simulated data relative to the real data (1.0 was best in the paper).
data:
  sources:
    - {path: "runs/data/sim/*/plasticine", domain: sim, weight: 1.0}
    - {path: "runs/data/real/*/plasticine", domain: real, weight: 1.0}
  cotrain_ratio: 1.0
  val_fraction: 0.2
  rotate_z: true
  resample_points: 300
model:
  radius_object: 0.015
  radius_hand: 0.02
  max_neighbors: 16
  n_clusters: 8
  hidden: 128
  pre_steps: 3
  cluster_steps: 2
  post_steps: 2
  floor_feature: true
loss:
  no_correspondence: sinkhorn
optim:
  lr: 0.001
  batch_size: 32
  epochs: 100
  lr_decay: 0.98
run_dir: runs/cotrain
early_stopping_patience: 15
