"""The checks every effect must pass, run in a solver (effects are grid/particle hooks: they can
only be exercised inside the substep kernel). A material's own contract is
`crosshand.sim.materials.contract` (its hooks evaluated point by point).

    check_declarations(obj)                    # a material or an effect: units, bounds, off values
    check_effects_contract({"name": effect})   # every effect in ONE solver (one compilation)

What `check_effects_contract` asserts for each effect e, with every other effect inactive except
the contract's own gravity, on two scenes holding the same moving block:
  off values   scene 0 without e (inactive), scene 1 with e active at `off_values()`: the same
               trajectory (float32 tolerance below); effects without off values, or whose off
               values leave part of the effect on (`OFF_IS_NO_OP = False`: a frictionless wall),
               skip this
  per scene    each run-time parameter set to two different in-bounds values in the two scenes
               reads back per scene
"""
from __future__ import annotations

import copy
from typing import Any

import numpy as np

from crosshand.sim.params import param_specs

CONTRACT_GRAVITY = "contract_gravity"


def check_declarations(obj: Any) -> None:
    """Every run-time parameter has a unit; its default (when set) and its off value lie in its
    bounds; a parameter is a float or a float vector."""
    cls = type(obj)
    assert cls.PARAMS, f"{cls.__name__}: no run-time parameters declared"
    for p in cls.PARAMS:
        assert cls.UNITS.get(p), f"{cls.__name__}.{p}: no unit"
        value = getattr(obj, p)
        if value is None:
            continue
        arr = np.asarray(value, dtype=np.float64)
        assert arr.ndim <= 1 and np.all(np.isfinite(arr)), f"{cls.__name__}.{p}: not a float or float vector: {value}"
        if p in cls.BOUNDS:
            lo, hi = cls.BOUNDS[p]
            assert np.all((arr >= lo) & (arr <= hi)), f"{cls.__name__}.{p}: default {value} outside [{lo}, {hi}]"
    off = obj.off_values() if hasattr(obj, "off_values") else {}
    for p, v in off.items():
        assert p in cls.PARAMS, f"{cls.__name__}: off value for {p!r}, which is no parameter"
        if p in cls.BOUNDS:
            lo, hi = cls.BOUNDS[p]
            assert np.all((np.asarray(v) >= lo) & (np.asarray(v) <= hi)), f"{cls.__name__}.{p}: off value {v} out of bounds"
    declared = param_specs(cls)
    for p in declared:
        assert p in cls.PARAMS, f"{cls.__name__}.{p}: declared with param() but not in PARAMS"


def registered_effects() -> dict[str, Any]:
    """{name: example instance} of every registered effect (plug-ins included) and the effect
    template: what the contract runs over. Names are the registry keys made identifiers."""
    from crosshand.sim.effects import EFFECTS
    from crosshand.sim.effects._template import WindTemplate

    out = {"".join(c if c.isalnum() else "_" for c in key): cls.example() for key, cls in EFFECTS.items().items()}
    out["wind_template"] = WindTemplate()
    return out


def contract_config(effects: dict[str, Any], dt: float = 2e-4) -> Any:
    """16^3 grid (dx 1 cm, walls 2 cells in: 0.02 .. 0.13 m), one soft elastic material 'jelly'
    (the material template, neo-Hookean, E 5 kPa), the contract's gravity and `effects` (deep
    copies; names must not clash with 'jelly' or the gravity)."""
    from crosshand.sim.effects import Gravity
    from crosshand.sim.materials._template import NeoHookeanTemplate
    from crosshand.sim.mpm.config import GridConfig, SolverConfig, StabilityConfig

    all_effects = {CONTRACT_GRAVITY: Gravity()}
    all_effects.update({k: copy.deepcopy(v) for k, v in effects.items()})
    return SolverConfig(grid=GridConfig(res=(16, 16, 16), dx=0.01, lo=(0.0, 0.0, 0.0), padding=2), dt=dt,
                        materials={"jelly": NeoHookeanTemplate(density=1000.0, E=5.0e3, nu=0.3)},
                        effects=all_effects, stability=StabilityConfig(check_every=20))


