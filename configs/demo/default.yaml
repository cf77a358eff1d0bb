# `make demo` / `crosshand demo --out runs/demo`: the main job end to end on a CPU (crosshand.pipeline).
# Every knob is a scale knob; run bigger with dotted overrides, e.g.
#   crosshand demo --out runs/demo_big sim.episodes=40 measured.episodes=40 train.epochs=40 \
#       train.steps_per_epoch=50 train.hidden=128 plan.samples=128 plan.iterations=5 plan.replans=4
out: runs/demo
env: configs/demo/plasticine.yaml      # the story's plasticine scene (1 cm grid, frictionless table): the robots'
                                       # simulator, the measured domain's and the planner's (whose table grips: plan.table_friction)
sim:                                   # crosshand generate on configs/data/tiny.yaml (coarse envs)
  preset: configs/data/tiny.yaml
  hands: [ability, leap]               # the robot hands the models learn from
  tasks: [plasticine, push]
  episodes: 4                          # per hand and task
  steps_per_primitive: 8
measured:                              # crosshand generate, profile real (configs/data/real_standin.yaml)
  preset: configs/data/real_standin.yaml
  hand: human
  episodes: 8
  primitives: 2                        # two random primitives per episode, 6 steps each: the dough moves
  steps_per_primitive: 6               # ~1.7x the observation noise (one 8-step primitive: 0.9x)
  seed: 1000
  hidden:                              # drawn per episode, sealed in label files outside the data
    floor.friction: {dist: uniform, low: 0.8, high: 1.2}   # the real table grips the dough (Coulomb mu)
  camera_pixels: [320, 240]            # the preset's four D435-like cameras, same field of view
  points: 400                          # per frame: the same noise floor as 600 (4.0 mm, SNR 1.69); 200 at 160x120: 0.8x
  surface_radius: 0.003
  # secret: the key of the hidden draws and the sensor noise; left out, a fixed public key
  # (crosshand/pipeline/config.py DEMO_SECRET), so every run measures the same data; secret="" draws a
  # fresh key per run (then two runs differ in their hidden frictions and noise)
train:                                 # crosshand train on configs/learn/cotrain.yaml, same budget for both
  preset: configs/learn/cotrain.yaml
  cotrain_ratio: 1.0                   # sim : measured
  epochs: 2                            # 2 x 9 = 18 optimiser steps: one validation pass per epoch, so
  steps_per_epoch: 9                   # fewer, longer epochs cost less (3 x 6: one pass more per model)
  batch_size: 8
  hidden: 32
  n_clusters: 2
  max_neighbors: 8
  resample_points: 200
  val_fraction: 0.4
  split_seed: 3                        # episodes are split by a hash of their names: with 8 measured episodes
                                       # this holds out 4 (both models are scored on the same 4, paired)
  horizons: [2, 4]
  cpu_threads: 1                       # torch threads (1: robust on shared cores; more on a machine of your own)
  # lighter message passing than the preset; measured clouds trained on the Chamfer distance, the metric they
  # are scored on (the preset's Sinkhorn runs ~150 log-domain iterations per batch: 3/4 of this step's time)
  overrides: [model.pre_steps=2, model.cluster_steps=1, model.post_steps=1, loss.no_correspondence=chamfer]
plan:                                  # crosshand plan on configs/plan/tiny.yaml
  preset: configs/plan/tiny.yaml
  hand: xhand                          # neither model saw it
  letter: X
  samples: 16
  iterations: 2
  replans: 2
  oracle: false                        # true: also plan with the simulator itself as dynamics (the reference
                                       # row; ~4 CPU minutes more: 24 x 3 x 3 held all 3 replans on this scene)
  hold_if_worse: false                 # execute each replan's best plan: at this scale the models' predicted
                                       # gains are below their own error (true held every replan of both)
  table_friction: 1.0                  # the robot presses on the measured world's table, which grips (the
                                       # centre of measured.hidden's floor.friction draw); on the frictionless
                                       # table of the robots' data a press sets the dough gliding for good
  # the letter as the 1 cm grid can carve it: strokes 30% of the 4 cm slab wide (1.2 cm), pressed
  # 1.5 cm deep; 100 target points like the scene's 100 observed particles; the slab 2.7 cm high,
  # so its top layer sits where the settled dough's top particles do (26 mm; at 3 cm every press
  # moved the dough away from the target's top)
  overrides: [target.stroke_width=0.3, target.depth=0.015, target.n_points=100, target.height=0.027]
diagnose:
  model: configs/demo/diagnose_model.yaml
  window: 4
  fitter: gauss_newton
  shortlist: 2                         # candidates fitted after screening (3 x 2 rounds: 27 batched solves;
  max_rounds: 1                        # 2 x 1 round: 11, and the same answer on this data)
  numerical: false
  bootstrap_refits: 0                  # off: 4 refits cost ~190 s here (the whole demo 10.1 min on a cold
                                       # 2-core machine instead of ~7), and the effect's parameter here ends
                                       # at its range's bound, which the correction leaves as it is
min_free_disk_mb: 500
# steps whose Taichi kernels build without the advanced optimisation passes: ~0.3x the build time,
# ~1.45x the run time; data and planning are compile-bound, the diagnosis is run-bound
# (crosshand.sim.backend.kernel_build; bench/compile.py --demo)
fast_compile: [1_data, 3_plan]
progress: true
