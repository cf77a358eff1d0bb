# Plasticine, simulator as dynamics (the oracle), the coarse tiny env: a smoke run of the closed
# loop (a few minutes on a loaded 2-core CPU). The target: an X pressed into a 4 cm slab.
env: configs/envs/plasticine_tiny.yaml
hand: ability
seed: 0
target: {kind: letter, letter: X, size: 0.04, height: 0.03, depth: 0.01, n_points: 50}
dynamics: simulator
sim_batch: 4
cost: chamfer
action: {horizon: 1, steps: 4, return_steps: 2}   # back to the start pose after each primitive: presses do not pile up
planner: {method: cem, samples: 8, iterations: 2, elite_fraction: 0.25}
replans: 2
execute: 1
out: runs/plan/tiny
