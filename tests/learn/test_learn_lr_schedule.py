"""The learning-rate schedules of optim.lr_schedule: closed forms, the rate a run actually trains at
after each epoch (metrics.jsonl), resume along the curve, and the config errors."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.checkpoint import read_checkpoint
from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.lr_schedule import factor_at, lr_factor
from crosshand.learn.train.trainer import train
from support.tolerance import rounding_atol

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SPEC = PushingSpec(box_n=(3, 3, 2))


def test_cosine_and_linear_factors_have_their_closed_forms():
    for floor in (0.0, 0.1):
        assert lr_factor("cosine", 0, 100, floor) == 1.0
        assert lr_factor("cosine", 50, 100, floor) == pytest.approx((1 + floor) / 2, abs=1e-15)
        # cos(pi/4) = sqrt(2)/2: a quarter of the run keeps (1 + sqrt(2)/2)/2 of the span above the floor
        assert lr_factor("cosine", 25, 100, floor) == pytest.approx(floor + (1 - floor) * (2 + 2 ** 0.5) / 4, abs=1e-15)
        assert lr_factor("cosine", 100, 100, floor) == pytest.approx(floor, abs=1e-15)
        assert lr_factor("linear", 25, 100, floor) == pytest.approx(floor + (1 - floor) * 0.75, abs=1e-15)
        assert lr_factor("linear", 100, 100, floor) == floor
        assert lr_factor("linear", 130, 100, floor) == floor  # past the end: the floor, not below it
    assert factor_at("exponential", 0.5, 0.0, 3, 10, 100) == 0.125
    assert factor_at("linear", 1.0, 0.0, 3, 10, 100) == pytest.approx(0.7, abs=1e-15)
    with pytest.raises(ValueError, match="per-step"):
        lr_factor("exponential", 1, 10, 0.0)


def _cfg(run_dir, epochs, **optim) -> TrainConfig:
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1),
                      run_dir=str(run_dir), progress=False, cpu_threads=1, early_stopping_patience=0,
                      final_eval=False)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size, cfg.optim.lr = epochs, 3, 4, 2e-3
    for k, v in optim.items():
        setattr(cfg.optim, k, v)
    return cfg


def _lrs(run_dir) -> list[float]:
    return [json.loads(x)["lr"] for x in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_a_run_trains_at_the_scheduled_rate_after_every_step(tmp_path):
    """4 epochs of 3 steps, cosine to a floor of 0.1: after epoch e the rate is lr x the factor after
    3 (e + 1) of the 12 steps, ending at the floor; the default stays per epoch (lr x decay^(e+1))."""
    eps = pushing_episodes(8, seed=2, embodiment="ball", spec=SPEC)
    train(_cfg(tmp_path / "cos", 4, lr_schedule="cosine", lr_floor=0.1), episodes_by_source=[eps])
    want = [2e-3 * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 3 * (e + 1) / 12))) for e in range(4)]
    # LambdaLR multiplies the float64 base rate by the float64 factor: one rounding of ~2e-3
    np.testing.assert_allclose(_lrs(tmp_path / "cos"), want, rtol=0, atol=rounding_atol(np.float64, 2e-3, 4))
    assert _lrs(tmp_path / "cos")[-1] == pytest.approx(2e-4, rel=1e-12)
    train(_cfg(tmp_path / "exp", 3, lr_decay=0.5), episodes_by_source=[eps])
    np.testing.assert_allclose(_lrs(tmp_path / "exp"), [1e-3, 5e-4, 2.5e-4], rtol=0,
                               atol=rounding_atol(np.float64, 2e-3, 4))


def test_a_resumed_run_continues_the_curve_to_the_same_weights(tmp_path, monkeypatch):
    """A linear-schedule run of 4 epochs interrupted in epoch 2 and resumed against one trained
    straight: the same rate after every epoch and the same weights (the scheduler's step count is
    restored with the optimiser); a curve restarted on resume would train the last epochs at the
    full rate. A resume with more epochs follows the longer run's curve from the next step on."""
    from crosshand.learn.train import trainer as trainer_module
    from crosshand.learn.train.trainer import TrainingInterrupted

    eps = pushing_episodes(8, seed=3, embodiment="ball", spec=SPEC)
    straight = train(_cfg(tmp_path / "a", 4, lr_schedule="linear"), episodes_by_source=[eps])
    real = trainer_module._train_epoch

    def cut_in_epoch_2(run, epoch, bar):
        if epoch == 2:
            raise KeyboardInterrupt
        return real(run, epoch, bar)

    monkeypatch.setattr(trainer_module, "_train_epoch", cut_in_epoch_2)
    with pytest.raises(TrainingInterrupted):
        train(_cfg(tmp_path / "b", 4, lr_schedule="linear"), episodes_by_source=[eps])
    monkeypatch.setattr(trainer_module, "_train_epoch", real)
    resumed = train(_cfg(tmp_path / "b", 4, lr_schedule="linear"), episodes_by_source=[eps])
    assert resumed.resumed_from_epoch == 1
    want = [2e-3 * (1 - 3 * (e + 1) / 12) for e in range(4)]
    np.testing.assert_allclose(_lrs(tmp_path / "b"), want, rtol=0, atol=rounding_atol(np.float64, 2e-3, 4))
    np.testing.assert_allclose(_lrs(tmp_path / "a"), want, rtol=0, atol=rounding_atol(np.float64, 2e-3, 4))
    wa = read_checkpoint(straight.last_checkpoint)["state_dict"]
    wb = read_checkpoint(resumed.last_checkpoint)["state_dict"]
    # as in test_learn_train's resume test: 12 AdamW steps of ~4 float32 roundings each
    for k in wa:
        if wa[k].is_floating_point():
            atol = rounding_atol(np.float32, float(wa[k].abs().max()) + 1e-12, 48)
            torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=atol)
    # the finished run resumed with 6 epochs: the 18-step curve from step 12 on (not the old floor 0)
    train(_cfg(tmp_path / "b", 6, lr_schedule="linear"), episodes_by_source=[eps])
    np.testing.assert_allclose(_lrs(tmp_path / "b")[4:], [2e-3 * (1 - 15 / 18), 0.0], rtol=0,
                               atol=rounding_atol(np.float64, 2e-3, 4))


def test_schedule_settings_are_checked():
    for kw, msg in (({"lr_schedule": "step"}, "lr_schedule"), ({"lr_schedule": "cosine", "lr_floor": 1.5}, "lr_floor"),
                    ({"lr_schedule": "cosine", "lr_decay": 0.98}, "lr_decay=1"),
                    ({"lr_floor": 0.1}, "cosine and linear")):
        cfg = _cfg("unused", 1, **kw)
        with pytest.raises(ConfigError, match=msg):
            cfg.validate()
