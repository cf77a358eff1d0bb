# PSYONIC Ability Hand (right), 6 actuated DoF; each finger's distal joint (q2) is a mimic of q1.
uid: ability
urdf: ability/ability_hand_right.urdf
source: "dex-urdf ability_hand (dexsuite/dex-urdf @ 93505db3c0b2)"
dof: 6
joints: [thumb_q1, thumb_q2, index_q1, middle_q1, ring_q1, pinky_q1]
base_link: base_link
inertia: auto
wrist_mount: {pos: [0.0, 0.0, 0.0], quat: [0.70710678, 0.0, 0.70710678, 0.0]}  # base +z (fingers) -> +x, base +x (palm side) -> -z
# PD drives (N m/rad, N m s/rad, N m): force limits are the URDF efforts (thumb rotator 1.2 N m).
pd: {stiffness: 5.0, damping: 0.2, force_limit: 6.0, overrides: {thumb_q1: {force_limit: 1.2}}}
particles: {count: 600, min_per_link: 8, seed: 0, geometry: collision}
fingers:
  thumb: {joints: [thumb_q1, thumb_q2], tip_link: thumb_tip, is_thumb: true}
  index: {joints: [index_q1], tip_link: index_tip}
  middle: {joints: [middle_q1], tip_link: middle_tip}
  ring: {joints: [ring_q1], tip_link: ring_tip}
  pinky: {joints: [pinky_q1], tip_link: pinky_tip}
# Primitive maps: suggested by robots/primitive_fit.py (FK fit: FingersPinch closes index and
# thumb until the tips meet, ThumbPinch brings the thumb tip to the index's second link), then
# checked with `crosshand hands show`. Values in rad; bounds: yaw rad, dz/dx/dy m.
primitives:
  FingersPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      index: {index_q1: 0.9141}
      thumb: {thumb_q1: -1.3462, thumb_q2: 1.0494}
  ThumbPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      thumb: {thumb_q1: 0.0, thumb_q2: 1.6816}
  PalmPress:
    bounds: {yaw: [-0.7854, 0.7854], dz: [-0.03, -0.01]}
  Push:
    bounds: {dx: [0.0, 0.05], dy: [-0.03, 0.03], n_fingers: [1.0, 4.0]}
    start: {thumb_q1: 0.0, thumb_q2: 1.6816}
    groups:
      index: {index_q1: 1.6453}
      middle: {middle_q1: 1.6453}
      ring: {ring_q1: 1.6453}
      pinky: {pinky_q1: 1.6453}
