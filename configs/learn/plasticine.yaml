# Plasticine reshaping (the paper's Plasticine Reshaping), simulated hands only.
data:
  sources:
    - {path: "runs/data/sim/*/plasticine", domain: sim, weight: 1.0}
  val_fraction: 0.2
  rotate_z: true
  history: 1
  # random-walk input noise on the dough (m; learn/data/windows.py): with the base below, held-out
  # hand 10-step Chamfer 11.1 -> 8.2 mm, EMD 7.5 -> 6.2 mm, 10-step MSE unchanged, one-step MSE
  # 1.03e-6 -> 1.40e-6 m^2 worse (docs/results.md, CPU ablations)
  noise_std: 0.0003
model:
  radius_object: 0.015
  radius_hand: 0.02
  max_neighbors: 16
  # relation effects averaged per relation type instead of summed (learn/model/particle_model.py):
  # the sum grows with the in-degree, and the camera clouds of the measured domain give a dough
  # particle ~16 object neighbours against 6.45 in the 50-particle simulated episodes; the summed
  # sim-only Fig. 4 model ran away on them (25-step Chamfer 83 mm; docs/results.md, Fig. 4 session 12/13)
  aggregation: mean
  n_clusters: 8
  hidden: 128
  pre_steps: 3
  cluster_steps: 2
  post_steps: 2
  history: 1
  floor_feature: true
  # the network corrects "each dough particle near the hand moves with its nearest hand particle"
  # (physics_prior.py): held-out hand one-step MSE 1.06e-6 -> 1.03e-6, 10-step MSE 1.09e-4 ->
  # 1.03e-4 m^2 (both now below every baseline), 10-step Chamfer 9.8 -> 11.1 mm and EMD 7.2 -> 7.5 mm
  # worse (docs/results.md, CPU ablations; no variant beat the baselines' Chamfer/EMD there)
  base: follows_hand
  base_contact_distance: 0.01
optim:
  lr: 0.001
  batch_size: 32
  epochs: 100
  # cosine from lr to 0 over the run's steps (learn/train/lr_schedule.py): held-out allegro, 1500
  # steps, seeds 0-2, every column below the exponential 0.98/epoch by the seed means, one-step MSE
  # significantly (docs/results.md, eighth round). A one-epoch run (Fig. 4) ends at lr 0, so its last
  # checkpoint, the one kept, is the annealed one
  lr_schedule: cosine
  lr_decay: 1.0
eval:
  horizons: [5, 10]
run_dir: runs/plasticine
early_stopping_patience: 15
