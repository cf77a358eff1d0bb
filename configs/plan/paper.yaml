# The paper's deployment setting: a world-model checkpoint as dynamics on a paper-scale dough,
# 300 samples x 10 CEM iterations x horizon 3 (meant for a GPU; set dynamics to your checkpoint).
env: configs/envs/plasticine.yaml
env_overrides: ["articulation.convex=hull"]
hand: xhand
target: {kind: letter, letter: X, size: 0.05, height: 0.025, depth: 0.008, n_points: 300}
dynamics: runs/cotrain/checkpoints/best.pt   # what `crosshand train --config configs/learn/cotrain.yaml` writes
device: cuda
cost: emd
# 4 steps holding each primitive's start pose after its 3-step return: the wrist drives end such a return
# centimetres behind it (measured on the tiny scene, docs/results.md, Table I, session 13)
action: {horizon: 3, steps: 10, return_steps: 3, settle_steps: 4}
planner: {method: cem, samples: 300, iterations: 10, elite_fraction: 0.1}
replans: 5
execute: 1
out: runs/plan/paper
