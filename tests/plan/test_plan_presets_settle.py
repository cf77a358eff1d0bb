"""Every CPU planning preset ends its primitives with the hand at rest: run one primitive of the preset's
own action space in the preset's own env and read how far the wrist is behind its targets before the
settle steps (the reason for them: the drives lag the fast return or push) and after them (what the
closed loop observes from). The lag values in the comments were measured on these scenes with
`python bench/plan.py lag` (docs/results.md, "settle steps in every CPU preset, session 13")."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.config import load_config
from crosshand.core.paths import REPO_ROOT
from crosshand.plan.closed_loop import PlanRunConfig, build_env, hand_lag
from crosshand.plan.dynamics import PlanState
from crosshand.plan.motion import ActionSpace
from crosshand.sim.envs.base import Action

# the press whose 2-step return the drives lag most among those measured: 45 degrees of yaw, 15.4 mm down
YAW_PRESS = ("PalmPress", {"yaw": -0.7854, "dz": -0.0154})
# a wide push with every finger: 5 cm forward, 3 cm sideways
WIDE_PUSH = ("Push", {"dx": 0.05, "dy": 0.03, "n_fingers": 4})
AT_REST = 3e-3  # [m] what "at rest" means here: the Table I fix's bound (tests/plan/test_plan_settle.py)


def _lags(env, space: ActionSpace, primitive: str, params: dict[str, float], seed: int = 0) -> tuple[float, float]:
    """From a reset, execute one `primitive` of `space`: the wrist lag (m) after its last moving step
    (steps + return_steps) and after its last step (settle_steps later)."""
    env.reset(seed)
    state = PlanState.from_env(env)
    k = list(space.names).index(primitive)
    prim = space.prims[k]
    p = np.zeros((1, 1, space.param_dim))
    p[0, 0, :prim.dim] = [params[n] for n in prim.param_names]
    m = space.motion(np.array([[k]]), space.to_unit(np.array([[k]]), p), state.qpos, state.wrist)
    w7 = m.wrist_poses()
    moving = space.config.steps + space.config.return_steps
    before = None
    for t in range(1, m.n_steps + 1):
        env.step(Action(m.q[:, t].astype(np.float32), w7[:, t].astype(np.float32)))
        if t == moving:
            before = hand_lag(env)["wrist_m"]
    return before, hand_lag(env)["wrist_m"]


def _plan_preset(path: str, hand: str, primitive: str, params: dict[str, float], floor: float):
    cfg = load_config(PlanRunConfig, path, [f"hand={hand}"])
    assert cfg.action.settle_steps > 0, f"{path} holds no settle steps"
    env = build_env(cfg)
    try:
        before, after = _lags(env, ActionSpace(env.hand, env.spec.task, cfg.action), primitive, params)
    finally:
        env.close()
    assert before > floor  # the drives' lag the settle steps are for (else the test shows nothing)
    assert after < AT_REST


@pytest.mark.slow
@pytest.mark.parametrize("hand", ["ability", "xhand"])
def test_tiny_preset_settles_the_yaw_press(ti_backend, hand):
    # measured: 44.9 (Ability) / 55.9 mm (XHand) behind after the return, 0.7 / 0.8 mm after 4 held steps
    _plan_preset("configs/plan/tiny.yaml", hand, *YAW_PRESS, floor=0.02)


@pytest.mark.slow
def test_push_preset_settles_the_push(ti_backend):
    # measured: 6.3 mm behind after the push (the box then moves 8.0 mm more), 0.0 mm after 2 held steps
    _plan_preset("configs/plan/push_tiny.yaml", "ability", *WIDE_PUSH, floor=3e-3)


@pytest.mark.slow
def test_the_demos_planning_step_settles_the_unseen_hand(ti_backend, tmp_path):
    # the config the demo's step 3 resolves (its scene, the unseen XHand, the tiny preset's action
    # space): 56.0 mm behind after the return, 0.8 mm after 4 held steps
    from crosshand.pipeline.config import load_demo_config
    from crosshand.pipeline.plan import plan_config

    demo = load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), [f"out={tmp_path}"])
    cfg = plan_config(demo, "simulator", tmp_path / "plan")
    assert cfg.action.settle_steps > 0
    env = build_env(cfg)
    try:
        before, after = _lags(env, ActionSpace(env.hand, env.spec.task, cfg.action), *YAW_PRESS)
    finally:
        env.close()
    assert before > 0.02 and after < AT_REST


@pytest.mark.slow
def test_the_simulated_deploy_preset_settles_its_press(ti_backend):
    # configs/real/sim_tiny.yaml's world (the tiny env, Ability) and action space (PalmPress only):
    # the same 44.9 -> 0.7 mm as the tiny plan preset
    from crosshand.real.deploy.config import load_deploy_config
    from crosshand.real.deploy.loop import build_sim_env

    cfg = load_deploy_config(REPO_ROOT / "configs" / "real" / "sim_tiny.yaml", [])
    assert cfg.planner.action_space.settle_steps > 0
    env = build_sim_env(cfg)
    try:
        before, after = _lags(env, ActionSpace(env.hand, cfg.task, cfg.planner.action_space), *YAW_PRESS)
    finally:
        env.close()
    assert before > 0.02 and after < AT_REST
