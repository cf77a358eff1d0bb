# Rigid box pushing (the paper's Object Pushing): all simulated hands of a generated dataset.
data:
  sources:
    - {path: "runs/data/sim/*/push", domain: sim, weight: 1.0}
  val_fraction: 0.2
  rotate_z: true
  history: 1
  # random-walk input noise on the object (m; learn/data/windows.py): with the base below, the
  # held-out hand's 10-step MSE 7.18e-4 -> 5.09e-4 m^2 at 3e-4 (docs/results.md, CPU ablations)
  noise_std: 0.0003
  # the noise falls linearly to 0 over the run (learn/data/mixture.py noise_scale): held-out one-step
  # MSE -9.1e-7 +- 5e-7 m^2 paired over 3 training seeds (2.10e-5 -> 2.01e-5), the 10-step columns
  # unchanged within the seed spread (docs/results.md, CPU ablations, fourth round)
  noise_anneal_end: 1.0
model:
  radius_object: 0.02
  radius_hand: 0.025
  max_neighbors: 16
  n_clusters: 8
  hidden: 128
  # leaf propagation steps before / after the cluster stage: 3 + 2 -> 5 + 3 lowered every held-out
  # column (one-step Chamfer -0.34 mm, significant; 10-step Chamfer 1.49 -> 1.43 cm, now below
  # follows-the-hand; none worse) at this budget (docs/results.md, CPU ablations, third round)
  pre_steps: 5
  cluster_steps: 2
  post_steps: 3
  history: 1        # the last object displacement as input (velocity): see docs/results.md
  # the network corrects "the box moves with the hand particles touching it" (physics_prior.py):
  # held-out hand 10-step MSE 1.42e-3 -> 7.18e-4 m^2, Chamfer 3.5 -> 2.1 cm (docs/results.md, CPU
  # ablations); the rigid projection on top made 10-step errors worse there (7.2e-4 -> 9.5e-4), so off
  base: follows_hand_rigid
  base_contact_distance: 0.01
  # the box moves only by the part of each hand particle's step that enters a 1 cm shell around the hull of
  # its particles, along the face normal (physics_prior.py), not by the mean step of the hand particles within
  # 1 cm: held out (allegro, 64 kept hand particles, seeds 0 and 1, each paired per episode), every column below
  # the DPI-Net configuration at both seeds by the means (significantly all five at seed 0, four at seed 1, all five
  # with the episodes averaged over the seeds), one-step MSE 7.94e-6 / 7.49e-6 against 8.85e-6 / 7.67e-6 (the
  # distance rule lost it, 9.66e-6 at seed 0), 10-step Chamfer 1.17 / 1.13 cm against 1.53 / 1.56 (docs/results.md,
  # tenth and eleventh rounds)
  base_contact_rule: push_out
  # the prediction projected onto the closest rigid motion in eval mode only (training fits the per-particle
  # field; model.rigid_projection, which trains through it, made 10-step errors worse above): on the 93
  # validation episodes of the training hands lower on every column at both seeds and at both of the last two
  # checkpoints (10-step Chamfer -0.43 to -0.60 mm, significant); held out, at the pick: one-step MSE -0.5%,
  # 10-step Chamfer -0.1 mm, EMD -0.12 / -0.19 mm (docs/results.md, eighth round)
  rigid_projection_at_inference: true
loss:
  # multi-step loss along the model's own 3-step rollout (learn/train/objective.py): with the base,
  # held-out hand 10-step MSE 7.18e-4 -> 4.54e-4 m^2, Chamfer 2.13 -> 1.46 cm, EMD 1.61 -> 1.06 cm,
  # all three below every baseline (docs/results.md, CPU ablations); costs 3x the compute per step
  unroll: 3
optim:
  lr: 0.001
  batch_size: 32
  epochs: 100
  # cosine from lr at the first step to 0 after the run's last (learn/train/lr_schedule.py; was exponential,
  # 0.98 per epoch): with 256 episodes per hand and the rollout selection below, the checkpoint picked
  # beat all three baselines on all five held-out columns at both training seeds of a 5-epoch CPU run (seeds
  # 0 / 1: 10-step MSE 2.65e-4 / 2.78e-4 against follows-the-hand's 2.82e-4, 10-step Chamfer 1.21 / 1.21
  # against 1.22 cm, EMD 8.1 / 8.2 against 8.9 mm, one-step MSE 1.00e-5 / 0.89e-5 and Chamfer 1.47 / 1.46 mm
  # against constant velocity's 1.05e-5 and 1.50 mm; the margins n.s. but one-step MSE at seed 1) where the
  # exponential decay on 16 per hand lost 10-step Chamfer by 2.4-3.0 mm (docs/results.md, seventh round)
  lr_schedule: cosine
  lr_decay: 1.0
eval:
  horizons: [5, 10]
run_dir: runs/push
early_stopping_patience: 15
# the best checkpoint is the one with the lowest 10-step rollout MSE on the training hands' validation
# episodes (learn/train/rollout_selection.py), not the one-step validation loss: on the runs above the loss
# picked the last epoch (10-step MSE 2.75e-4 / 3.07e-4 held out), the rollout error the fourth, 1200 of 1500
# steps (2.65e-4 / 2.78e-4) (docs/results.md, seventh round)
select_on: rollout10_mse
