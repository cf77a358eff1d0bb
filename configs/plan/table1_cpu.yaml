# Table I at the `cpu` scale of Fig. 4 (bench/table1.py --preset configs/plan/table1_cpu.yaml): the
# tiny plasticine scene the cpu-scale models were trained on (1 cm grid, 4 cm cube settled to ~2.6 cm),
# the letter as the 1 cm grid can carve it (strokes 30 % of the slab wide = 12 mm, 1.5 cm deep; the slab
# 2.7 cm high like the settled dough's top) at 300 target points. 100 observed object particles (the
# measured clouds' count in the Fig. 4 training; a model call costs ~5x more at 300, 52 s CPU for 32
# samples): 100 of the unpressed slab lie 7.04e-3 m from the 300-point letter, 100 of the letter
# itself 5.77e-3 m, so 1.27e-3 m is the range a plan can gain in (docs/results.md, Table I, session 12).
# The models of the Fig. 4 sweep saw 64 hand particles per frame (its hand_points): the world-model
# dynamics keep 64. Checkpoints record their count (dataset.hand_points) and planning takes it from there;
# the value stays here for checkpoints written before that record, and is checked against the record.
env: configs/envs/plasticine_tiny.yaml
env_overrides: [n_object_particles=100]
hand: ability
seed: 0
target: {kind: letter, letter: X, size: 0.04, height: 0.027, depth: 0.015, stroke_width: 0.3, n_points: 300}
dynamics: simulator
hand_points: 64
sim_batch: 8
cost: chamfer
# the data's 10-step primitives, then back up (presses do not pile up), then 4 steps holding the start pose: the
# wrist drives end a 3-step return 45-56 mm behind it, and an XHand catching up dragged the dough 2.4 mm (the
# session-12 oracle's 'holding still costs 0.4e-3 m', docs/results.md, Table I, session 13); session 12 ran with 0
action: {horizon: 1, steps: 10, return_steps: 3, settle_steps: 4}
planner: {method: cem, samples: 16, iterations: 2, elite_fraction: 0.25}
replans: 2
execute: 1
out: runs/plan/table1_cpu
