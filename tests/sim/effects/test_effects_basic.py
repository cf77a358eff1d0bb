"""Effects on a batched run (one compiled engine, B = 3): at its off values an effect does what the
inactive effect does; closed forms for damping (v0 exp(-rate t)) and adhesion (holds a block
against reversed gravity iff the traction exceeds rho g h)."""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.sim.mpm.testing import LAB_N, block_state, lab_config

BLOCK = {"center": (0.115, 0.115, 0.045), "size": (0.06, 0.06, 0.03), "material": "plasticine"}


@pytest.fixture(scope="module")
def batched(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    return Solver(lab_config(), batch=3, n_particles=LAB_N)


def _reset(solver):
    fresh = lab_config()
    for name, eff in fresh.effects.items():
        solver.set_active(name, eff.active)
        for p in eff.PARAMS:
            solver.set_param(f"{name}.{p}", getattr(solver.effects[name], p))


@pytest.mark.parametrize("effect,on_value", [("damping", {"rate": 20.0}), ("adhesion", {"traction": 2000.0}),
                                              ("gravity", {"g": 9.81})])
def test_off_values_equal_the_inactive_effect(batched, effect, on_value):
    """scene 0: effect inactive; scene 1: active at off_values(); scene 2: active and on."""
    _reset(batched)
    eff = batched.effects[effect]
    off = eff.off_values()
    assert off, f"{effect} should have off values"
    batched.set_active(effect, [False, True, True])
    for p, v in off.items():
        batched.set_param(f"{effect}.{p}", [v, v, on_value[p]])
    moving = dict(BLOCK, velocity=(0.3, 0.0, 0.4))  # sliding and lifting: friction, adhesion, damping all act
    st = block_state([[moving]] * 3, lab_config())
    batched.set_state(st)
    batched.step(150)
    out = batched.get_state()
    act = st.active[0]
    np.testing.assert_allclose(out.x[1, act], out.x[0, act], atol=1e-6)
    assert np.abs(out.x[2, act] - out.x[0, act]).max() > 1e-4, f"{effect} on should change the motion"


def test_floor_friction_off_value_is_a_frictionless_floor(batched):
    """A wall stays a wall at its off value (friction 0): the block slides without losing speed,
    while friction 0.5 slows it by mu g t."""
    _reset(batched)
    batched.set_param("floor.friction", [0.0, 0.5, 0.0])
    batched.set_active("floor", [True, True, False])
    st = block_state([[dict(BLOCK, velocity=(0.3, 0.0, 0.0))]] * 3, lab_config())
    batched.set_state(st)
    batched.step(100)
    out = batched.get_state()
    act = st.active[0]
    vx = out.v[:, act, 0].mean(axis=1)
    assert vx[0] == pytest.approx(0.3, abs=1e-4)                       # frictionless: no loss at all
    assert vx[1] < 0.3 - 0.5 * 9.81 * 0.01                             # friction acts (settling: not yet mu g t)
    assert out.x[2, act, 2].min() < out.x[0, act, 2].min() - 5e-4      # without the floor it falls through


def test_damping_decays_velocity_exponentially(batched):
    _reset(batched)
    for name in ("gravity", "floor", "walls"):
        batched.set_active(name, False)
    batched.set_active("damping", True)
    rates = np.array([0.0, 5.0, 20.0])
    batched.set_param("damping.rate", rates)
    st = block_state([[dict(BLOCK, center=(0.115, 0.115, 0.1), velocity=(0.2, -0.1, 0.1))]] * 3, lab_config())
    batched.set_state(st)
    n = 100
    batched.step(n)
    # the momentum (mass-weighted mean velocity): individual particles carry float32 APIC noise
    # (~1e-4 m/s here), the total momentum is exact; damping scales every node's velocity alike
    m = batched.particle_mass()
    v = (m[..., None] * batched.get_state().v).sum(axis=1) / m.sum(axis=1)[:, None]
    expected = np.array([0.2, -0.1, 0.1])[None] * np.exp(-rates * n * batched.dt)[:, None]
    np.testing.assert_allclose(v, expected, rtol=2e-5, atol=1e-7)


def test_adhesion_holds_against_pull_iff_traction_exceeds_rho_g_h(batched):
    _reset(batched)
    rho, h, g = 1500.0, 0.03, 9.81
    pull = rho * g * h  # 441 Pa: the tensile stress reversed gravity puts on the bond
    batched.set_param("gravity.direction", [0.0, 0.0, 1.0])  # gravity pulls the block off the floor
    batched.set_active("adhesion", True)
    batched.set_param("adhesion.traction", [0.0, pull / 3, 3 * pull])
    st = block_state([[BLOCK]] * 3, lab_config())
    batched.set_state(st)
    batched.step(250)  # 50 ms: free, the block would rise g t^2 / 2 = 12 mm
    rise = (batched.get_state().x[:, :, 2] - st.x[:, :, 2])[:, st.active[0]].mean(axis=1)
    assert rise[0] > 8e-3 and rise[1] > 4e-3, rise    # no bond / too weak: it comes off
    assert abs(rise[2]) < 1e-3, rise                 # strong enough: it stays
    batched.set_param("gravity.direction", [0.0, 0.0, -1.0])


def test_adhesion_reads_the_floors_per_scene_position(batched):
    """An effect reading another's parameters: the lab's adhesion takes lo / hi from the floor
    (`boundary: floor`), so moving the floor's face 2 cm down in scene 1 moves the bond with it:
    pulled off by reversed gravity, the block stays bonded in scene 0 only."""
    _reset(batched)
    batched.set_param("gravity.direction", [0.0, 0.0, 1.0])
    batched.set_active("adhesion", True)
    batched.set_param("adhesion.traction", 3 * 1500.0 * 9.81 * 0.03)
    lo = batched.get_param("floor.lo").astype(np.float64)
    moved = lo.copy()
    moved[1, 2] -= 0.02
    batched.set_param("floor.lo", moved)
    st = block_state([[BLOCK]] * 3, lab_config())
    batched.set_state(st)
    batched.step(250)
    rise = (batched.get_state().x[:, :, 2] - st.x[:, :, 2])[:, st.active[0]].mean(axis=1)
    assert abs(rise[0]) < 1e-3 and rise[1] > 8e-3, rise
    batched.set_param("floor.lo", lo)
    batched.set_param("gravity.direction", [0.0, 0.0, -1.0])


def test_effect_config_errors():
    from crosshand.sim.effects import Adhesion, Boundary, Gravity

    with pytest.raises(ConfigError, match="unknown face"):
        Boundary(faces=["z-", "top"])
    with pytest.raises(ConfigError, match="unknown mode"):
        Boundary(mode="bouncy")
    with pytest.raises(ConfigError, match="non-zero 3-vector"):
        Gravity(direction=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="traction"):
        Adhesion(traction=-1.0)
