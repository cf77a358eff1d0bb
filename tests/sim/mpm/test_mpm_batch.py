"""Batched scenes: B independent scenes in one launch give what the scenes give one by one;
per-scene parameters and flags change behaviour without recompiling; the NaN / out-of-domain check
names the scene, the substep and the quantity; the engine is reused, not recompiled."""
import numpy as np
import pytest

from crosshand.core.errors import SimulationError
from crosshand.sim.mpm.testing import LAB_N, block_state, lab_config

SCENES = [  # three different scenes (bodies, materials, velocities)
    [{"center": (0.11, 0.11, 0.08), "size": (0.05, 0.05, 0.05), "material": "plasticine", "velocity": (0.3, 0, -0.5)}],
    [{"center": (0.08, 0.12, 0.06), "size": (0.04, 0.04, 0.04), "material": "elastic", "velocity": (0, 0, -1.0)},
     {"center": (0.15, 0.10, 0.05), "size": (0.03, 0.03, 0.03), "material": "plasticine"}],
    [{"center": (0.12, 0.12, 0.045), "size": (0.06, 0.03, 0.03), "material": "elastic", "velocity": (-0.4, 0.2, 0)}],
]
YIELD = np.array([2e3, 5e3, 1e4])
GRAVITY = np.array([9.81, 5.0, 12.0])


