"""Boundaries report their reaction like colliders do, their effective position is where the class
documents it, and damping at rest carries the stated part of the weight.

One batched run of a weakly compressible fluid filled wall to wall (slip walls on every face) that
settles under gravity: scene 0 without damping, scene 1 with damping 20/s. At rest
* the floor's reaction is the fluid's weight (scene 0) and the side walls' the hydrostatic thrust
  rho g h^2 L / 2 on each face, equal and opposite;
* the fluid fills the box to EFFECTIVE_OFFSET cells beyond every face (width and floor from the
  particles' spread: a uniform slab of width W has variance W^2 / 12);
* with damping (a world-frame drag applied after gravity, before the walls) the floor carries less
  than the weight, by DAMPING_DEFICIT rate dt (Damping's documentation); the same drag ordered
  after the walls (`after: [walls]`, scene 2) takes less of it (DAMPING_DEFICIT_AFTER_WALLS).
"""
import numpy as np
import pytest

from crosshand.sim.effects.forces import Damping
from crosshand.sim.effects.walls import Boundary

DX, RHO, G, DT = 0.01, 1000.0, 9.81, 2e-4
LO, HI = 0.03, 0.12  # faces: padding 3 cells of a 16-node grid


@pytest.fixture(scope="module")
def settled(ti_backend):
    from crosshand.sim.effects import Gravity
    from crosshand.sim.materials import WeaklyCompressibleFluid
    from crosshand.sim.mpm.config import GridConfig, SolverConfig, StabilityConfig
    from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box
    from crosshand.sim.mpm.solver import Solver

    cfg = SolverConfig(grid=GridConfig(res=(16, 16, 16), dx=DX, padding=3), dt=DT,
                       materials={"water": WeaklyCompressibleFluid(density=RHO, bulk_modulus=2e4)},
                       effects={"gravity": Gravity(), "damping": Damping(), "walls": Boundary(mode="slip"),
                                "late_damping": Damping(after=["walls"])},
                       stability=StabilityConfig(check_every=50))
    x, vol = sample_box(((LO + HI) / 2, (LO + HI) / 2, LO + 0.02), (HI - LO, HI - LO, 0.04), DX / 2)
    st = assemble_state([[ParticleSet(x, vol, "water")]] * 3, cfg.materials)
    s = Solver(cfg, batch=3, n_particles=st.n_particles)
    assert [e.name for e in s._engine.grid_effects] == ["gravity", "damping", "walls", "late_damping"]
    s.set_param("damping.rate", [0.0, 20.0, 0.0])
    s.set_active("late_damping", [False, False, True])
    s.set_param("late_damping.rate", 20.0)
    s.set_state(st)
    s.step(2000)                       # settle
    s.effects["walls"].reset_reaction()
    s.step(500)                        # the window the reaction is read over
    return s, st.active


def test_floor_and_side_walls_report_the_hydrostatic_reaction(settled):
    s, active = settled
    walls = s.effects["walls"]
    W = s.particle_mass()[0].sum() * G
    faces = walls.face_reaction()
    total = walls.reaction()
    np.testing.assert_allclose(total, sum(faces.values()), rtol=1e-6, atol=1e-9 * W)
    # the force the fluid exerts on the floor: its weight, downwards (scene 0 still rings at 0.1%)
    assert faces["z-"][0, 2] == pytest.approx(-W, rel=3e-3)
    assert np.abs(faces["z-"][0, :2]).max() < 1e-3 * W and np.abs(faces["z+"][0]).max() < 1e-3 * W
    # side walls: opposite thrusts, rho g h^2 L / 2 with the fluid's effective depth and width
    p = s.get_state().x[0][active[0]]
    h = np.sqrt(12.0) * p[:, 2].std()
    L = np.sqrt(12.0) * p[:, 1].std()
    thrust = RHO * G * h * h * L / 2.0
    assert faces["x-"][0, 0] == pytest.approx(-faces["x+"][0, 0], rel=1e-2)
    assert faces["x-"][0, 0] == pytest.approx(-thrust, rel=0.08)
    assert faces["y-"][0, 1] == pytest.approx(-thrust, rel=0.08)


def test_the_effective_wall_lies_where_the_class_says(settled):
    s, active = settled
    p = s.get_state().x[0][active[0]]
    for d in (0, 1):  # the slab's width from its variance, minus the face-to-face width, per side
        beyond = (np.sqrt(12.0 * p[:, d].var()) - (HI - LO)) / 2.0 / DX
        assert beyond == pytest.approx(Boundary.EFFECTIVE_OFFSET, abs=0.12), (d, beyond)
    floor = p[:, 2].mean() - np.sqrt(3.0) * p[:, 2].std()
    assert (LO - floor) / DX == pytest.approx(Boundary.EFFECTIVE_OFFSET, abs=0.12)


def test_damping_at_rest_carries_the_documented_part_of_the_weight(settled):
    s, _ = settled
    W = s.particle_mass()[1].sum() * G
    floor = -s.effects["walls"].face_reaction()["z-"][1, 2]
    rate = 20.0
    deficit = (1.0 - floor / W) / (rate * DT)
    assert deficit == pytest.approx(Damping.DAMPING_DEFICIT, abs=1.5), deficit
    # ordered after the walls, the drag no longer shrinks what the floor removes, but still acts on
    # the nodes above it, where the resting fluid's node velocities are not exactly zero
    late = -s.effects["walls"].face_reaction()["z-"][2, 2]
    late_deficit = (1.0 - late / (s.particle_mass()[2].sum() * G)) / (rate * DT)
    assert late_deficit == pytest.approx(Damping.DAMPING_DEFICIT_AFTER_WALLS, abs=1.0), late_deficit
    assert late_deficit < deficit
