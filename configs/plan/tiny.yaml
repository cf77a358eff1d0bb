# Plasticine, simulator as dynamics (the oracle), the coarse tiny env: a smoke run of the closed
# loop (a few minutes on a loaded 2-core CPU). The target: an X pressed into a 4 cm slab.
env: configs/envs/plasticine_tiny.yaml
hand: ability
seed: 0
target: {kind: letter, letter: X, size: 0.04, height: 0.03, depth: 0.01, n_points: 50}
dynamics: simulator
sim_batch: 4
cost: chamfer
# back to the start pose after each primitive (presses do not pile up), then 4 steps holding it: the wrist
# drives end the 2-step return from a 45-degree yaw press 45 mm (Ability) / 56 mm (XHand) behind it, and
# the loop would observe, and replan from, a hand still travelling; 4 held steps: 0.7 / 0.8 mm (2: 5.4 / 6.4)
# (`python bench/plan.py lag --preset configs/plan/tiny.yaml`, docs/results.md, settle steps, session 13).
# The demo's planning step runs this preset, so it settles too
action: {horizon: 1, steps: 4, return_steps: 2, settle_steps: 4}
planner: {method: cem, samples: 8, iterations: 2, elite_fraction: 0.25}
replans: 2
execute: 1
out: runs/plan/tiny
