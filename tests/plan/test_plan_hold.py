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


def test_gain_error_cancels_a_shared_bias_and_sees_a_wrong_gain():
    from crosshand.plan.closed_loop import gain_error

    # the dynamics predict 2 mm too high on both sides and the right gain of 1 mm: no error
    assert gain_error(0.012, 0.011, 0.010, 0.009) == pytest.approx(0.0, abs=1e-15)
    # a predicted gain of 1 mm where the action lost 2 mm: wrong by 3 mm
    assert gain_error(0.010, 0.009, 0.010, 0.012) == pytest.approx(0.003, abs=1e-15)


def test_adaptive_margin_is_the_mean_gain_error_above_the_floor():
    from crosshand.plan.closed_loop import adaptive_margin

    assert adaptive_margin(0.001, []) == 0.001                     # nothing executed yet: the floor
    assert adaptive_margin(0.001, [0.002, 0.004]) == pytest.approx(0.003, abs=1e-15)
    assert adaptive_margin(0.005, [0.002, 0.004]) == 0.005         # never below the configured margin
    assert adaptive_margin(0.0, [float("nan"), 0.002]) == pytest.approx(0.002, abs=1e-15)


def test_prefix_keeps_the_first_plan_steps_exactly():
    hand = get_hand("ability")
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=3, steps=4, return_steps=1))
    rng = np.random.default_rng(1)
    choice, u = space.uniform(5, rng)
    full = space.particles(space.motion(choice, u, hand.rest_q, np.array([0, 0, 0.1, 1.0, 0, 0, 0])))
    part = full.prefix(2)
    assert part.n_steps == 2 * full.steps_per_primitive and part.choice.shape == (5, 2)
    np.testing.assert_array_equal(part.q, full.q[:, :11])
    # a slice of the same tensor: the prefix's displacement field is the full one's first steps
    assert torch.equal(part.displacements(), full.displacements()[:, :10])
    for bad in (0, 4):
        with pytest.raises(ValueError, match="prefix"):
            full.prefix(bad)


class _OverpromisingDynamics:
    """Promises that any motion of the hand moves the box by the shift that took it from where it
    started onto the target (a fixed vector: the model learnt one push), and that holding still
    leaves it where it is: a model that promises far more than a push delivers."""

    def __init__(self, target, start: np.ndarray):
        self.shift = torch.zeros(3)
        self.shift[:2] = torch.as_tensor(target.centroid_xy() - np.asarray(start)[:, :2].mean(0), dtype=torch.float32)

    def __call__(self, state: PlanState, motion) -> torch.Tensor:
        obj = torch.as_tensor(state.object_particles, dtype=torch.float32)
        moved = motion.displacements().abs().flatten(1).amax(1) > 0                 # [S]
        pred = obj.expand(motion.samples, -1, -1).clone()
        pred[moved] += self.shift
        return pred


@pytest.mark.parametrize("adaptive", [False, True])
def test_an_overpromising_model_is_trusted_once_with_the_adaptive_margin(ti_backend, tmp_path, adaptive):
    """Its first push falls short of the promise, so the gain error is the promise less what the
    push delivered; the next promise is the distance left less the distance the box already moved
    (the fixed shift now overshoots by that much): below the error whenever the push moved the box,
    so the adaptive margin holds. Without it the model pushes on every replan."""
    from crosshand.plan.closed_loop import build_env, run
    from crosshand.plan.targets import make_target

    cfg = load_config(PlanRunConfig, "configs/plan/push_tiny.yaml",
                      [f"out={tmp_path}", "planner.samples=4", "planner.iterations=1", "replans=2", "gif=false",
                       f"hold_margin_adaptive={str(adaptive).lower()}"])
    env = build_env(cfg)
    try:
        start = np.asarray(env.reset(cfg.seed).object_particles[0], np.float64)
        liar = _OverpromisingDynamics(make_target(cfg.target, env.box_points), start)
        m = run(cfg, progress=False, dynamics=liar, env=env)
    finally:
        env.close()
    first, second = m["steps"][1], m["steps"][2]
    assert not first["held"]
    if not adaptive:
        assert not second["held"] and first["executed_gain"] is None and second["hold_margin"] == 0.0
        return
    g = first["executed_gain"]
    # horizon = execute: the predicted gain is the still prediction's cost less the plan's
    assert g["predicted"] == pytest.approx(first["predicted_cost_still"] - first["predicted_cost"], abs=1e-12)
    assert g["realised"] == pytest.approx(first["cost_before"] - second["cost_before"], abs=1e-7)  # float32 costs
    assert g["error"] == pytest.approx(abs(g["predicted"] - g["realised"]), abs=1e-12)
    assert second["hold_margin"] == pytest.approx(g["error"], abs=1e-12)
    assert abs(g["realised"]) > 1e-3, "the first push should change the box's distance to the target (else the promise does not shrink)"
    assert second["held"]


def test_adaptive_margin_needs_the_hold_rule():
    with pytest.raises(ConfigError, match="hold_margin_adaptive"):
        load_config(PlanRunConfig, "configs/plan/tiny.yaml", ["hold_margin_adaptive=true", "hold_if_worse=false"])
