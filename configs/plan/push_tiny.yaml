# Box pushing, simulator as dynamics: turn and move the box to a pose (SAPIEN only, fast).
env: configs/envs/push_tiny.yaml
hand: ability
seed: 0
target: {kind: box, position: [0.03, 0.0], yaw: 0.0}
dynamics: simulator
sim_batch: 8
# Push curls the idle fingers down past the palm: commanded into the table, where SAPIEN stops them.
# Penalised, every push with fewer than all fingers would cost centimetres; the simulator has the table.
table_penalty: 0.0
# 2 steps holding the push's last targets: its wrist ends 6.3 mm behind them and, catching up in the
# next step, moves the box 8.0 mm further (mean particle motion; then 0.02 mm, then at rest), so without
# them the loop observes a box short of where it comes to rest (`python bench/plan.py lag --preset
# configs/plan/push_tiny.yaml --primitive Push --params dx=0.05 dy=0.03 n_fingers=4`, docs/results.md)
action: {horizon: 1, steps: 6, return_steps: 0, settle_steps: 2}
planner: {method: cem, samples: 16, iterations: 2, elite_fraction: 0.25}
replans: 2
execute: 1
out: runs/plan/push_tiny
