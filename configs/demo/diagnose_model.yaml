# The simulator the demo's robot data came from (configs/demo/plasticine.yaml: 1 cm grid,
# 0.2 ms substep, von Mises plasticine at the env's defaults, a frictionless table, gravity
# straight down), written as a diagnosis model. `crosshand diagnose` compares it with the
# measured episodes; it lacks whatever the measured domain hides.
solver:
  grid: {res: [16, 16, 12], dx: 0.01, lo: [-0.075, -0.075, -0.03], padding: 3}
  dt: 2.0e-4
  materials:
    plasticine: {type: von_mises, density: 1500.0, E: 2.0e5, nu: 0.3, yield_stress: 5.0e3}
  effects:
    gravity: {type: gravity}
    floor: {type: boundary, mode: friction, friction: 0.0}
  stability: {check_every: 200}
particle_spacing: 0.005   # the env's dough lattice: dx / 2
surface_offset: 0.003     # the demo's cameras see particles as balls of 3 mm (measured.surface_radius)
hand_friction: 0.5
capacity: 800             # particles per scene: a fitted correction filled a 400-point cloud with 623
scenes: 16
