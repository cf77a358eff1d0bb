"""World-model dynamics: S samples as one batch equal one-at-a-time rollouts; pruning far hand
particles changes nothing; the simulator's state tiling."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from crosshand.learn.model.batch import ParticleBatch
from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig
from crosshand.plan.dynamics import PlanState, WorldModelDynamics
from crosshand.plan.motion import ActionSpace, ActionSpaceConfig
from crosshand.robots.hand import Hand
from crosshand.robots.registry import get_description

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    model = ParticleWorldModel(WorldModelConfig(radius_object=0.012, radius_hand=0.015, max_neighbors=8, n_clusters=2,
                                                hidden=16, pre_steps=1, cluster_steps=1, post_steps=1))
    model.set_stats({"hand_disp_rms": 2e-3, "object_disp_rms": 1e-3})
    d = get_description("ability")
    hand = Hand(dataclasses.replace(d, particles=dataclasses.replace(d.particles, count=120)))
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=1, steps=4))
    rng = np.random.default_rng(0)
    obj = np.concatenate([rng.uniform(0.06, 0.12, (60, 1)), rng.uniform(-0.03, 0.03, (60, 1)),
                          rng.uniform(0.0, 0.02, (60, 1))], 1)
    W = np.eye(4)
    W[2, 3] = 0.05  # the fingers over the object, low enough that presses and pinches reach it
    choice, u = space.uniform(6, rng)
    motion = space.particles(space.motion(choice, u, hand.rest_q, W))
    return model, PlanState(obj, hand.rest_q, W), motion


def _one(model, state, motion, s):
    """Sample s rolled out alone, straight through the model's own API (no pruning)."""
    from crosshand.learn.model.clusters import clusters_torch

    obj = torch.as_tensor(state.object_particles, dtype=torch.float32)
    hand = motion.hand_particles[s]
    b = ParticleBatch(obj_pos=obj, obj_batch=torch.zeros(len(obj), dtype=torch.long), hand_pos=hand[0],
                      hand_disp=torch.zeros_like(hand[0]), hand_batch=torch.zeros(len(hand[0]), dtype=torch.long),
                      num_graphs=1, obj_cluster=clusters_torch(obj, torch.zeros(len(obj), dtype=torch.long), 1, 2))
    return model.rollout(b, hand[1:] - hand[:-1])[-1]


def test_batched_samples_equal_one_at_a_time(setup):
    # the same arithmetic per scene; only the order of float32 sums over a receiver's relations may
    # differ between a 1-scene and a 6-scene graph: ~1e-7 relative per step on mm-scale outputs
    model, state, motion = setup
    pred = WorldModelDynamics(model, chunk=4, prune_margin=None)(state, motion)  # 2 chunks
    moved = 0
    for s in range(motion.samples):
        one = _one(model, state, motion, s)
        np.testing.assert_allclose(pred[s].numpy(), one.numpy(), atol=1e-7)
        moved += float((one - torch.as_tensor(state.object_particles, dtype=torch.float32)).abs().max()) > 1e-5
    assert moved >= 1  # some sample's hand reaches the object: the comparison is not of unmoved objects


def test_pruning_far_hand_particles_changes_nothing(setup):
    model, state, motion = setup
    full = WorldModelDynamics(model, prune_margin=None)
    pruned = WorldModelDynamics(model, prune_margin=0.03)
    keep = pruned.kept_hand_particles(torch.as_tensor(state.object_particles, dtype=torch.float32),
                                      motion.hand_particles)
    assert 0 < int(keep.sum()) < keep.numel()  # something is pruned, something kept
    np.testing.assert_allclose(pruned(state, motion).numpy(), full(state, motion).numpy(), atol=1e-7)


def test_tiled_state_repeats_one_scene():
    from crosshand.plan.dynamics import tile_state
    from crosshand.sim.envs.base import EnvState, RigidBodyState

    B = 3
    st = EnvState(task="push", step=4, time=0.2, articulation=["a0", "a1", "a2"],  # opaque per-scene entries
                  target_qpos=np.arange(B * 2.0).reshape(B, 2), target_wrist=np.arange(B * 7.0).reshape(B, 7),
                  contact=np.eye(B, 4, dtype=bool), object_points=np.zeros((5, 3)),
                  params={"box.mass": np.array([0.1, 0.2, 0.3])},
                  box=RigidBodyState(np.arange(B * 7.0).reshape(B, 7), np.zeros((B, 3)), np.ones((B, 3))),
                  seeds=np.array([7, 8, 9]))
    t = tile_state(st, 1, 4)
    assert t.articulation == ["a1"] * 4 and t.step == 4
    np.testing.assert_array_equal(t.target_qpos, np.tile(st.target_qpos[1], (4, 1)))
    np.testing.assert_array_equal(t.box.pose, np.tile(st.box.pose[1], (4, 1)))
    np.testing.assert_array_equal(t.params["box.mass"], [0.2] * 4)
    np.testing.assert_array_equal(t.seeds, [8] * 4)
    np.testing.assert_array_equal(t.object_points, st.object_points)  # push: box-frame points, shared


