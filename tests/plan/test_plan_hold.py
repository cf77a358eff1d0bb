"""The hold rule of the closed loop: execute a plan only if it is predicted to beat doing nothing."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.core.config import load_config
from crosshand.core.errors import ConfigError
from crosshand.plan.cem import CEMConfig, PlanSearch
from crosshand.plan.closed_loop import PlanRunConfig, should_hold
from crosshand.plan.costs import ChamferCost
from crosshand.plan.dynamics import PlanState
from crosshand.plan.motion import ActionSpace, ActionSpaceConfig
from crosshand.plan.mpc import MPC
from crosshand.robots.registry import get_hand


def test_should_hold_compares_with_the_reference_less_the_margin():
    assert not should_hold(0.9, 1.0)
    assert should_hold(1.0, 1.0)          # equal: nothing is gained
    assert should_hold(0.95, 1.0, 0.1)    # a gain smaller than the margin
    assert not should_hold(0.85, 1.0, 0.1)
    assert should_hold(float("nan"), 1.0) and should_hold(0.5, float("nan"))


def test_still_motion_holds_every_joint_and_the_wrist():
    hand = get_hand("ability")
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=2, steps=4, return_steps=1))
    q0 = hand.rest_q + 0.05
    wrist = np.array([0.01, -0.02, 0.08, 1.0, 0.0, 0.0, 0.0])
    m = space.particles(space.still(q0, wrist))
    assert m.samples == 1 and m.n_steps == space.n_steps == 10
    np.testing.assert_array_equal(m.q[0], np.broadcast_to(q0, m.q[0].shape))
    np.testing.assert_array_equal(m.wrist[0, :, :3, 3], np.broadcast_to(wrist[:3], (11, 3)))
    # the same FK of the same configuration at every step: the displacement field is exactly zero
    assert torch.count_nonzero(m.displacements()) == 0


class _BiasedDynamics:
    """Predicts every motion's object as the observed one moved 1 cm up: a model whose bias is the
    same with and without an action, so no plan is better than doing nothing."""

    def __call__(self, state: PlanState, motion) -> torch.Tensor:
        obj = torch.as_tensor(state.object_particles, dtype=torch.float32) + torch.tensor([0.0, 0.0, 0.01])
        return obj.expand(motion.samples, -1, -1).clone()


def test_a_constant_bias_is_in_the_still_prediction_too():
    hand = get_hand("ability")
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=1, steps=3))
    rng = np.random.default_rng(0)
    obj = rng.uniform(-0.02, 0.02, (40, 3)) + [0.0, 0.0, 0.02]
    target = obj + [0.0, 0.0, 0.012]  # the target lies where the bias moves every prediction
    search = PlanSearch(len(space.names), space.horizon, space.param_dim, CEMConfig(samples=8, iterations=1),
                        active=space.active)
    mpc = MPC(_BiasedDynamics(), ChamferCost(), search, space, target)
    state = PlanState(object_particles=obj, qpos=hand.rest_q, wrist=np.array([0, 0, 0.1, 1.0, 0, 0, 0]))
    plan = mpc.replan(state)
    observed = float(ChamferCost()(torch.as_tensor(obj[None], dtype=torch.float32), target)[0])
    still = mpc.predict_still(state)
    # against the observed object every plan looks like a gain (the observed rule would act) ...
    assert not should_hold(plan.task_cost, observed)
    # ... against the model's own prediction of doing nothing, none is (float32 Chamfer of the same
    # cloud twice: identical inputs, identical result)
    assert plan.task_cost == pytest.approx(still, abs=1e-9)
    assert should_hold(plan.task_cost, still)


def test_bad_hold_settings_are_config_errors():
    with pytest.raises(ConfigError, match="hold_reference"):
        load_config(PlanRunConfig, "configs/plan/tiny.yaml", ["hold_reference=model"])
    with pytest.raises(ConfigError, match="hold_margin"):
        load_config(PlanRunConfig, "configs/plan/tiny.yaml", ["hold_margin=-0.001"])
