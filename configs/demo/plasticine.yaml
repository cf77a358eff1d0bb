# The demo's world: the coarse plasticine scene of configs/envs/plasticine_tiny.yaml (1 cm grid,
# 0.2 ms substep, von Mises plasticine at the env's defaults, gravity straight down) on a
# frictionless table. The robots' simulator, the measured domain and the planner all use it; the
# measured domain adds its hidden effect on top (configs/demo/default.yaml, measured.hidden), so
# the diagnosis model (configs/demo/diagnose_model.yaml) is this scene and lacks only that. The
# planner's robot acts in the measured world: it gets that world's table grip (plan.table_friction).
type: plasticine
hand: ability
dt: 0.02
physics_dt: 0.002
n_object_particles: 100   # observed dough particles (FPS): the plan target's count too (50: a 10 mm Chamfer floor)
articulation: {convex: hull}
dough: {shape: cube, size: [0.04, 0.04], height_ratio: [0.75, 0.75], jitter: 0.0}
mpm: {dx: 0.01, dt: 2.0e-4, workspace: [0.12, 0.12, 0.08], capacity: 1500}
floor_friction: 0.0
