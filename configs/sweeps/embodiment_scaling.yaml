# The paper's Fig. 2: for each target hand, train on every subset of the other hands, plus
# target-only and all hands; evaluate on the target's held-out episodes. 6 hands: 33 trials per
# target and task (198 per task). Data: runs/data/sim/<hand>/<task>/ (the crosshand.core.io layout).
kind: embodiment_scaling
base_config: configs/learn/push.yaml
base_overrides: [optim.epochs=50, early_stopping_patience=10]
out_dir: runs/sweeps/embodiment_scaling
tasks: [push]
hands: [ability, allegro, xhand, leap, shadow, shadow_no_forearm]
data_path: runs/data/sim/{hand}/{task}
metric: one_step_mse
resources: {cpus: 2, gpus: 0.25}