@pytest.mark.gpu
def test_replan_on_cuda_stays_on_the_device_and_matches_the_cpu(setup):
    """What `bench/plan.py latency --device cuda` runs: FK particles, the model rollout and the
    costs on the GPU. Tolerance 1e-5 m on mm-scale displacements: float32 on both sides, but the
    GPU finds neighbours with the dense back end and sums relations in another order (~1e-7
    relative per op); a neighbour at the radius can flip, which moves one particle by a fraction
    of its step, well under 1e-5 m for these few-step rollouts."""
    import copy

    from crosshand.plan.cem import CEMConfig, PlanSearch
    from crosshand.plan.costs import ChamferCost, TablePenalty
    from crosshand.plan.mpc import MPC

    model, state, motion = setup
    d = get_description("ability")
    hand = Hand(dataclasses.replace(d, particles=dataclasses.replace(d.particles, count=120)))
    space = ActionSpace(hand, "plasticine", ActionSpaceConfig(horizon=1, steps=4), device="cuda")
    gpu_motion = space.particles(space.motion(motion.choice, space.to_unit(motion.choice, motion.params),
                                              state.qpos, state.wrist))
    assert gpu_motion.hand_particles.is_cuda
    np.testing.assert_allclose(gpu_motion.hand_particles.cpu().numpy(), motion.hand_particles.numpy(), atol=1e-6)
    dyn = WorldModelDynamics(copy.deepcopy(model), "cuda", prune_margin=0.03)
    pred = dyn(state, gpu_motion)
    assert pred.is_cuda
    cpu = WorldModelDynamics(model, prune_margin=0.03)(state, motion)
    np.testing.assert_allclose(pred.cpu().numpy(), cpu.numpy(), atol=1e-5)
    target = state.object_particles + np.array([0.0, 0.0, -0.002])
    mpc = MPC(dyn, ChamferCost(), PlanSearch(len(space.names), 1, space.param_dim, CEMConfig(samples=8, iterations=2),
                                             space.active), space, target, [TablePenalty()])
    plan = mpc.replan(state)
    assert np.isfinite(plan.cost) and plan.motion.hand_particles.is_cuda and plan.predicted.shape == (60, 3)


def test_hand_points_keep_the_particles_a_reduced_training_episode_keeps(setup):
    # planning with hand_points = n must feed the model the hand particles that
    # learn/sweep/reduce.keep_hand_points leaves in an episode of the same frames (the training side)
    from crosshand.core.errors import ConfigError
    from crosshand.learn.data.episodes import Episode
    from crosshand.learn.sweep.reduce import keep_hand_points

    model, state, motion = setup
    n = 40
    s = 2
    hand = motion.hand_particles[s].numpy()  # [N + 1, Ne, 3]
    ep = Episode(hand=hand, obj=np.repeat(state.object_particles[None], len(hand), 0), hand_disp=np.diff(hand, axis=0),
                 domain="sim", embodiment="ability", task="plasticine", has_correspondence=True, name="e")
    kept = keep_hand_points([ep], n)[0].hand
    assert kept.shape[1] == n < hand.shape[1]
    one = dataclasses.replace(motion.select([s]), hand_particles=torch.as_tensor(kept)[None])
    full = WorldModelDynamics(model, prune_margin=None)
    reduced = WorldModelDynamics(model, prune_margin=None, hand_points=n)
    # the same graph both ways (identical particles, one scene): equal to float32 rounding of the same sums
    np.testing.assert_allclose(reduced(state, motion.select([s])).numpy(), full(state, one).numpy(), atol=1e-7)
    # and the reduction changes the prediction (fewer hand relations), so the comparison above tests something
    assert float((reduced(state, motion) - full(state, motion)).abs().max()) > 1e-6
    with pytest.raises(ConfigError, match="hand_points"):
        WorldModelDynamics(model, hand_points=-1)
