# The benchmark's base model at test size: a 1 cm grid, particles every 5 mm, soft plasticine on
# a frictionless (slip) table, gravity straight down, no damping or adhesion. The hidden-effect
# benchmark draws its worlds around these values; `crosshand diagnose compare --model` takes it.
solver:
  grid: {res: [16, 16, 12], dx: 0.01, lo: [-0.075, -0.075, -0.03], padding: 3}
  dt: 5.0e-4
  materials:
    plasticine: {type: von_mises, density: 1500.0, E: 5.0e4, nu: 0.3, yield_stress: 2.0e3}
  effects:
    gravity: {type: gravity}
    floor: {type: boundary, mode: slip}
  stability: {check_every: 200}
particle_spacing: 0.005
surface_offset: 0.0045   # the benchmark rig renders particles as balls of 4.5 mm (a closed surface)
hand_friction: 0.5
capacity: 480           # particles per scene: the tilt 10x dataset fills 405 (400 stopped the benchmark)
scenes: 48
settle_time: 0.3        # [s] the filled first frame settles onto the table before the replay (the benchmark's worlds too)
