# The measured domain until real captures exist: the human hand, material and effect parameters
# drawn per episode from a prior unlike the simulated defaults (von Mises E 2e5 Pa, yield stress
# 5e3 Pa, floor friction 0.5, no damping, gravity straight down), seen by four calibrated depth
# cameras (D435-like) around the table. Hidden parameters go to <out>_labels/, never into the data.
#   crosshand generate --config configs/data/real_standin.yaml
# Writes runs/data/real/human/plasticine/ (where configs/learn/cotrain.yaml and
# configs/sweeps/cotrain_ratio.yaml read the measured domain); labels, the full config and the
# secret of the hidden draws go to runs/data/real_labels/, outside the data root.
out: runs/data/real
hands: [human]
tasks: [plasticine]
episodes: 30
seed: 1000
batch: 2
episode:
  n_primitives: 1
  steps_per_primitive: 30
envs:
  plasticine:
    preset: configs/envs/plasticine.yaml
    effects:
      damping: {type: damping, rate: 0.0}
domain:
  profile: real
  labels: runs/data/real_labels
  hide: [domain.prior]
  prior:
    plasticine.E: {dist: loguniform, low: 2.5e5, high: 5.0e5}   # <= 5e5: the elastic CFL of mpm.dt 1e-4 at dx 5 mm
    plasticine.yield_stress: {dist: loguniform, low: 6.0e3, high: 1.5e4}
    floor.friction: {dist: uniform, low: 0.6, high: 1.2}
    damping.rate: {dist: uniform, low: 0.5, high: 4.0}
    gravity.direction: {dist: tilt, max_deg: 2.0}
    observe.noise.bias: {dist: normal, mean: 0.0, std: 5.0e-4}
    observe.camera_offset.translation: {dist: uniform, low: 0.0, high: 2.0e-3}
    observe.camera_offset.rotation: {dist: uniform, low: 0.0, high: 3.0e-3}
    observe.time_offset: {dist: uniform, low: 0.0, high: 0.02}   # camera latency vs the joint encoders [s]
  observe:
    # 1000 points per frame: the object moves ~3.9 noise floors per episode (Chamfer of two
    # observations of one frame: 3.3 mm; 300 points: 5.6 mm, SNR 2.2; 50 points: 11 mm, SNR 1.1;
    # beyond 1000 the 2 mm voxel and the depth noise set the floor), printed by `generate`.
    # Train with data.resample_points >= 1000, or the 300-point floor applies again.
    count: 1000
    surface_radius: 0.0015
    hand_occlusion: mesh
    voxel: 0.002
    noise: {sigma_a: 2.0e-4, sigma_b: 4.7e-3, outlier_fraction: 0.002, outlier_range: 0.02, dropout: 0.02}
    cameras:
      - name: front_left
        intrinsics: {width: 640, height: 480, fx: 337.0, fy: 337.0}
        pose: {eye: [0.389, 0.389, 0.374], target: [0.0, 0.0, 0.02]}
      - name: back_left
        intrinsics: {width: 640, height: 480, fx: 337.0, fy: 337.0}
        pose: {eye: [-0.389, 0.389, 0.374], target: [0.0, 0.0, 0.02]}
      - name: back_right
        intrinsics: {width: 640, height: 480, fx: 337.0, fy: 337.0}
        pose: {eye: [-0.389, -0.389, 0.374], target: [0.0, 0.0, 0.02]}
      - name: front_right
        intrinsics: {width: 640, height: 480, fx: 337.0, fy: 337.0}
        pose: {eye: [0.389, -0.389, 0.374], target: [0.0, 0.0, 0.02]}
backend: ray
