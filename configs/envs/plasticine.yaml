# Plasticine reshaping at paper scale: a hand over a 3-6 cm piece of von Mises plasticine.
type: plasticine
hand: ability
batch: 1
dt: 0.05                 # control step = frame interval [s]
physics_dt: 0.0025       # SAPIEN step = coupling interval [s] (25 MPM substeps)
n_object_particles: 300
wrist_start: [0.0, 0.0, 0.01, 1.0, 0.0, 0.0, 0.0]   # hand centred over the dough, its lowest part over the dough 1 cm above its top; palm down
articulation: {convex: coacd}
dough:
  shape: random          # cube | cylinder | blob | random
  size: [0.03, 0.06]
  height_ratio: [0.6, 1.0]
  center: [0.0, 0.0]
mpm:
  dx: 0.005
  dt: 1.0e-4
  workspace: [0.16, 0.16, 0.10]
material: {type: von_mises, density: 1500.0, E: 2.0e5, nu: 0.3, yield_stress: 5.0e3}
floor_friction: 0.5
coupling: {friction: 0.5}
