# Wonik/SimLab Allegro Hand (right), 16 DoF: fingers 0 index, 1 middle, 2 ring, 3 thumb.
uid: allegro
urdf: allegro/allegro_hand_right.urdf
source: "dex-urdf allegro_hand (dexsuite/dex-urdf @ 93505db3c0b2)"
dof: 16
joints: [joint_0.0, joint_1.0, joint_2.0, joint_3.0, joint_4.0, joint_5.0, joint_6.0, joint_7.0,
         joint_8.0, joint_9.0, joint_10.0, joint_11.0, joint_12.0, joint_13.0, joint_14.0, joint_15.0]
base_link: base_link
inertia: auto
wrist_mount: {pos: [0.0, 0.0, 0.0], quat: [0.70710678, 0.0, 0.70710678, 0.0]}  # base +z (fingers) -> +x, base +x (palm side) -> -z
# PD drives (N m/rad, N m s/rad, N m). The URDF's 10 N m effort is a placeholder; ~0.7 N m is the
# motor's stall torque class, 1.0 leaves headroom.
pd: {stiffness: 3.0, damping: 0.1, force_limit: 1.0}
particles: {count: 600, min_per_link: 8, seed: 0, geometry: collision}
fingers:
  thumb: {joints: [joint_12.0, joint_13.0, joint_14.0, joint_15.0], tip_link: link_15.0_tip, is_thumb: true}
  index: {joints: [joint_0.0, joint_1.0, joint_2.0, joint_3.0], tip_link: link_3.0_tip, spread_joints: [joint_0.0]}
  middle: {joints: [joint_4.0, joint_5.0, joint_6.0, joint_7.0], tip_link: link_7.0_tip, spread_joints: [joint_4.0]}
  ring: {joints: [joint_8.0, joint_9.0, joint_10.0, joint_11.0], tip_link: link_11.0_tip, spread_joints: [joint_8.0]}
# Primitive maps: suggested by robots/primitive_fit.py (FK fit: FingersPinch closes index and
# thumb until the tips meet, ThumbPinch brings the thumb tip to the index's second link), then
# checked with `crosshand hands show`. Values in rad; bounds: yaw rad, dz/dx/dy m.
primitives:
  FingersPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      index: {joint_1.0: 0.6106, joint_2.0: 1.132, joint_3.0: 1.6107}
      thumb: {joint_12.0: 1.2425, joint_13.0: 0.0146, joint_14.0: 0.7969, joint_15.0: 1.0036}
  ThumbPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      thumb: {joint_12.0: 0.6865, joint_13.0: -0.0415, joint_14.0: 1.4226, joint_15.0: 0.9217}
  PalmPress:
    bounds: {yaw: [-0.7854, 0.7854], dz: [-0.03, -0.01]}
  Push:
    bounds: {dx: [0.0, 0.05], dy: [-0.03, 0.03], n_fingers: [1.0, 3.0]}
    start: {joint_12.0: 0.6865, joint_13.0: -0.0415, joint_14.0: 1.4226, joint_15.0: 0.9217}
    groups:
      index: {joint_1.0: 1.449, joint_2.0: 1.5381, joint_3.0: 1.4562}
      middle: {joint_5.0: 1.449, joint_6.0: 1.5381, joint_7.0: 1.4562}
      ring: {joint_9.0: 1.449, joint_10.0: 1.5381, joint_11.0: 1.4562}
