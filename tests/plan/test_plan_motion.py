"""Primitive plans -> commanded motion -> FK particles and displacement fields."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.core.frames import pose_to_matrix
from crosshand.plan.cem import CEMConfig, PlanSearch
from crosshand.plan.motion import ActionSpace, ActionSpaceConfig
from crosshand.robots.registry import get_hand

HANDS = ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm", "human"]


def _start():
    W = pose_to_matrix(np.array([0.01, -0.02, 0.08]), np.array([np.cos(0.2), 0.0, np.sin(0.2), 0.0]))
    return W


def test_motion_rows_are_the_env_trajectories_from_the_start_pose():
    # the composition W = Trans(p0) W_id(s) Rot(R0) must equal the primitive's own trajectory from W0,
    # which is what the env executes (env.primitive_actions); both are float64 products of the same
    # matrices, so they agree to ~1e-15 per entry
    hand = get_hand("ability")
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=2, steps=6, return_steps=3))
    rng = np.random.default_rng(0)
    choice, u = space.uniform(16, rng)
    W0 = _start()
    m = space.motion(choice, u, hand.rest_q, W0)
    assert m.q.shape == (16, 1 + 2 * 9, hand.dof) and m.n_steps == 18
    for s in range(16):
        W = W0
        for h in range(2):
            prim = space.prims[choice[s, h]]
            tr = prim.trajectory(m.params[s, h, :prim.dim], 6, start_wrist=W)
            rows = slice(1 + 9 * h, 1 + 9 * h + 6)
            np.testing.assert_allclose(m.q[s, rows], tr.q, atol=1e-12)
            np.testing.assert_allclose(m.wrist[s, rows], tr.wrist, atol=1e-12)
            # the return ends where the primitive started: joints at its start pose, wrist at W
            np.testing.assert_allclose(m.q[s, 1 + 9 * h + 8], prim.q0, atol=1e-12)
            np.testing.assert_allclose(m.wrist[s, 1 + 9 * h + 8], W, atol=1e-12)
            W = m.wrist[s, 1 + 9 * h + 8]


def test_without_return_each_primitive_starts_where_the_last_ended():
    hand = get_hand("ability")
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=2, steps=5, primitives=["PalmPress"]))
    u = np.array([[[0.5, 0.0], [0.5, 0.0]]])  # yaw 0, dz at its lower bound twice
    m = space.motion(np.zeros((1, 2), int), u, hand.rest_q, _start())
    dz = space.prims[0].low[1]
    assert m.wrist[0, -1, 2, 3] == pytest.approx(_start()[2, 3] + 2 * dz)


def test_fk_displacements_are_the_particle_difference_of_the_two_configurations():
    # a_t = Phi(q_{t+1}) - Phi(q_t), checked against an independent float64 evaluation: link poses
    # from FK in float64, particles as R p + t in numpy. The planner's FK runs in float32: positions
    # of ~0.2 m carry ~0.2 * 6e-8 rounding per operation over a few dozen chained products, so 2e-6 m
    hand = get_hand("xhand")
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=1, steps=4))
    choice, u = space.uniform(5, np.random.default_rng(2))
    m = space.particles(space.motion(choice, u, hand.rest_q, _start()))
    a = m.displacements().numpy()
    assert a.shape == (5, 4, hand.particles().points.shape[0], 3)
    kin64 = hand.kinematics("cpu", "float64")
    pts, links = hand.particles().points, hand.particles().link_ids
    for s in range(5):
        T = kin64.link_poses(torch.as_tensor(m.q[s]), torch.as_tensor(m.wrist[s])).numpy()  # [N+1, L, 4, 4]
        Tl = T[:, links]  # [N+1, Ne, 4, 4]
        X = np.einsum("tnij,nj->tni", Tl[..., :3, :3], pts) + Tl[..., :3, 3]
        np.testing.assert_allclose(a[s], X[1:] - X[:-1], atol=2e-6)
        np.testing.assert_allclose(m.hand_particles[s].numpy(), X, atol=2e-6)


@pytest.mark.parametrize("uid", HANDS)
def test_sampled_plans_never_leave_bounds_or_joint_limits(uid):
    hand = get_hand(uid)
    for task in ("plasticine", "push"):
        space = ActionSpace(hand, task, ActionSpaceConfig(horizon=3, steps=4, return_steps=2))
        search = PlanSearch(len(space.names), 3, space.param_dim, CEMConfig(init_std=3.0, seed=1), active=space.active)
        search.mean[:] = np.random.default_rng(0).uniform(-1, 2, search.mean.shape)  # centred outside the cube
        choice, u = search.sample(400)
        m = space.motion(choice, u, hand.rest_q, _start())
        for k, prim in enumerate(space.prims):
            p = m.params[..., :prim.dim][choice == k]
            assert np.all(p >= prim.low) and np.all(p <= prim.high), (task, prim.name)
            if prim.name == "Push":
                n = p[:, prim.param_names.index("n_fingers")]
                assert np.all(n == np.rint(n))
        assert np.all(m.q >= hand.lower - 1e-12) and np.all(m.q <= hand.upper + 1e-12)


def test_unknown_primitive_is_a_config_error():
    with pytest.raises(ConfigError, match="not available"):
        ActionSpace(get_hand("ability"), "plasticine", ActionSpaceConfig(primitives=["Push"]))
    with pytest.raises(ConfigError, match="task"):
        ActionSpace(get_hand("ability"), "juggle", ActionSpaceConfig())


def test_settle_steps_hold_the_last_targets_after_each_primitive():
    # the same plans with and without 4 settle steps: the settled motion is the other one with each
    # primitive's last row repeated 4 times (a copy: exact), so the next primitive starts from the same pose
    hand = get_hand("ability")
    rng = np.random.default_rng(1)
    plain = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=2, steps=5, return_steps=2))
    held = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=2, steps=5, return_steps=2, settle_steps=4))
    choice, u = plain.uniform(6, rng)
    a, b = plain.motion(choice, u, hand.rest_q, _start()), held.motion(choice, u, hand.rest_q, _start())
    assert held.steps_per_primitive == 11 and b.n_steps == 22 == held.n_steps and a.n_steps == 14
    for h in range(2):
        np.testing.assert_array_equal(b.q[:, 1 + 11 * h:1 + 11 * h + 7], a.q[:, 1 + 7 * h:1 + 7 * (h + 1)])
        np.testing.assert_array_equal(b.wrist[:, 1 + 11 * h:1 + 11 * h + 7], a.wrist[:, 1 + 7 * h:1 + 7 * (h + 1)])
        for k in range(7, 11):
            np.testing.assert_array_equal(b.q[:, 1 + 11 * h + k], a.q[:, 7 * (h + 1)])
            np.testing.assert_array_equal(b.wrist[:, 1 + 11 * h + k], a.wrist[:, 7 * (h + 1)])
    assert held.still(hand.rest_q, _start()).n_steps == 22  # holding still lasts as long as a plan
    with pytest.raises(ConfigError, match="settle_steps"):
        ActionSpace(hand, "plasticine", ActionSpaceConfig(settle_steps=-1))
