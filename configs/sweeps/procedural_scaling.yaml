# Beyond the paper: the embodiment-scaling curve continued with procedural hands (docs/results.md,
# "Beyond the paper: scaling with procedural hands"). Targets are real robot hands scored on their
# own held-out episodes; the training subsets are sampled (3 per size x) from the other robot hands
# and 16 procedural hands that only train, the same subsets for both targets (learn/sweep/subsets.py).
# 2 targets x (5 sizes x 3 subsets + target-only + all) = 34 trials; share_training: 18 trainings.
# Data: 16 episodes per hand of the settled-dough tiny scene (the procedural hands generated with
# runs/acceptance/data_settled/generate_config.yaml into a root of their own), every hand linked into
# runs/reproduce_cpu/data/sim_procedural/<hand>: not into .../data/sim, whose sim/*/{task} glob is the
# simulated source of the cpu-scale Fig. 4 (its co-training data would grow by 16 hands).
# The CPU scale of the cpu-scale Fig. 2 (the training budget is fixed in optimiser steps):
#   crosshand sweep --config configs/sweeps/procedural_scaling.yaml
kind: embodiment_scaling
base_config: configs/learn/plasticine.yaml
base_overrides: [optim.batch_size=8, optim.epochs=2, optim.steps_per_epoch=300, early_stopping_patience=0,
                 cpu_threads=1, device=cpu]
out_dir: runs/sweeps/procedural_scaling
tasks: [plasticine]
seeds: [0]
hands: [ability, xhand, allegro, leap]
targets: [ability, xhand]
# procedural/4 and /15 left out: 14 of their 16 episodes each leave the dough still (largest particle
# motion over an episode, median 0.12 and 0.04 mm against 4.7-26 mm for the other hands); /16 and /17 instead
train_pool: [procedural/0, procedural/1, procedural/2, procedural/3, procedural/5, procedural/6, procedural/7,
             procedural/8, procedural/9, procedural/10, procedural/11, procedural/12, procedural/13,
             procedural/14, procedural/16, procedural/17]
subset_sizes: [1, 2, 4, 8, 16]
subsets_per_size: 3
subset_seed: 0
data_path: runs/reproduce_cpu/data/sim_procedural/{hand}/{task}
metric: one_step_mse
eval_horizons: [5, 10]
eval_emd: true
eval_first_frame: 3
hand_points: 64
share_training: true
backend: local
resources: {cpus: 1, gpus: 0}
