# LEAP Hand (right), 16 DoF: joints 0-3 index, 4-7 middle, 8-11 ring, 12-15 thumb.
uid: leap
urdf: leap/leap_hand_right.urdf
source: "dex-urdf leap_hand (dexsuite/dex-urdf @ 93505db3c0b2)"
dof: 16
joints: ["0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "10", "11", "12", "13", "14", "15"]
base_link: palm_lower
inertia: auto
wrist_mount: {pos: [0.0, 0.0, 0.0], quat: [1.0, 0.0, 0.0, 0.0]}  # palm_lower already has fingers along +x, palm side -z
# PD drives (N m/rad, N m s/rad, N m): force limit is the URDF effort (Dynamixel XC330, 0.95 N m).
pd: {stiffness: 3.0, damping: 0.1, force_limit: 0.95}
particles: {count: 600, min_per_link: 8, seed: 0, geometry: collision}
fingers:
  thumb: {joints: ["12", "13", "14", "15"], tip_link: thumb_tip_head, is_thumb: true}
  index: {joints: ["1", "0", "2", "3"], tip_link: index_tip_head, spread_joints: ["0"]}
  middle: {joints: ["5", "4", "6", "7"], tip_link: middle_tip_head, spread_joints: ["4"]}
  ring: {joints: ["9", "8", "10", "11"], tip_link: ring_tip_head, spread_joints: ["8"]}
# Primitive maps: suggested by robots/primitive_fit.py (FK fit: FingersPinch closes index and
# thumb until the tips meet, ThumbPinch brings the thumb tip to the index's second link), then
# checked with `crosshand hands show`. Values in rad; bounds: yaw rad, dz/dx/dy m.
primitives:
  FingersPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      index: {1: 0.7196, 2: 0.9756, 3: 1.1808}
      thumb: {12: 0.4758, 13: 0.8137, 14: 0.8709, 15: 0.9756}
  ThumbPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      thumb: {12: -0.349, 13: -0.0985, 14: 1.5793, 15: 0.2429}
  PalmPress:
    bounds: {yaw: [-0.7854, 0.7854], dz: [-0.03, -0.01]}
  Push:
    bounds: {dx: [0.0, 0.05], dy: [-0.03, 0.03], n_fingers: [1.0, 3.0]}
    start: {12: -0.349, 13: -0.0985, 14: 1.5793, 15: 0.2429}
    groups:
      index: {1: 2.007, 2: 1.6965, 3: 1.8378}
      middle: {5: 2.007, 6: 1.6965, 7: 1.8378}
      ring: {9: 2.007, 10: 1.6965, 11: 1.8378}
