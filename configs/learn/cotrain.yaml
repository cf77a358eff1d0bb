# Co-training on simulated robot hands and measured human data (the paper's Fig. 4 recipe):
# cotrain_ratio = amount of simulated data relative to the real data (1.0 was best in the paper).
# The model and optimiser are configs/learn/plasticine.yaml's (the reasons are written there; a test
# keeps the two equal), so a co-training sweep and bench/reproduce.py's Fig. 4 train the same network.
data:
  sources:
    - {path: "runs/data/sim/*/plasticine", domain: sim, weight: 1.0}
    - {path: "runs/data/real/*/plasticine", domain: real, weight: 1.0}
  cotrain_ratio: 1.0
  val_fraction: 0.2
  rotate_z: true
  resample_points: 300
  history: 1
  noise_std: 0.0003
model:
  radius_object: 0.015
  radius_hand: 0.02
  max_neighbors: 16
  aggregation: mean
  n_clusters: 8
  hidden: 128
  pre_steps: 3
  cluster_steps: 2
  post_steps: 2
  history: 1
  floor_feature: true
  base: follows_hand
  base_contact_distance: 0.01
loss:
  no_correspondence: sinkhorn
  # Measured clouds (docs/results.md, Fig. 4 reading): the set distance between sparse, independent
  # draws of consecutive frames pulls a "nothing moves" prediction inward and its bottom up, and a
  # model fitted to it contracts a little every step, which its rollouts compound (to half the
  # cloud's size in 25 steps at 100 points per frame).
  # sampling_debias: true subtracts that pull, estimated per window on a second draw of frame t
  #   disjoint from the input (needs data.resample_points > 0 and twice that many points per frame).
  # unroll: K > 1 trains K-step rollouts against the K observed frames (both domains), so the
  #   motion accumulated over K frames rises above the sampling noise; unroll_after: 0.5 keeps the
  #   first half of the run one-step (K times cheaper).
  # The cpu-scale Fig. 4 (bench/reproduce.py) uses sampling_debias, unroll 5, unroll_after 0.5.
optim:
  lr: 0.001
  batch_size: 32
  epochs: 100
  lr_schedule: cosine
  lr_decay: 1.0
run_dir: runs/cotrain
early_stopping_patience: 15
