# Deploy in simulation on this CPU in a minute or two: the tiny plasticine env (1 cm MPM grid,
# Ability hand) is the world, a 4-camera quarter-VGA ring sees it, and the simulator itself is the
# planner's model (the oracle; a world-model checkpoint replaces it with planner.dynamics=checkpoint).
# Target: the first perceived dough pressed to 60 % of its height at constant volume (what PalmPress does).
backend: sim
rig: configs/real/sim_ring4.yaml
hand: ability
task: plasticine
steps: 2
perception:
  count: 200
  sample: volume              # like the simulator's particles (a volume FPS of the MPM body)
  volume_inset: 0.0036        # the virtual cameras see balls of sim.render.surface_radius around the particles
  grid_spacing: 0.0025
target: {kind: flatten, height_ratio: 0.6}
planner:
  dynamics: simulator
  cost: chamfer
  execute: 1
  # press, lift, then 4 steps holding the lifted pose: the simulated drives end the 2-step lift of a
  # 45-degree yaw press 45 mm behind it (0.7 mm after 4 held steps; an unturned 3 cm press: 8.0 -> 0.1 mm),
  # and the cameras would see the hand still travelling over the dough (configs/plan/tiny.yaml: the same
  # env, hand and primitive; `python bench/plan.py lag --preset configs/plan/tiny.yaml --hand ability`)
  action_space: {primitives: [PalmPress], horizon: 1, steps: 4, return_steps: 2, settle_steps: 4}
  search: {samples: 6, iterations: 2, elite_fraction: 0.34}
sim:
  env: configs/envs/plasticine_tiny.yaml
  overrides: [n_object_particles=200]
  # tiny env: 5 mm particle spacing; balls of radius s / sqrt(2) close the gaps of a lattice face
  render: {surface_radius: 0.0036}
safety:
  # the tiny env's 0.02 s control step makes primitives fast: limits sized to let a 4-step press through
  joint_margin: 0.0           # the primitives use the joint limits themselves (fingers open at 0)
  max_joint_velocity: 20.0
  max_joint_step: 0.5
  max_wrist_speed: 0.6
  max_wrist_step: 0.012
  workspace_lo: [-0.2, -0.2, 0.0]
  workspace_hi: [0.2, 0.2, 0.3]
  # watched while a primitive executes (wall clock): a simulated step plus 4 rendered cameras take
  # ~1-5 s on a loaded 2-core CPU
  command_timeout: 60.0
  perception_timeout: 60.0
