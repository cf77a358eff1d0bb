"""Closed-form physics on the lab model (B = 1, one compiled engine shared with the parity tests):
free fall x = x0 - g t^2 / 2 until contact; a block sliding on a Coulomb floor stops within
v0^2 / (2 mu g); plasticine pressed onto the floor stays above lo - 1.5 dx (the B-spline support:
crosshand.sim.mpm.solver, "The floor")."""
import numpy as np
import pytest

from crosshand.sim.mpm.testing import LAB_N, block_state, lab_config

G = 9.81


@pytest.fixture(scope="module")
def lab(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    return Solver(lab_config(), batch=1, n_particles=LAB_N)


def _effects(solver, **on):
    for name in solver.effects:
        solver.set_active(name, on.get(name, False))


def test_free_fall_follows_g_t2_over_2_until_contact(lab):
    _effects(lab, gravity=True, floor=True, walls=True)
    st = block_state([[{"center": (0.115, 0.115, 0.16), "size": (0.04, 0.04, 0.04), "material": "elastic"}]],
                     lab.config)
    lab.set_state(st)
    n, dt = 250, lab.dt  # 0.05 s: the cube falls 12 mm, its bottom (0.14 m) stays far above the floor (0.03 m)
    lab.step(n)
    out = lab.get_state()
    act = st.active[0]
    dz = (out.x[0, act, 2] - st.x[0, act, 2]).astype(np.float64)
    t = n * dt
    # symplectic Euler on the grid: v_k = -g k dt, x_n = x_0 - g dt^2 n (n + 1) / 2 exactly
    np.testing.assert_allclose(dz, -G * dt * dt * n * (n + 1) / 2, atol=2e-6)
    # ... which is g t^2 / 2 up to the first-order term g t dt / 2
    assert np.abs(dz + G * t * t / 2).max() <= G * t * dt / 2 + 2e-6
    # float32: each of the 250 grid -> particle transfers rounds v (ulp(0.49) = 6e-8) by a
    # position-dependent amount; up to 250 x 3e-8 = 7.5e-6 (1.5e-5 relative). CUDA's fused
    # multiply-adds measured 1.02e-5 relative on an H100 (the CPU stays under 1e-5)
    np.testing.assert_allclose(out.v[0, act, 2], -G * t, rtol=2e-5)
    np.testing.assert_allclose(out.x[0, act, :2], st.x[0, act, :2], atol=1e-6)
    np.testing.assert_allclose(out.F[0, act], np.broadcast_to(np.eye(3), out.F[0, act].shape), atol=1e-5)


def test_block_sliding_on_coulomb_floor_stops_within_v2_over_2_mu_g(lab):
    mu, v0 = 0.5, 0.4
    lab.set_param("floor.friction", mu)
    floor = lab.effects["floor"].get_param("lo")[0, 2]
    st = block_state([[{"center": (0.07, 0.115, floor + 0.015), "size": (0.06, 0.06, 0.03),
                        "material": "plasticine"}]], lab.config)
    # settle under gravity with strong damping (100 ms): the floor's normal force builds up, the
    # elastic bounce of a block released unstressed dies out
    _effects(lab, gravity=True, floor=True, walls=True, damping=True)
    lab.set_param("damping.rate", 100.0)
    lab.set_state(st)
    lab.step(500)
    lab.set_active("damping", False)
    settled = lab.get_state()
    act = settled.active[0]
    assert np.abs(settled.v[0, act]).max() < 1e-2
    settled.v[0, act] += np.array([v0, 0.0, 0.0], np.float32)
    settled.C[0, act] = 0.0
    lab.set_state(settled)
    m = lab.particle_mass()[0, act]
    com = [np.average(settled.x[0, act, 0], weights=m)]
    stop_time = v0 / (mu * G)  # 82 ms
    for _ in range(int(1.3 * stop_time / lab.dt) // 10):
        lab.step(10)
        com.append(np.average(lab.get_state().x[0, act, 0], weights=m))
    # the stopping distance: where the centre of mass comes to rest (afterwards the elastic block,
    # its base held by static friction, sways back and forth a little around that point)
    distance = max(com) - com[0]
    expected = v0 ** 2 / (2 * mu * G)  # 16.3 mm
    assert distance == pytest.approx(expected, rel=0.10), (distance, expected)
    t_stop = (int(np.argmax(com)) * 10) * lab.dt
    assert t_stop == pytest.approx(stop_time, rel=0.15), (t_stop, stop_time)


@pytest.mark.parametrize("friction", [0.5, 0.0])  # Coulomb floor, and a frictionless (slip) one
def test_pressed_plasticine_stays_above_the_b_spline_bound_below_the_floor(lab, friction):
    from crosshand.sim.mpm.solver import FLOOR_SINK_BOUND

    floor = float(lab.effects["floor"].get_param("lo")[0, 2])
    dx = lab.dx
    # 2 cm of plasticine (yield stress 5 kPa) under a 4 cm elastic block of 30 g/cm^3: 11.8 kPa
    # presses it flat and squeezes its bottom particles into the floor's wall layer
    st = block_state([[{"center": (0.115, 0.115, floor + 0.01 + 1e-4), "size": (0.04, 0.04, 0.02), "material": "plasticine"},
                       {"center": (0.115, 0.115, floor + 0.04 + 2e-4), "size": (0.04, 0.04, 0.04), "material": "elastic"}]],
                     lab.config)
    _effects(lab, gravity=True, floor=True, walls=True)
    density = lab.get_param("elastic.density")
    lab.set_param("elastic.density", 3.0e4)
    lab.set_param("floor.friction", friction)
    try:
        lab.set_state(st)
        act = st.active[0]
        lowest = np.inf
        for _ in range(200):  # 0.4 s, checked every 10 substeps
            lab.step(10)
            lowest = min(lowest, float(lab.get_state().x[0, act, 2].min()))
    finally:
        lab.set_param("elastic.density", density)
        lab.set_param("floor.friction", 0.5)
    # the press does reach into the wall layer (measured -0.7 dx with friction, -0.9 dx without),
    # so the bound below is tested, not trivially met; a floor applied one node too deep (nodes at
    # lo - dx left free) lets the same press sink ~1 dx further and fails it
    assert lowest < floor - 0.25 * dx
    assert lowest > floor - FLOOR_SINK_BOUND * dx
