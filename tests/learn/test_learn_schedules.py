"""Training schedules and objective terms aimed at one-step accuracy: the unrolling curriculum
(loss.unroll_after), input noise annealed to zero (data.noise_anneal_end), a clean one-step term
beside the unrolled loss (loss.clean_one_step_weight) and the base's residual scale
(model.residual_scale)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.mixture import Mixture, noise_scale
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.model import ParticleWorldModel, WorldModelConfig
from crosshand.learn.train import trainer as trainer_module
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.objective import scene_losses, unrolled_loss
from support.tolerance import rounding_atol

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_noise_scale_falls_linearly_to_zero_at_the_anneal_end():
    for p in (0.0, 0.3, 1.0):
        assert noise_scale(p, 0.0) == 1.0  # no annealing: constant noise
    assert noise_scale(0.0, 0.5) == 1.0
    assert noise_scale(0.25, 0.5) == pytest.approx(0.5, abs=1e-15)
    assert noise_scale(0.1, 1.0) == pytest.approx(0.9, abs=1e-15)
    assert noise_scale(0.5, 0.5) == 0.0 and noise_scale(0.9, 0.5) == 0.0
    with pytest.raises(ConfigError, match="noise_anneal_end"):
        DataConfig(sources=[SourceConfig(path="mem")], noise_anneal_end=1.5).validate()


def test_scaled_noise_is_the_same_walk_scaled_and_the_clean_state_is_kept():
    """numpy's normal(0, s sigma) is s x normal(0, sigma) from the same generator state, so a
    window drawn with noise_scale s carries s x the offsets of scale 1; at scale 0 it is the clean
    window (bitwise: no draw is made). keep_clean returns the window without the noise."""
    eps = pushing_episodes(4, seed=6)
    cfg = DataConfig(sources=[SourceConfig(path="mem", domain="sim")], history=1, noise_std=3e-4,
                     val_fraction=0.0, rotate_z=False)
    mix = Mixture(cfg, episodes_by_source=[eps])
    row = mix.sampler.epoch(0)[3]
    full = mix.train_sample(row, keep_clean=True)
    quarter = mix.train_sample(row, noise_scale=0.25, keep_clean=True)
    clean_window = mix.train_sets[0].sample(int(row[1]), SampleOptions(history=1))
    np.testing.assert_array_equal(full.obj_pos_clean, clean_window.obj_pos)
    np.testing.assert_array_equal(full.obj_hist_clean, clean_window.obj_hist)
    off, off_q = full.obj_pos - full.obj_pos_clean, quarter.obj_pos - quarter.obj_pos_clean
    assert off.std() > 1e-4  # the noise is there (3e-4 per coordinate)
    # positions ~0.1 m in float32: the offsets are differences of such values (2 roundings)
    np.testing.assert_allclose(off_q, 0.25 * off, rtol=0, atol=rounding_atol(np.float32, 0.2, 4))
    np.testing.assert_allclose(quarter.obj_hist - quarter.obj_hist_clean, 0.25 * (full.obj_hist - full.obj_hist_clean),
                               rtol=0, atol=rounding_atol(np.float32, 0.02, 4))
    zero = mix.train_sample(row, noise_scale=0.0)
    np.testing.assert_array_equal(zero.obj_pos, clean_window.obj_pos)
    assert full.obj_pos_clean is not None and mix.train_sample(row).obj_pos_clean is None


def test_the_clean_state_turns_with_the_noisy_one():
    """Under rotate_z the clean state gets the same rigid motion as the noisy one: its particles keep
    their pairwise distances and heights, the history its lengths, and clean - noisy is the noise."""
    eps = pushing_episodes(2, seed=4)
    ws = WindowSet(eps, history=1)
    raw = ws.sample(5, SampleOptions(history=1))
    s = ws.sample(5, SampleOptions(history=1, rotate_z=True, noise_std=3e-4, keep_clean=True), np.random.default_rng(2))
    d_raw = np.linalg.norm(raw.obj_pos[:, None] - raw.obj_pos[None], axis=-1)
    d_clean = np.linalg.norm(s.obj_pos_clean[:, None] - s.obj_pos_clean[None], axis=-1)
    # float32 positions ~0.1 m through a rotation (3 products and sums) and a difference
    tol = rounding_atol(np.float32, 0.2, 8)
    np.testing.assert_allclose(d_clean, d_raw, rtol=0, atol=tol)
    np.testing.assert_allclose(s.obj_pos_clean[:, 2], raw.obj_pos[:, 2], rtol=0, atol=tol)
    np.testing.assert_allclose(np.linalg.norm(s.obj_hist_clean, axis=-1), np.linalg.norm(raw.obj_hist, axis=-1),
                               rtol=0, atol=rounding_atol(np.float32, 0.02, 8))
    noise = s.obj_pos - s.obj_pos_clean
    assert 1e-4 < noise.std() < 1e-3
    assert np.abs(s.obj_pos_clean - raw.obj_pos).max() > 1e-3  # it was rotated (not the raw frame)


def _model(**kw):
    torch.manual_seed(0)
    cfg = WorldModelConfig(radius_object=0.03, radius_hand=0.03, max_neighbors=8, n_clusters=4, hidden=32, history=1,
                           **kw)
    m = ParticleWorldModel(cfg).double()
    m.set_stats({"hand_disp_rms": 0.004, "object_disp_rms": 0.002})
    torch.nn.init.normal_(m.net.decoder[-1].weight, std=0.3)  # predictions visibly off the data
    return m


def _batch(unroll: int, noise: float):
    eps = pushing_episodes(2, seed=3)
    ws = WindowSet(eps, history=1, unroll=unroll)
    opts = SampleOptions(history=1, unroll=unroll, n_clusters=4, noise_std=noise, keep_clean=True)
    rng = np.random.default_rng(1)
    b = collate([ws.sample(i, opts, rng) for i in (5, 9, 11)])
    f64 = ("obj_pos", "hand_pos", "hand_disp", "obj_hist", "obj_next", "future_hand_disp", "future_obj",
           "obj_pos_clean", "obj_hist_clean")
    return b.replace(**{k: getattr(b, k).double() for k in f64 if getattr(b, k) is not None})


def test_one_step_only_and_the_clean_term_add_up_as_stated():
    """one_step_only: the first step's loss alone (not the unrolled mean); clean_weight c adds c x the
    one-step loss of the noise-free window, computed here by hand from obj_pos_clean."""
    m = _model()
    b = _batch(unroll=3, noise=3e-4)
    s = m.obj_disp_scale
    unrolled = unrolled_loss(m, b, s, "chamfer")
    first = scene_losses(m(b), b, s, "chamfer")[0].mean()
    one = unrolled_loss(m, b, s, "chamfer", one_step_only=True)
    assert one.item() == first.item()
    assert abs(unrolled.item() - first.item()) > 1e-3 * first.item()  # the curriculum's switch matters
    clean = b.replace(obj_pos=b.obj_pos_clean, obj_hist=b.obj_hist_clean, future_obj=None, future_hand_disp=None)
    clean_loss = scene_losses(m(clean), clean, s, "chamfer")[0].mean()
    assert abs(clean_loss.item() - first.item()) > 1e-3 * first.item()  # noise changes the one-step loss
    got = unrolled_loss(m, b, s, "chamfer", clean_weight=0.7)
    want = unrolled + 0.7 * clean_loss
    # float64, one more addition on values ~1: a few roundings
    assert abs(got.item() - want.item()) <= rounding_atol(np.float64, want.item(), 8)
    got.backward()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in m.parameters())
    with pytest.raises(ValueError, match="obj_pos_clean"):
        unrolled_loss(m, b.replace(obj_pos_clean=None), s, "chamfer", clean_weight=1.0)


def test_residual_scale_scales_the_correction_not_the_base():
    """pred = base + r s_o f: with the same weights, (pred_r - base) = r (pred_1 - base)."""
    b = _batch(unroll=1, noise=0.0)
    m1 = _model(base="constant_velocity")
    mr = _model(base="constant_velocity", residual_scale=0.25)
    mr.load_state_dict(m1.state_dict())
    s = float(m1.obj_disp_scale)
    base = b.obj_hist[:, 0] / s  # constant velocity: the last displacement, normalised
    p1, pr = m1(b), mr(b)
    assert (p1 - base).abs().max().item() > 1e-2  # the correction is not negligible
    # float64 on normalised values ~1: a handful of roundings
    torch.testing.assert_close(pr - base, 0.25 * (p1 - base), rtol=0, atol=rounding_atol(np.float64, 10.0, 8))
    with pytest.raises(ValueError, match="needs model.base"):
        WorldModelConfig(residual_scale=0.5).validate()
    with pytest.raises(ValueError, match="residual_scale must be > 0"):
        WorldModelConfig(base="constant_velocity", history=1, residual_scale=0.0).validate()


def test_the_training_loop_follows_the_curriculum_and_the_noise_schedule(tmp_path, monkeypatch):
    """Four optimiser steps (2 epochs x 2): with unroll_after 0.6 the steps at progress 0, 0.25,
    0.5 train one step, the last the unrolled loss; with noise_anneal_end 0.5 the noise of step 1
    is half that of step 0 and steps 2-3 have none (the clean state equals the input)."""
    seen = []
    real = trainer_module.unrolled_loss

    def spy(net, b, scale, *args):
        one_step_only = args[3]
        seen.append((one_step_only, (b.obj_pos - b.obj_pos_clean).double(), b.future_obj is not None))
        return real(net, b, scale, *args)

    monkeypatch.setattr(trainer_module, "unrolled_loss", spy)
    eps = pushing_episodes(8, seed=0, embodiment="ball", spec=PushingSpec(box_n=(3, 3, 2)))
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False,
                                      history=1, noise_std=4e-4, noise_anneal_end=0.5),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1, history=1),
                      run_dir=str(tmp_path / "run"), progress=False, cpu_threads=1, early_stopping_patience=0,
                      final_eval=False)
    cfg.loss.unroll, cfg.loss.unroll_after, cfg.loss.clean_one_step_weight = 2, 0.6, 1.0
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size = 2, 2, 16
    trainer_module.train(cfg, episodes_by_source=[eps])
    assert [s[0] for s in seen] == [True, True, True, False]
    assert all(s[2] for s in seen)  # the windows carry their futures throughout
    std = [float(s[1].std()) for s in seen]
    # 16 scenes x 18 particles x 3 coordinates = 864 values: the sample std's relative standard
    # error is 1/sqrt(2 x 864) = 2.4%; each std below within 4 of them (10%) of the schedule's value
    assert abs(std[0] / 4e-4 - 1) < 0.1 and abs(std[1] / 2e-4 - 1) < 0.1
    assert std[2] == 0.0 and std[3] == 0.0
    with pytest.raises(ConfigError, match="unroll_after"):
        cfg.loss.unroll_after = 1.0
        cfg.validate()