def with_off_values(effects: dict[str, Any]) -> dict[str, Any]:
    """The effects that have off values (the ones the contract steps in its solver)."""
    return {k: e for k, e in effects.items() if e.off_values()}


def moving_block_state(config: Any, batch: int, n_particles: int = 512) -> Any:
    """A 4 cm jelly block resting on the floor (wall cells 2 dx in) moving sideways and down
    (0.3, 0.1, -0.2) m/s, the same in every scene, so floors, adhesion and drag all act on it."""
    from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box

    rng = np.random.default_rng(0)
    x, vol = sample_box((0.075, 0.075, 0.04), (0.04, 0.04, 0.04), config.grid.dx / 2, 0.0, rng)
    sets = [[ParticleSet(x, vol, "jelly", (0.3, 0.1, -0.2))] for _ in range(batch)]
    return assemble_state(sets, config.materials, n_particles=n_particles)


def check_effects_contract(effects: dict[str, Any], steps: int = 60) -> Any:
    """Assert the contract (module doc) for every effect of `effects`: declarations and per-scene
    parameters on a built copy of each; the off-value trajectory in ONE solver holding every effect
    that has off values (one compilation). Returns that solver (B = 2), or None if no effect has
    off values."""
    from crosshand.sim.mpm.solver import Solver
    from crosshand.sim.params import ModelInfo

    config = contract_config(effects)
    g = config.grid
    info = ModelInfo(batch=2, dx=g.dx, lo=tuple(g.lo), res=tuple(g.res), padding=g.padding, dt=config.dt)
    for name, e in effects.items():
        check_declarations(e)
        built = copy.deepcopy(e)
        built.build(name, info)
        _check_per_scene(name, built)
    with_off = with_off_values(effects)
    if not with_off:
        return None
    config = contract_config(with_off)
    state = moving_block_state(config, 2)
    solver = Solver(config, batch=2, n_particles=state.n_particles)
    act = state.active[0]
    for name in with_off:
        if not type(with_off[name]).OFF_IS_NO_OP:
            continue
        for other in config.effects:
            solver.set_active(other, other == CONTRACT_GRAVITY and name != CONTRACT_GRAVITY)
        solver.set_active(name, [False, True])
        for p, v in solver.effects[name].off_values().items():
            solver.set_param(f"{name}.{p}", v)
        solver.set_state(state)
        solver.step(steps)
        out = solver.get_state()
        moved = np.abs(out.x[0, act] - state.x[0, act]).max()
        assert moved > 1e-3, f"{name}: the contract's block did not move ({moved} m)"
        # the same arithmetic in both scenes but for the effect's own no-op: x agrees to the float32
        # rounding of `steps` position updates of ~0.1 m (60 x ~1e-8 m ~ 1e-6 m)
        err = np.abs(out.x[1, act] - out.x[0, act]).max()
        assert err <= 2e-6, f"{name}: active at off values moved the block by {err} m against inactive"
    return solver


def _check_per_scene(name: str, host: Any) -> None:
    """Two different in-bounds values in the two scenes read back per scene."""
    for p in host.PARAMS:
        cur = host.get_param(p).astype(np.float64)  # [B] or [B, k]
        lo, hi = host.BOUNDS.get(p, (-np.inf, np.inf))
        other = np.clip(0.5 * cur[0] + 0.25 * np.where(cur[0] != 0, np.sign(cur[0]), 1.0), lo, hi)
        if np.allclose(other, cur[0]):
            other = np.clip(cur[0] + 0.1, lo, hi)
        assert not np.allclose(other, cur[0]), f"{name}.{p}: found no second in-bounds value"
        values = np.stack([cur[0], other])
        host.set_param(p, values)
        np.testing.assert_allclose(host.device_values(p), values.astype(np.float32), err_msg=f"{name}.{p}")
        np.testing.assert_array_equal(host.get_param(p), host.device_values(p), err_msg=f"{name}.{p}: host copy")
        host.set_param(p, cur)
