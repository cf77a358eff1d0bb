# Deploy on the robot: a 7-DoF xArm carrying an Ability Hand, four RealSense D435 (the paper's rig).
# Run it first with safety.dry_run=true (prints every command, moves nothing), then for real.
# Planning needs a world model: planner.checkpoint=<your crosshand train checkpoint>.
backend: hardware
rig: configs/real/lab_4x_d435.yaml        # replace with your calibrated rig file
hand: ability
task: plasticine
steps: 5
perception:
  count: 300
  sample: surface                          # the paper's object particles: FPS of the Poisson surface
target: {kind: file, path: targets/letter_x.npy}   # a point cloud [N, 3] in m, world frame
planner:
  dynamics: checkpoint
  checkpoint: runs/train/plasticine/best.pt
  cost: emd
  execute: 1
  action_space: {horizon: 2, steps: 10, return_steps: 5}
  search: {samples: 300, iterations: 10}
hardware:
  hand_driver: ability
  arm:
    ip: 192.168.1.208
    base_pose: [-0.45, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]      # the arm base in the world (calibrate)
    mount_pose: [0.0, 0.0, 0.02, 1.0, 0.0, 0.0, 0.0]     # flange -> the hand description's wrist frame
    speed: 50.0
  ability: {port: /dev/ttyUSB0, baudrate: 460800}
  control_dt: 0.05
safety:
  joint_margin: 0.03
  max_joint_velocity: 2.0
  max_joint_step: 0.1
  max_wrist_speed: 0.05
  max_wrist_step: 0.003
  max_wrist_rotation_step: 0.05
  workspace_lo: [-0.15, -0.15, 0.03]     # the wrist never goes below 3 cm over the table
  workspace_hi: [0.15, 0.15, 0.30]
  command_timeout: 0.5
  perception_timeout: 1.0
