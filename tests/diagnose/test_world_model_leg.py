"""The world-model leg: the three-way comparison's arithmetic and reading, a world model's rollout
from measured hand motion, and the regenerated simulated episodes (no simulator compiled)."""
import numpy as np
import pytest

from crosshand.diagnose import world_model as W
from crosshand.diagnose.measured import Measurement

SP, OFF, SIGMA = 0.005, 0.0045, 5e-4


def _block(shift=0.0):
    g = np.arange(0.0025, 0.02, SP)
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + np.array([shift, 0.0, 0.0])


def _measurement(T=4, seed=0):
    """A measured block at rest: the top of its surface (the union of balls of radius OFF about the
    particles, what the diagnosis predicts) seen with noise SIGMA, the hand far above."""
    rng = np.random.default_rng(seed)
    x = _block()
    up = x[x[:, 2] == x[:, 2].max()]
    clouds = []
    for _ in range(T):
        xy = rng.uniform(0.003, 0.017, (150, 2))
        d2 = np.sum((xy[:, None] - up[None, :, :2]) ** 2, axis=-1)
        z = np.max(up[None, :, 2] + np.sqrt(np.maximum(OFF ** 2 - d2, 0.0)) - 1e3 * (d2 > OFF ** 2), axis=1)
        clouds.append(np.column_stack([xy, z + rng.normal(0, SIGMA, len(xy))]))
    hand = np.tile(np.array([[0.01, 0.01, 0.2]]), (T, 6, 1)) + 1e-3 * np.arange(6)[None, :, None]
    return Measurement("m", 0.02, np.stack(clouds), np.ones((T, 150), bool), hand, np.zeros(6, np.int32), ["h"],
                       False, {}, np.zeros((0, 3)))


def test_three_way_tells_a_learning_error_from_missing_physics():
    m = _measurement()
    right = np.stack([_block()] * 4)
    sunk = right - np.array([0.0, 0.0, 0.004])            # 8 floors too low: wrong
    # the simulator right, the world model wrong: a learning error
    tw = W.three_way_from_predictions([m], [right], [sunk], SIGMA, SP, OFF)
    # the right prediction leaves the sensor noise: loss ~1 floor^2 (Huber at 3 floors trims
    # nothing of a Gaussian worth counting); the sunk one ~(8 floors)^2, Huber-trimmed to ~2 x 3 x 8
    assert tw.simulator_loss[0] == pytest.approx(1.0, rel=0.25)
    assert tw.world_model_loss[0] > 20.0
    assert tw.world_model_vs_simulator[0] == pytest.approx(8.0, rel=1e-6)   # 4 mm / 0.5 mm, every particle
    assert tw.verdict.startswith("learning error")
    # both wrong alike: missing physics
    tw = W.three_way_from_predictions([m], [sunk], [sunk + 1e-5], SIGMA, SP, OFF)
    assert tw.verdict.startswith("missing physics"), tw.verdict
    # both right
    assert W.three_way_from_predictions([m], [right], [right], SIGMA, SP, OFF).verdict.startswith("both within")
    with pytest.raises(ValueError, match="differ in shape"):
        W.three_way_from_predictions([m], [right], [right[:, :10]], SIGMA, SP, OFF)


def test_world_model_rollout_starts_at_the_initial_particles_and_follows_the_hand_steps():
    import torch

    from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig

    torch.manual_seed(0)
    wm = ParticleWorldModel(WorldModelConfig(hidden=8, n_clusters=2)).eval()
    m = _measurement(T=5)
    x0 = _block()
    out = W.world_model_rollout(wm, x0, m.hand)
    assert out.shape == (5, len(x0), 3)
    assert np.array_equal(out[0], x0)
    # the same call through the model's own batched rollout (float32 both ways): equal to its rounding
    import torch as t

    ref = wm.rollout_samples(t.as_tensor(x0, dtype=t.float32), t.as_tensor(m.hand[0], dtype=t.float32),
                             t.as_tensor(m.hand[1:] - m.hand[:-1], dtype=t.float32)[None])[0].double().numpy()
    np.testing.assert_allclose(out[1:], ref, rtol=0, atol=1e-6)


def test_regenerated_episode_round_trips_through_the_schema(tmp_path):
    from crosshand.core.io import read_episode, write_episode

    m = _measurement(T=4)
    x = np.stack([_block(0.001 * t) for t in range(4)])
    ep = W.simulated_episode(m, x, {"floor.friction": 0.4, "gravity.direction": (0.0, 0.01, -1.0)})
    write_episode(tmp_path / "e.h5", ep)
    back = read_episode(tmp_path / "e.h5")
    assert back.meta.domain == "sim" and back.meta.has_correspondence
    assert np.array_equal(back.object_particles, x.astype(np.float32))
    assert np.array_equal(back.hand_particles, m.hand.astype(np.float32))
    with pytest.raises(ValueError, match="predicted frames"):
        W.simulated_episode(m, x[:3], {})
