"""A world model trained on other hands (toy embodiments) plans pushes on a robot hand it never saw."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.synthetic import TOY_EMBODIMENTS, PushingSpec, pushing_episodes
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.trainer import train
from crosshand.plan.cem import CEMConfig, PlanSearch
from crosshand.plan.costs import BoxPoseCost
from crosshand.plan.dynamics import PlanState, WorldModelDynamics
from crosshand.plan.motion import ActionSpace, ActionSpaceConfig
from crosshand.plan.mpc import MPC
from crosshand.plan.targets import BoxTarget
from crosshand.robots.hand import Hand
from crosshand.robots.registry import get_description

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SPEC = PushingSpec(box_n=(3, 3, 2))


@pytest.fixture(scope="module")
def toy_checkpoint(tmp_path_factory):
    """A tiny model trained on the four toy hands' pushing episodes (seconds on a CPU)."""
    run = tmp_path_factory.mktemp("toy_model")
    eps = [e for k, emb in enumerate(TOY_EMBODIMENTS) for e in pushing_episodes(10, seed=k, embodiment=emb, spec=SPEC)]
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:toys")], val_fraction=0.2, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=32, pre_steps=2, cluster_steps=1, post_steps=1),
                      run_dir=str(run), progress=False, cpu_threads=1, early_stopping_patience=0, final_eval=False)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size, cfg.optim.lr = 6, 15, 16, 3e-3
    res = train(cfg, episodes_by_source=[eps])
    return res.best_checkpoint


def _box(spacing=0.01, n=(3, 3, 2)):
    g = np.stack(np.meshgrid(*(np.arange(k) * spacing for k in n), indexing="ij"), -1).reshape(-1, 3)
    return g - g.mean(0) + [0.0, 0.0, 0.5 * spacing * n[2]]


def test_checkpoint_of_other_hands_plans_a_push_on_an_unseen_robot_hand(toy_checkpoint):
    desc = get_description("ability")  # not among the toy hands the model saw
    hand = Hand(dataclasses.replace(desc, particles=dataclasses.replace(desc.particles, count=150)))
    space = ActionSpace(hand, "push", ActionSpaceConfig(horizon=1, steps=12))
    push = space.prims[0]
    # the hand behind the box along -x as the push env places it: its front part (3 cm) 1 cm from the
    # box's face, centred on it in y, its lowest point 3 mm over the table
    X0 = hand.kinematics("cpu", "float64").particles(torch.as_tensor(push.q0[None]))[0].numpy()
    front = X0[X0[:, 0] >= X0[:, 0].max() - 0.03]
    box = _box()
    W = np.eye(4)
    W[:3, 3] = [box[:, 0].min() - 0.01 - X0[:, 0].max(), -(front[:, 1].min() + front[:, 1].max()) / 2,
                0.003 - front[:, 2].min()]
    target = BoxTarget([0.03, 0.0], 0.0, box - [0, 0, 0.01])  # the box 3 cm ahead, same yaw
    dyn = WorldModelDynamics.from_checkpoint(str(toy_checkpoint), "cpu", chunk=64)
    cost = BoxPoseCost()
    state = PlanState(object_particles=box, qpos=push.q0, wrist=W)
    stay = float(cost(torch.as_tensor(box[None]), target)[0])
    assert stay == pytest.approx(0.03, abs=1e-9)
    search = PlanSearch(1, 1, space.param_dim, CEMConfig(samples=48, iterations=3, seed=0), active=space.active)
    plan = MPC(dyn, cost, search, space, target).replan(state)  # no table: the toy data has none
    (name, params), = plan.primitives
    assert name == "Push" and push.low[0] <= params["dx"] <= push.high[0]
    # the model moves the box with the unseen hand's push: the best plan closes most of the 3 cm
    moved = plan.predicted.mean(0)[:2] - box.mean(0)[:2]
    assert moved[0] > 0.01 and plan.cost < 0.5 * stay
    # and the planned motion is the hand's FK: its hand particles start at Phi(q0, W)
    np.testing.assert_allclose(plan.motion.hand_particles[0, 0].numpy(), X0 + W[:3, 3], atol=2e-6)
