"""The drives lag a fast return: after the XHand's 45-degree yaw press and its 3-step return the wrist is
centimetres behind its targets and, held there, drags the dough while it catches up. settle_steps holds
the last targets inside the primitive, so the primitive ends with the hand where it was sent and the
closed loop observes (and the oracle predicts) a scene at rest. The case of Table I's XHand oracle
anomaly (docs/results.md, Table I, session 13: letter R, trial 0, the first replan's press)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crosshand.core.config import load_config
from crosshand.plan.closed_loop import PlanRunConfig, build_env, hand_lag
from crosshand.plan.dynamics import PlanState
from crosshand.plan.motion import ActionSpace
from crosshand.sim.envs.base import Action


def _press(env, space):
    """Reset to seed 0 and execute PalmPress yaw -45 deg, dz -15.4 mm (the first press of that trial)."""
    env.reset(0)
    state = PlanState.from_env(env)
    k = list(space.names).index("PalmPress")
    prim = space.prims[k]
    params = np.zeros((1, 1, space.param_dim))
    params[0, 0, :prim.dim] = [{"yaw": -0.7854, "dz": -0.0154}[n] for n in prim.param_names]
    m = space.motion(np.array([[k]]), space.to_unit(np.array([[k]]), params), state.qpos, state.wrist)
    w7 = m.wrist_poses()
    for t in range(1, m.n_steps + 1):
        obs = env.step(Action(m.q[:, t].astype(np.float32), w7[:, t].astype(np.float32)))
    return np.asarray(obs.object_particles[0], np.float64)


def _hold(env, n):
    q, w = env.targets()
    for _ in range(n):
        obs = env.step(Action(q.astype(np.float32), w.astype(np.float32)))
    return np.asarray(obs.object_particles[0], np.float64)


@pytest.mark.slow
def test_settle_steps_end_the_primitive_with_the_hand_at_rest(ti_backend, tmp_path):
    cfg = load_config(PlanRunConfig, "configs/plan/table1_cpu.yaml", ["hand=xhand", f"out={tmp_path}"])
    env = build_env(cfg)
    try:
        fast = ActionSpace(env.hand, "plasticine", dataclasses.replace(cfg.action, settle_steps=0))  # as session 12 ran
        settled = ActionSpace(env.hand, "plasticine", dataclasses.replace(cfg.action, settle_steps=4))
        # measured on this scene: 56.5 mm behind after the return; 4 held steps bring it to 0.8 mm and
        # move the dough by 2.4 mm on average (as much as the press itself changes the letter's Chamfer)
        x = _press(env, fast)
        assert hand_lag(env)["wrist_m"] > 0.02
        moved = np.linalg.norm(_hold(env, 4) - x, axis=1).mean()
        assert moved > 1e-3
        x = _press(env, settled)
        assert hand_lag(env)["wrist_m"] < 3e-3
        # with the hand at rest the dough still relaxes (0.69 mm over the next 4 steps, then ~0.03 mm a
        # step): settling removes the drag of the catching-up hand, not the material's own settling
        still = np.linalg.norm(_hold(env, 4) - x, axis=1).mean()
        assert still < 0.5 * moved
    finally:
        env.close()
