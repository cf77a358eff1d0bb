# Shadow Dexterous Hand (right) with forearm, 24 DoF (2 wrist + 22 hand; J1/J2 uncoupled here).
uid: shadow
urdf: shadow/shadow_hand_right.urdf
source: "dex-urdf shadow_hand (dexsuite/dex-urdf @ 93505db3c0b2)"
dof: 24
joints: [WRJ2, WRJ1, FFJ4, FFJ3, FFJ2, FFJ1, MFJ4, MFJ3, MFJ2, MFJ1, RFJ4, RFJ3, RFJ2, RFJ1,
         LFJ5, LFJ4, LFJ3, LFJ2, LFJ1, THJ5, THJ4, THJ3, THJ2, THJ1]
base_link: forearm
inertia: auto
wrist_mount: {pos: [0.0, 0.0, 0.0], quat: [0.5, 0.5, 0.5, 0.5]}  # forearm +z (fingers) -> +x, forearm -y (palm side) -> -z
# PD drives (N m/rad, N m s/rad, N m): force limits are the URDF efforts.
pd:
  stiffness: 5.0
  damping: 0.2
  force_limit: 2.0
  overrides:
    WRJ2: {stiffness: 30.0, damping: 1.0, force_limit: 10.0}
    WRJ1: {stiffness: 30.0, damping: 1.0, force_limit: 30.0}
    THJ5: {force_limit: 5.0}
    THJ4: {force_limit: 3.0}
    THJ1: {force_limit: 1.0}
particles: {count: 600, min_per_link: 8, seed: 0, geometry: collision}
fingers:
  thumb: {joints: [THJ5, THJ4, THJ3, THJ2, THJ1], tip_link: thtip, is_thumb: true}
  index: {joints: [FFJ4, FFJ3, FFJ2, FFJ1], tip_link: fftip, spread_joints: [FFJ4]}
  middle: {joints: [MFJ4, MFJ3, MFJ2, MFJ1], tip_link: mftip, spread_joints: [MFJ4]}
  ring: {joints: [RFJ4, RFJ3, RFJ2, RFJ1], tip_link: rftip, spread_joints: [RFJ4]}
  little: {joints: [LFJ5, LFJ4, LFJ3, LFJ2, LFJ1], tip_link: lftip, spread_joints: [LFJ4]}
# Primitive maps: suggested by robots/primitive_fit.py (FK fit: FingersPinch closes index and
# thumb until the tips meet, ThumbPinch brings the thumb tip to the index's second link), then
# checked with `crosshand hands show`. Values in rad; bounds: yaw rad, dz/dx/dy m.
primitives:
  FingersPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    start_pitch: 0.2   # level, the forearm holds the palm 2.6 cm over a 2.8 cm dough
    groups:
      index: {FFJ3: 0.9292, FFJ2: 1.0266, FFJ1: 1.1094}
      thumb: {THJ5: -0.1311, THJ4: 0.826, THJ3: 0.0956, THJ2: 0.6951, THJ1: 0.9105}
  ThumbPinch:
    bounds: {yaw: [-0.7854, 0.7854], close: [0.0, 1.0], dz: [-0.03, -0.01]}
    start_pitch: 0.2   # level, the forearm holds the palm 2.6 cm over a 2.8 cm dough
    groups:
      thumb: {THJ5: 0.1297, THJ4: 0.0, THJ3: -0.2094, THJ2: 0.6981, THJ1: 1.4055}
  PalmPress:
    bounds: {yaw: [-0.7854, 0.7854], dz: [-0.03, -0.01]}
    start_pitch: 0.2   # level, the forearm holds the palm 2.6 cm over a 2.8 cm dough
  Push:
    bounds: {dx: [0.0, 0.05], dy: [-0.03, 0.03], n_fingers: [1.0, 4.0]}
    start: {THJ5: 0.1297, THJ4: 0.0, THJ3: -0.2094, THJ2: 0.6981, THJ1: 1.4055}
    start_pitch: 0.2   # fingers tilted down: the 15 cm forearm held them 5.8-7.2 cm up, over a 6 cm box
    groups:
      index: {FFJ3: 1.4137, FFJ2: 1.4137, FFJ1: 1.4137}
      middle: {MFJ3: 1.4137, MFJ2: 1.4137, MFJ1: 1.4137}
      ring: {RFJ3: 1.4137, RFJ2: 1.4137, RFJ1: 1.4137}
      little: {LFJ5: 0.7069, LFJ3: 1.4137, LFJ2: 1.4137, LFJ1: 1.4137}
