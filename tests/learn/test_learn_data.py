"""Episodes from crosshand.core.io files, windows, the sim/real mixture, statistics and augmentation."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.learn.data import DataConfig, Mixture, MixtureSampler, SourceConfig, WindowSet, collate, load_episode, source_probabilities
from crosshand.learn.data.mixture import split_episodes
from crosshand.learn.data.stats import compute_stats
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes, write_pushing_dataset
from crosshand.learn.data.windows import SampleOptions

SMALL = PushingSpec(frames=6, box_n=(3, 3, 2))


def test_episode_round_trip_through_sim_io(tmp_path):
    paths = write_pushing_dataset(tmp_path / "sim", 1, "bar", "sim", seed=3, spec=SMALL)
    paths += write_pushing_dataset(tmp_path / "real", 1, "bar", "real", seed=3, spec=SMALL)
    sim, real = load_episode(paths[0]), load_episode(paths[1])
    assert (sim.domain, sim.embodiment, sim.task, sim.has_correspondence) == ("sim", "bar", "push", True)
    assert (real.domain, real.has_correspondence) == ("real", False)
    assert sim.schema_version == "1"
    np.testing.assert_allclose(sim.hand_disp, np.diff(sim.hand, axis=0), atol=1e-6)


def test_windows_with_history_and_rotation():
    ep = pushing_episodes(1, seed=1, spec=SMALL)[0]
    ws = WindowSet([ep], history=2)
    assert len(ws) == ep.num_frames - 1 - 2
    s = ws.sample(0, SampleOptions(history=2))
    t = 2
    np.testing.assert_allclose(s.obj_pos, ep.obj[t])
    np.testing.assert_allclose(s.obj_next, ep.obj[t + 1])
    np.testing.assert_allclose(s.hand_disp, ep.hand[t + 1] - ep.hand[t], atol=1e-6)
    np.testing.assert_allclose(s.obj_hist[:, 0], ep.obj[t] - ep.obj[t - 1])  # newest first
    np.testing.assert_allclose(s.obj_hist[:, 1], ep.obj[t - 1] - ep.obj[t - 2])
    r = ws.sample(0, SampleOptions(history=2, rotate_z=True), np.random.default_rng(0))
    # a rotation about z through the object centroid: z, distances and displacement lengths unchanged
    np.testing.assert_allclose(r.obj_pos[:, 2], s.obj_pos[:, 2], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(r.hand_disp, axis=1), np.linalg.norm(s.hand_disp, axis=1), atol=1e-6)
    np.testing.assert_allclose(r.obj_pos.mean(0), s.obj_pos.mean(0), atol=1e-6)
    d_rot = r.obj_next - r.obj_pos
    d = s.obj_next - s.obj_pos
    assert not np.allclose(r.obj_pos, s.obj_pos)
    np.testing.assert_allclose(np.linalg.norm(d_rot, axis=1), np.linalg.norm(d, axis=1), atol=1e-6)


def test_resampling_of_measured_points_is_per_sample():
    ep = pushing_episodes(1, seed=2, domain="real", spec=SMALL)[0]
    ws = WindowSet([ep])
    opts = SampleOptions(resample_points=10)
    a = ws.sample(0, opts, np.random.default_rng(1))
    b = ws.sample(0, opts, np.random.default_rng(2))
    assert a.obj_pos.shape == (10, 3) and a.obj_next.shape == (10, 3) and not a.has_corr
    assert not np.allclose(a.obj_pos, b.obj_pos)
    # drawn from the frame's own cloud
    full = {tuple(p) for p in ep.obj[0]}
    assert all(tuple(p) in full for p in a.obj_pos)


def test_cotrain_ratio_sets_proportions():
    p = source_probabilities(["sim", "sim", "real"], [1.0, 3.0, 1.0], cotrain_ratio=2.0)
    np.testing.assert_allclose(p, [2 / 3 * 0.25, 2 / 3 * 0.75, 1 / 3])
    np.testing.assert_allclose(source_probabilities(["sim", "real"], [1, 1], 0.0), [0.0, 1.0])
    np.testing.assert_allclose(source_probabilities(["sim", "real"], [1, 3], None), [0.25, 0.75])
    with pytest.raises(ConfigError, match="no source has domain 'real'"):
        source_probabilities(["sim"], [1.0], 1.0)


@pytest.mark.parametrize("ratio", [0.25, 1.0, 4.0])
def test_mixture_sampling_honours_proportions(ratio):
    sim = pushing_episodes(6, seed=0, spec=SMALL)
    real = pushing_episodes(3, seed=1, domain="real", spec=SMALL)
    cfg = DataConfig(sources=[SourceConfig(path="mem:sim", domain="sim"), SourceConfig(path="mem:real", domain="real")],
                     cotrain_ratio=ratio, val_fraction=0.0)
    mix = Mixture(cfg, episodes_by_source=[sim, real])
    n_real = len(mix.train_sets[1])
    assert mix.epoch_size == round(n_real * (1 + ratio))
    rows = np.concatenate([mix.sampler.epoch(e) for e in range(40)])
    share_sim = float(np.mean(rows[:, 0] == 0))
    assert abs(share_sim - ratio / (1 + ratio)) < 0.05 * ratio / (1 + ratio)
    # windows are drawn from their own source's range
    assert rows[rows[:, 0] == 1, 1].max() < n_real


def test_sampler_shards_partition_an_epoch():
    s = MixtureSampler([50, 30], np.array([0.5, 0.5]), epoch_size=41, seed=3)  # 20 + 21 draws in epoch 2
    full = s.epoch(2)
    shards = [s.epoch(2, rank=r, world_size=4) for r in range(4)]
    assert all(len(x) == 10 for x in shards)
    np.testing.assert_array_equal(np.concatenate(shards), np.concatenate([full[r::4][:10] for r in range(4)]))
    np.testing.assert_array_equal(s.epoch(2), full)  # a pure function of (seed, epoch)
    assert not np.array_equal(s.epoch(3), full)


def test_validation_split_is_by_episode_and_stable():
    eps = pushing_episodes(40, seed=0, spec=SMALL)
    tr, va = split_episodes(eps, 0.25, split_seed=0)
    assert {e.name for e in tr}.isdisjoint({e.name for e in va}) and len(tr) + len(va) == 40
    assert 4 <= len(va) <= 18
    # membership of an episode does not depend on which other episodes are in the source
    tr2, va2 = split_episodes(eps[::2], 0.25, split_seed=0)
    assert {e.name for e in va2} == {e.name for e in va} & {e.name for e in eps[::2]}


def test_stats_are_rms_of_displacements():
    eps = pushing_episodes(5, seed=0, spec=SMALL)
    mix = Mixture(DataConfig(sources=[SourceConfig(path="mem")], val_fraction=0.0), episodes_by_source=[eps])
    st = compute_stats(mix, n_windows=10_000)
    hd = np.concatenate([e.hand_disp.reshape(-1) for e in eps])
    od = np.concatenate([np.diff(e.obj, axis=0).reshape(-1) for e in eps])
    assert np.isclose(st["hand_disp_rms"], np.sqrt(np.mean(hd.astype(np.float64) ** 2)), rtol=1e-4)
    assert np.isclose(st["object_disp_rms"], np.sqrt(np.mean(od.astype(np.float64) ** 2)), rtol=1e-4)


def test_mixture_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="matches no episode files"):
        Mixture(DataConfig(sources=[SourceConfig(path=str(tmp_path / "nothing"))]))
    write_pushing_dataset(tmp_path / "r", 2, "ball", "real", spec=SMALL)
    with pytest.raises(ConfigError, match="tagged domain='sim'"):
        Mixture(DataConfig(sources=[SourceConfig(path=str(tmp_path / "r"), domain="sim")]))
    with pytest.raises(ConfigError, match="domain"):
        DataConfig(sources=[SourceConfig(path="x", domain="simulated")]).validate()


def test_collate_mixed_correspondence_batch():
    sim = pushing_episodes(1, seed=0, spec=SMALL)[0]
    real = pushing_episodes(1, seed=1, domain="real", spec=SMALL)[0]
    opts = SampleOptions(resample_points=7, n_clusters=3)
    rng = np.random.default_rng(0)
    b = collate([WindowSet([sim]).sample(0, opts, rng), WindowSet([real]).sample(0, opts, rng)])
    assert b.num_graphs == 2 and b.has_corr.tolist() == [True, False]
    assert b.obj_pos.shape[0] == sim.obj.shape[1] + 7 and b.next_batch.tolist().count(1) == 7
    assert int(b.obj_cluster.max()) == 2
