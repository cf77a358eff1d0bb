"""Every registered effect (plug-ins installed in the environment included) and the effect template
pass the contract (crosshand.sim.mpm.contract): declared units and bounds, per-scene parameters,
and at its off values an active effect does what the inactive one does. The template, compiled and
stepped, follows its closed form: wind drag v(t) = u + (v0 - u) exp(-k t)."""
import numpy as np
import pytest

from crosshand.sim.effects import EFFECTS
from crosshand.sim.effects._template import WindTemplate


@pytest.fixture(scope="module")
def contract_solver(ti_backend):
    from crosshand.sim.mpm.contract import check_effects_contract, registered_effects

    return check_effects_contract(registered_effects())


def test_every_registered_effect_and_the_template_pass_the_contract(contract_solver):
    assert contract_solver is not None
    # the effects with off values were stepped in the contract's solver (the rest: no off values)
    assert {"gravity", "damping", "boundary", "adhesion", "wind_template"} <= set(contract_solver.effects)


def test_the_effect_template_follows_its_closed_form(contract_solver):
    """A free block (nothing else active) under the template's wind drag: the momentum-weighted
    velocity decays exactly onto the wind (the hook integrates dv/dt = k (u - v) exactly; float32
    rounding of ~100 multiplications by exp(-k dt): rtol 2e-5)."""
    from crosshand.sim.mpm.contract import moving_block_state

    s = contract_solver
    for name in s.effects:
        s.set_active(name, name == "wind_template")
    k = np.array([0.0, 15.0])
    s.set_param("wind_template.coefficient", k)
    s.set_param("wind_template.wind", [0.5, -0.2, 0.1])
    state = moving_block_state(s.config, 2)
    state.x[..., 2] += 0.03  # lifted off the (inactive) floor: nothing but the drag acts
    s.set_state(state)
    n = 100
    s.step(n)
    m = s.particle_mass()
    v = (m[..., None] * s.get_state().v).sum(axis=1) / m.sum(axis=1)[:, None]
    u, v0 = np.array([0.5, -0.2, 0.1]), np.array([0.3, 0.1, -0.2])
    want = u + (v0 - u) * np.exp(-k * n * s.dt)[:, None]
    np.testing.assert_allclose(v, want, rtol=2e-5, atol=1e-6)
    s.set_param("wind_template.coefficient", 1.0)


def test_declared_parameters_derive_params_units_bounds_and_off_values():
    """One declaration per parameter (param field metadata); PARAMS, UNITS, BOUNDS, off_values()
    are read from it, so a class cannot list a parameter without its unit."""
    from crosshand.sim.effects import Damping, Gravity
    from crosshand.sim.mpm.contract import check_declarations

    assert Damping.PARAMS == ("rate",) and Damping.UNITS == {"rate": "1/s"} and Damping.BOUNDS == {"rate": (0.0, 1e9)}
    assert Damping().off_values() == {"rate": 0.0} and Gravity().off_values() == {"g": 0.0}
    assert WindTemplate.PARAMS == ("coefficient", "wind") and WindTemplate().off_values() == {"coefficient": 0.0}
    for key, cls in EFFECTS.items().items():
        check_declarations(cls.example())
