"""Planning with a model trained on reduced hands: the checkpoint records its hand_points at training
time and the planner keeps the same particles without being told; a plan config that contradicts the
record is refused; a checkpoint older than the record keeps the configured value."""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.checkpoint import load_world_model, read_checkpoint
from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.sweep.reduce import keep_hand_points
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.trainer import train
from crosshand.plan.dynamics import PlanState, WorldModelDynamics
from crosshand.plan.motion import ActionSpace, ActionSpaceConfig
from crosshand.robots.hand import Hand
from crosshand.robots.registry import get_description

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SPEC = PushingSpec(frames=6, box_n=(3, 3, 2))
KEPT = 8  # of the toy ball's 24 hand particles


def _train(run, hand_points: int) -> str:
    eps = pushing_episodes(6, seed=0, embodiment="ball", spec=SPEC)
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.34, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1),
                      run_dir=str(run), progress=False, cpu_threads=1, early_stopping_patience=0, final_eval=False)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size = 1, 2, 4
    if hand_points:
        return str(train(cfg, episodes_by_source=[keep_hand_points(eps, hand_points)],
                         hand_points=hand_points).best_checkpoint)
    return str(train(cfg, episodes_by_source=[eps]).best_checkpoint)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("hand_points")
    return {"reduced": _train(root / "reduced", KEPT), "full": _train(root / "full", 0), "root": root}


@pytest.fixture(scope="module")
def push():
    """An Ability hand of 150 particles behind a toy box, and 4 random pushes (FK particles filled)."""
    d = get_description("ability")
    hand = Hand(dataclasses.replace(d, particles=dataclasses.replace(d.particles, count=150)))
    space = ActionSpace(hand, "push", ActionSpaceConfig(horizon=1, steps=4))
    g = np.stack(np.meshgrid(*(np.arange(k) * 0.01 for k in (3, 3, 2)), indexing="ij"), -1).reshape(-1, 3)
    box = g - g.mean(0) + [0.0, 0.0, 0.01]
    W = np.eye(4)
    W[:3, 3] = [-0.12, 0.0, 0.0]
    choice, u = space.uniform(4, np.random.default_rng(0))
    motion = space.particles(space.motion(choice, u, space.prims[0].q0, W))
    return hand, space, PlanState(box, space.prims[0].q0, W), motion


def test_training_records_the_hand_points_in_every_checkpoint(checkpoints):
    for name in ("best.pt", "last.pt"):
        reduced = read_checkpoint(checkpoints["root"] / "reduced" / "checkpoints" / name)
        assert reduced["dataset"]["hand_points"] == KEPT
        assert read_checkpoint(checkpoints["root"] / "full" / "checkpoints" / name)["dataset"]["hand_points"] == 0


def test_a_reduced_checkpoint_plans_with_the_particles_training_kept_without_being_told(checkpoints, push):
    hand, space, state, motion = push
    dyn = WorldModelDynamics.from_checkpoint(checkpoints["reduced"], prune_margin=None)  # no hand_points given
    assert dyn.hand_points == KEPT
    X = motion.hand_particles  # [S, N + 1, 150, 3]
    reduced = dyn.reduced_hand(X)
    assert reduced.shape[2] == KEPT < X.shape[2]
    # each sample's kept particles are the ones keep_hand_points keeps in an episode of its frames
    for s in range(motion.samples):
        h = X[s].numpy()
        ep = Episode(hand=h, obj=np.repeat(state.object_particles[None], len(h), 0), hand_disp=np.diff(h, axis=0),
                     domain="sim", embodiment="ability", task="push", has_correspondence=True, name=f"e{s}")
        np.testing.assert_array_equal(reduced[s].numpy(), keep_hand_points([ep], KEPT)[0].hand)  # pure indexing
    # and the count matters: all 150 particles push the box otherwise than 8 do
    full = WorldModelDynamics(load_world_model(checkpoints["reduced"]), prune_margin=None, hand_points=0)
    assert float((dyn(state, motion) - full(state, motion)).abs().max()) > 1e-6


def test_the_plan_config_takes_the_checkpoint_record_when_it_names_none(checkpoints, push):
    from crosshand.plan.closed_loop import PlanRunConfig, build_mpc
    from crosshand.plan.targets import BoxTarget

    hand, space, state, motion = push
    env = SimpleNamespace(hand=hand, spec=SimpleNamespace(task="push"))  # all build_mpc reads of an env
    target = BoxTarget([0.03, 0.0], 0.0, state.object_particles)
    for path, kept in ((checkpoints["reduced"], KEPT), (checkpoints["full"], 0)):
        cfg = PlanRunConfig(dynamics=path, action=ActionSpaceConfig(horizon=1, steps=4))
        cfg.validate()
        assert cfg.hand_points is None and build_mpc(cfg, env, target).dynamics.hand_points == kept
    agreeing = PlanRunConfig(dynamics=checkpoints["reduced"], hand_points=KEPT)
    agreeing.validate()
    assert build_mpc(agreeing, env, target).dynamics.hand_points == KEPT


def test_a_contradicting_hand_points_is_refused(checkpoints, tmp_path, ti_backend):
    from crosshand.plan.closed_loop import PlanRunConfig, run

    for path, wrong in ((checkpoints["reduced"], KEPT + 1), (checkpoints["reduced"], 0), (checkpoints["full"], 64)):
        with pytest.raises(ConfigError, match=r"hand_points=\d+ but .* trained on"):
            WorldModelDynamics.from_checkpoint(path, hand_points=wrong)
    # the closed loop reads the checkpoint before it builds an env: a push env for the toy model would
    # take seconds, the refusal comes first (and the env preset below does not even exist)
    cfg = PlanRunConfig(dynamics=checkpoints["reduced"], hand_points=KEPT + 1, out=str(tmp_path / "run"))
    cfg.env = str(tmp_path / "no_such_env.yaml")
    with pytest.raises(ConfigError, match="recorded hand_points"):
        run(cfg, progress=False)


def test_a_checkpoint_older_than_the_record_keeps_the_configured_value(checkpoints, tmp_path):
    payload = read_checkpoint(checkpoints["reduced"])
    del payload["dataset"]["hand_points"]
    old = tmp_path / "old.pt"
    torch.save(payload, old)
    assert WorldModelDynamics.from_checkpoint(str(old), hand_points=5).hand_points == 5
    assert WorldModelDynamics.from_checkpoint(str(old)).hand_points == 0