@pytest.fixture(scope="module")
def batched(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    return Solver(lab_config(), batch=3, n_particles=LAB_N)


@pytest.fixture(scope="module")
def single(ti_backend):
    from crosshand.sim.mpm.solver import Solver

    return Solver(lab_config(), batch=1, n_particles=LAB_N)


def _defaults(solver):
    for name, eff in solver.config.effects.items():
        solver.set_active(name, eff.active)


def test_batched_equals_one_by_one(batched, single):
    cfg = lab_config()
    st = block_state(SCENES, cfg, seed=7, jitter=0.3)
    _defaults(batched)
    batched.set_param("plasticine.yield_stress", YIELD)
    batched.set_param("gravity.g", GRAVITY)
    batched.set_state(st)
    batched.step(150)
    together = batched.get_state()
    for b in range(3):
        _defaults(single)
        single.set_param("plasticine.yield_stress", YIELD[b])
        single.set_param("gravity.g", GRAVITY[b])
        single.set_state(st.scene(b))
        single.step(150)
        alone = single.get_state()
        act = st.active[b]
        assert np.abs(alone.x[0, act] - st.x[b, act]).max() > 5e-3  # it did move
        # same kernels, same order of operations: only the order of float atomics may differ
        np.testing.assert_allclose(together.x[b, act], alone.x[0, act], atol=2e-6)
        np.testing.assert_allclose(together.v[b, act], alone.v[0, act], atol=2e-4)
        np.testing.assert_allclose(together.F[b, act], alone.F[0, act], atol=2e-4)



def test_where_the_active_particles_sit_in_the_padding_does_not_matter(single):
    """The particle loops run over [0, highest active slot]; particles moved to scattered slots up
    to the very last one must advance exactly as the same particles packed at the front."""
    from dataclasses import replace

    cfg = lab_config()
    small = [{"center": (0.11, 0.11, 0.06), "size": (0.025, 0.025, 0.025), "material": "plasticine",
              "velocity": (0.2, 0, -0.5)}]
    st = block_state([small], cfg, seed=3, jitter=0.3)
    act = np.flatnonzero(st.active[0])
    n = len(act)
    assert n < LAB_N // 2, "the test needs free slots"
    slots = np.sort(np.random.default_rng(0).choice(LAB_N - 1, n - 1, replace=False))
    slots = np.append(slots, LAB_N - 1)  # the last slot is in use
    spread = {}
    for name in ("x", "v", "C", "F", "Jp", "vol", "material", "active"):
        a = getattr(st, name)
        b = np.zeros_like(a) if name != "F" else np.broadcast_to(np.eye(3, dtype=a.dtype), a.shape).copy()
        b[0, slots] = a[0, act]
        spread[name] = b
    _defaults(single)
    results = []
    for state in (st, replace(st, **spread)):
        single.set_state(state)
        single.step(60)
        results.append(single.get_state())
    packed, scattered = results
    assert np.abs(packed.x[0, act] - st.x[0, act]).max() > 1e-3  # it did move
    np.testing.assert_allclose(scattered.x[0, slots], packed.x[0, act], atol=2e-6)
    np.testing.assert_allclose(scattered.v[0, slots], packed.v[0, act], atol=2e-4)
    free = np.setdiff1d(np.arange(LAB_N), slots)
    np.testing.assert_array_equal(scattered.x[0, free], spread["x"][0, free])  # padding untouched

def test_per_scene_params_and_flags_without_recompiling(batched):
    kernel = batched._engine.substep._primal
    n_compiled = len(kernel.compiled_kernels)
    assert n_compiled >= 1
    st = block_state([[{"center": (0.11, 0.11, 0.15), "size": (0.03, 0.03, 0.03), "material": "elastic"}]] * 3,
                     lab_config())
    _defaults(batched)
    batched.set_param("gravity.g", [0.0, 9.81, 19.62])
    batched.set_state(st)
    batched.step(100)
    dz = (batched.get_state().x[:, 0, 2] - st.x[:, 0, 2]).astype(float)
    np.testing.assert_allclose(dz, np.array([0.0, 1.0, 2.0]) * dz[1], rtol=1e-5, atol=1e-8)
    assert dz[1] < -1e-3
    batched.set_param("gravity.g", 9.81)
    batched.set_active("gravity", [True, False, True])
    batched.set_param("gravity.direction", [[0, 0, -1], [0, 0, -1], [1, 0, 0]])  # scene 2: sideways
    batched.set_state(st)
    batched.step(100)
    out = batched.get_state()
    d = (out.x[:, 0] - st.x[:, 0]).astype(float)
    assert d[0, 2] == pytest.approx(dz[1], rel=1e-5) and abs(d[1]).max() < 1e-7
    assert d[2, 0] == pytest.approx(-dz[1], rel=1e-5) and abs(d[2, 2]) < 1e-7
    assert batched.get_active("gravity").tolist() == [True, False, True]
    assert len(kernel.compiled_kernels) == n_compiled and batched._engine.substep._primal is kernel
    batched.set_param("gravity.direction", [0, 0, -1])


def test_engine_is_reused_by_a_new_solver_of_the_same_model(batched):
    from crosshand.sim.mpm.solver import Solver

    engine = batched._engine
    batched.close()
    again = Solver(lab_config(), batch=3, n_particles=LAB_N)
    assert again.reused_engine and again._engine is engine
    assert again.get_param("gravity.g").tolist() == pytest.approx([9.81] * 3)  # re-bound to the config
    assert again.get_active("damping").tolist() == [False] * 3
    with pytest.raises(SimulationError, match="closed"):  # the closed solver no longer reaches the engine
        batched.step(1)
    again.close()
    batched._engine = engine  # hand it back to the fixture's solver (test only: close is final)
    engine.owner = __import__("weakref").ref(batched)


def test_nan_and_escape_name_scene_substep_and_quantity(batched):
    cfg = lab_config()
    st = block_state(SCENES, cfg)
    _defaults(batched)
    st.v[2, 5] = np.nan
    batched.set_state(st)
    with pytest.raises(SimulationError, match=r"scene 2: non-finite .* detected at substep 50 \(checks every 50"):
        batched.step(60)
    st = block_state(SCENES, cfg)
    st.x[1, 3] = (0.005, 0.1, 0.1)  # below lo + dx: outside the stencil-safe box
    batched.set_state(st)
    with pytest.raises(SimulationError, match=r"scene 1: particle outside the domain \(1 particle\(s\), first particle 3\)"):
        batched.step(50)
