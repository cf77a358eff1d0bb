# Robot Era XHand (right), 12 DoF.
uid: xhand
urdf: xhand/xhand_right.urdf
source: "dexmachina xhand (MandiZhao/dexmachina @ 8fb84deab7cd)"
dof: 12
joints: [right_hand_thumb_bend_joint, right_hand_thumb_rota_joint1, right_hand_thumb_rota_joint2,
         right_hand_index_bend_joint, right_hand_index_joint1, right_hand_index_joint2,
         right_hand_mid_joint1, right_hand_mid_joint2, right_hand_ring_joint1, right_hand_ring_joint2,
         right_hand_pinky_joint1, right_hand_pinky_joint2]
base_link: right_hand_link
inertia: auto
wrist_mount: {pos: [0.0, 0.0, 0.0], quat: [0.5, -0.5, -0.5, 0.5]}  # base -z (fingers) -> +x, base +y (palm side) -> -z
# PD drives (N m/rad, N m s/rad, N m): force limits are the URDF efforts (1.1 proximal, 0.4 distal).
pd:
  stiffness: 3.0
  damping: 0.1
  force_limit: 1.1
  overrides:
    right_hand_thumb_rota_joint2: {force_limit: 0.4}
    right_hand_index_bend_joint: {force_limit: 0.4}
    right_hand_index_joint2: {force_limit: 0.4}
    right_hand_mid_joint2: {force_limit: 0.4}
    right_hand_ring_joint2: {force_limit: 0.4}
    right_hand_pinky_joint2: {force_limit: 0.4}
particles: {count: 600, min_per_link: 8, seed: 0, geometry: collision}
fingers:
  thumb: {joints: [right_hand_thumb_bend_joint, right_hand_thumb_rota_joint1, right_hand_thumb_rota_joint2],
          tip_link: right_hand_thumb_rota_tip, is_thumb: true}
  index: {joints: [right_hand_index_bend_joint, right_hand_index_joint1, right_hand_index_joint2],
          tip_link: right_hand_index_rota_tip, spread_joints: [right_hand_index_bend_joint]}
  middle: {joints: [right_hand_mid_joint1, right_hand_mid_joint2], tip_link: right_hand_mid_tip}
  ring: {joints: [right_hand_ring_joint1, right_hand_ring_joint2], tip_link: right_hand_ring_tip}
  pinky: {joints: [right_hand_pinky_joint1, right_hand_pinky_joint2], tip_link: right_hand_pinky_tip}
# Primitive maps: suggested by robots/primitive_fit.py (FK fit: FingersPinch closes index and
# thumb until the tips meet, ThumbPinch brings the thumb tip to the index's second link), then
# checked with `crosshand hands show`. Values in rad; bounds: yaw rad, dz/dx/dy m.
primitives:
  FingersPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      index: {right_hand_index_joint1: 0.7799, right_hand_index_joint2: 1.6219}
      thumb: {right_hand_thumb_bend_joint: 0.9842, right_hand_thumb_rota_joint1: 0.828, right_hand_thumb_rota_joint2: 0.921}
  ThumbPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    groups:
      thumb: {right_hand_thumb_bend_joint: 0.0, right_hand_thumb_rota_joint1: 1.2011, right_hand_thumb_rota_joint2: 1.4874}
  PalmPress:
    bounds: {yaw: [-0.7854, 0.7854], dz: [-0.03, -0.01]}
  Push:
    bounds: {dx: [0.0, 0.05], dy: [-0.03, 0.03], n_fingers: [1.0, 4.0]}
    start: {right_hand_thumb_bend_joint: 0.0, right_hand_thumb_rota_joint1: 1.2011, right_hand_thumb_rota_joint2: 1.4874}
    groups:
      index: {right_hand_index_joint1: 1.728, right_hand_index_joint2: 1.728}
      middle: {right_hand_mid_joint1: 1.728, right_hand_mid_joint2: 1.746}
      ring: {right_hand_ring_joint1: 1.728, right_hand_ring_joint2: 1.728}
      pinky: {right_hand_pinky_joint1: 1.728, right_hand_pinky_joint2: 1.728}
