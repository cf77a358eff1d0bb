# The comparison model of the acceptance table (docs/results.md): our network configured as DPI-Net
# (Li et al., ICLR 2019, the model the paper uses) is set up in its public code for deformables:
#   relations   every particle within ~2.7 particle spacings, object-object and hand-object alike,
#               no in-degree cap (max_neighbors above any degree these scenes reach)
#   propagation 2 steps per stage (pstep = 2): leaf, root (cluster) and leaf again
#   hierarchy   8 roots (clusters) for the dough
#   effect size 200 hidden units (nf_effect = 200), no normalisation layers, Adam at lr 1e-4
#   history     3 previous displacements (n_his = 3, as for its deformable RiceGrip)
# Data, budget (steps, batch) and evaluation are the same as for configs/learn/plasticine.yaml.
data:
  sources:
    - {path: "runs/data/sim/*/plasticine", domain: sim, weight: 1.0}
  val_fraction: 0.2
  rotate_z: true
  history: 3
model:
  radius_object: 0.027
  radius_hand: 0.027
  max_neighbors: 64
  n_clusters: 8
  hidden: 200
  pre_steps: 2
  cluster_steps: 2
  post_steps: 2
  history: 3
optim:
  lr: 0.0001
  batch_size: 32
  epochs: 100
  lr_decay: 1.0
eval:
  horizons: [5, 10]
run_dir: runs/plasticine_dpi_net
early_stopping_patience: 15
