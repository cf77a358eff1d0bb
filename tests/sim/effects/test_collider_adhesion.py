"""Adhesion to colliders (sim/effects/collider_adhesion.py): off equals the model without it, and a
block hangs from a rising plate exactly when the bond outweighs it.

A 4 x 4 x 3 cm elastic block rests on the floor with a plate touching its top face; the plate rises
at 0.1 m/s for 0.1 s (1 cm). The bond holds the top layer of particles, whose face is the block's
top area A, so the block comes up with the plate when traction A > its weight rho g h A, i.e.
traction > T* = rho g h (294 Pa here). Four scenes of one solver: the effect inactive, active at its
off value (traction 0), at 0.3 T* and at 3 T*.
"""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.sim.effects.collider_adhesion import ColliderAdhesion

DX, RHO, G, DT = 0.01, 1000.0, 9.81, 2e-4
FLOOR = 0.02             # lo + padding dx
H = 0.03                 # block height [m]
T_STAR = RHO * G * H     # traction that carries the block's weight through its top face [Pa]
LIFT_SPEED, STEPS = 0.1, 500


def test_negative_traction_is_refused():
    with pytest.raises(ConfigError, match="traction"):
        ColliderAdhesion(traction=-1.0)


def test_the_peer_must_be_a_colliders_effect():
    from crosshand.sim.effects import Gravity

    e = ColliderAdhesion(colliders="gravity")
    e.name = "glue"
    with pytest.raises(ConfigError, match="not a colliders effect"):
        e.bind_effects({"gravity": Gravity(), "glue": e})
    e = ColliderAdhesion(colliders="hand")
    e.name = "glue"
    with pytest.raises(ConfigError, match="no effect 'hand'"):
        e.bind_effects({"glue": e})


@pytest.mark.slow  # one solver compiles: a minute or more on two shared CPU cores
def test_block_hangs_from_a_rising_plate_only_above_its_weight(ti_backend):
    from crosshand.sim.effects import Gravity
    from crosshand.sim.effects.colliders.effect import Colliders
    from crosshand.sim.effects.colliders.shapes import ShapeSpec
    from crosshand.sim.effects.walls import Boundary
    from crosshand.sim.materials._template import NeoHookeanTemplate
    from crosshand.sim.mpm.config import GridConfig, SolverConfig, StabilityConfig
    from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box
    from crosshand.sim.mpm.solver import Solver

    top = FLOOR + H
    plate = ShapeSpec(kind="box", half_extents=(0.03, 0.03, 0.005), position=(0.08, 0.08, top + 0.005), mu=0.5)
    cfg = SolverConfig(grid=GridConfig(res=(16, 16, 16), dx=DX, lo=(0.0, 0.0, 0.0), padding=2), dt=DT,
                       materials={"jelly": NeoHookeanTemplate(density=RHO, E=5e4, nu=0.3)},
                       effects={"gravity": Gravity(), "floor": Boundary(faces=["z-"], mode="slip"),
                                "plate": Colliders(shapes=[plate]),
                                "glue": ColliderAdhesion(colliders="plate")},
                       stability=StabilityConfig(check_every=100))
    x, vol = sample_box((0.08, 0.08, FLOOR + H / 2), (0.04, 0.04, H), DX / 2)
    st = assemble_state([[ParticleSet(x, vol, "jelly")]] * 4, cfg.materials)
    s = Solver(cfg, batch=4, n_particles=st.n_particles)
    s.set_active("glue", [False, True, True, True])
    s.set_param("glue.traction", [0.0, 0.0, 0.3 * T_STAR, 3.0 * T_STAR])
    s.set_state(st)
    s.effects["plate"].set_velocity((0.0, 0.0, LIFT_SPEED))
    s.step(STEPS)
    out = s.get_state()
    act = st.active[0]
    z0 = st.x[0, act, 2].mean()
    rise = out.x[:, act, 2].mean(axis=1) - z0
    travel = LIFT_SPEED * STEPS * DT   # 1 cm
    # off: the same arithmetic as the inactive effect but for the no-op branch; the scenes share
    # nothing, so x agrees to the float32 rounding of 500 position updates of ~0.1 m (500 x ~1e-8 m)
    np.testing.assert_allclose(out.x[1, act], out.x[0, act], atol=1e-5)
    # below its weight the bond tears at once: the block stays on the floor like the one without
    # the effect (both settle by 1.5 mm into the floor layer, Boundary.EFFECTIVE_OFFSET; measured
    # 0.02 mm apart)
    assert abs(rise[0]) < 0.3 * travel and abs(rise[2] - rise[0]) < 0.1 * travel, rise
    # above it the block comes up with the plate (measured 10.4 mm above the unbonded block for the
    # plate's 10 mm: its elastic stretch under its own weight, rho g h / E ~ 0.6%, is below that)
    assert rise[3] - rise[0] > 0.8 * travel, rise
