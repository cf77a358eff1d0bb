# Table I at the `cpu` scale of Fig. 4 (bench/table1.py --preset configs/plan/table1_cpu.yaml): the
# tiny plasticine scene the cpu-scale models were trained on (1 cm grid, 4 cm cube settled to ~2.6 cm),
# the letter as the 1 cm grid can carve it (strokes 30 % of the slab wide = 12 mm, 1.5 cm deep; the slab
# 2.7 cm high like the settled dough's top) at 300 target points, and 300 observed object particles:
# from 300 points on the unpressed slab is ~1e-3 m farther from the letter than a second sampling of it
# (docs/results.md, Table I), the range a plan can gain in. The models of the Fig. 4 sweep saw 64 hand
# particles per frame (its hand_points), so the world-model dynamics keep 64.
env: configs/envs/plasticine_tiny.yaml
env_overrides: [n_object_particles=300]
hand: ability
seed: 0
target: {kind: letter, letter: X, size: 0.04, height: 0.027, depth: 0.015, stroke_width: 0.3, n_points: 300}
dynamics: simulator
hand_points: 64
sim_batch: 8
cost: chamfer
action: {horizon: 1, steps: 10, return_steps: 3}   # the data's 10-step primitives, then back up: presses do not pile up
planner: {method: cem, samples: 32, iterations: 3, elite_fraction: 0.25}
replans: 3
execute: 1
out: runs/plan/table1_cpu
