"""The time estimate printed before training: its arithmetic, and that it counts every pass."""
from __future__ import annotations

import math

import pytest
import torch

from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.train import trainer
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.distributed import DistContext
from crosshand.learn.train.estimate import PassTimes, estimate_line, estimate_seconds, scale_by_frames
from crosshand.learn.train.objective import in_one_step_phase, one_step_phase_steps

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_the_estimate_adds_loading_validation_and_the_final_evaluation():
    t = PassTimes(step_s=0.5, load_s=0.125, val_batch_s=0.25, eval_s=30.0, epoch_s=0.75)
    # (0.5 + 0.125) x 100 + 0.25 x 20 + 0.75 x 4 + 30 = 100.5 s: binary fractions, exact in float64
    assert estimate_seconds(t, train_steps=100, val_batches=20, epochs=4) == 100.5
    msg, total = estimate_line(t, 100, 20, torch.device("cpu"), epochs=4)
    assert total == 100.5 and "2 min" in msg and "final evaluation 30 s" in msg and "more than an hour" not in msg
    # an evaluation that alone passes the hour warns (the step-only estimate said 1 minute here)
    msg, total = estimate_line(PassTimes(0.5, 0.0, 0.0, eval_s=3600.0), 120, 0, torch.device("cpu"))
    assert total == 3660.0 and "more than an hour" in msg
    assert "final evaluation" not in estimate_line(PassTimes(0.5, 0.0, 0.1), 10, 4, torch.device("cpu"))[0]
    assert scale_by_frames(2.0, 10, 35) == 7.0


@pytest.mark.parametrize("final_eval", [True, False])
def test_the_announced_estimate_counts_every_step_validation_batch_and_the_evaluation(final_eval, monkeypatch):
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1),
                      run_dir="unused", progress=True, cpu_threads=1, final_eval=final_eval)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size = 3, 7, 4
    cfg.eval.emd, cfg.eval.horizons = False, [2]
    eps = pushing_episodes(8, seed=1, embodiment="ball", spec=PushingSpec(box_n=(3, 3, 2)))
    seen = {}

    def capture(times, train_steps, val_batches, device, epochs, one_step_steps=0):
        seen.update(times=times, train_steps=train_steps, val_batches=val_batches, epochs=epochs,
                    one_step_steps=one_step_steps)
        return "", 0.0

    monkeypatch.setattr(trainer, "estimate_line", capture)
    monkeypatch.setattr(trainer, "_prepare_folder", lambda run, resumed: None)  # writes nothing
    run = trainer._setup(cfg, DistContext(device=torch.device("cpu")), [eps])
    assert seen["train_steps"] == 3 * 7 and seen["epochs"] == 3
    assert len(run.val_rows) > cfg.optim.batch_size  # several validation batches per epoch
    assert seen["val_batches"] == 3 * math.ceil(len(run.val_rows) / cfg.optim.batch_size)
    t = seen["times"]
    assert t.step_s > 0 and t.load_s > 0 and t.val_batch_s > 0 and t.epoch_s > 0
    assert (t.eval_s > 0) == final_eval
    assert seen["one_step_steps"] == 0 and t.one_step_s is None  # no curriculum: every step is the same step


def test_the_one_step_phase_count_is_the_loops_own_comparison_summed():
    """one_step_phase_steps (bisection) against the brute-force count of in_one_step_phase, the
    predicate the training loop applies step by step, over run lengths, fractions and resume points;
    the fractions include ones where k / total equals the fraction in float (0.3 x 10, 0.5 x 21 is
    not: 10.5) so that '<' and '<=' would differ."""
    for total in (1, 7, 10, 21, 300, 1500):
        for u in (0.0, 0.1, 0.3, 0.5, 0.6, 0.999):
            for first in (0, 1, total // 2, total - 1, total):
                brute = sum(in_one_step_phase(k, total, u) for k in range(first, total))
                assert one_step_phase_steps(first, total, u) == brute, (total, u, first)
    assert one_step_phase_steps(0, 10, 0.3) == 3  # steps 0, 1, 2: 3 / 10 == 0.3 is not below it
    assert one_step_phase_steps(0, 1500, 0.5) == 750 and one_step_phase_steps(900, 1500, 0.5) == 0


def test_the_estimate_counts_the_curriculum_steps_at_the_one_step_time():
    t = PassTimes(step_s=0.75, load_s=0.125, val_batch_s=0.25, epoch_s=0.5, one_step_s=0.25)
    # (0.75 + 0.125) x 60 unrolled + (0.25 + 0.125) x 40 one-step + 0.25 x 8 + 0.5 x 2 = 52.5 + 15 + 2 + 1
    assert estimate_seconds(t, train_steps=100, val_batches=8, epochs=2, one_step_steps=40) == 70.5
    # the unrolled step throughout (what the estimate said before) is 20 s more: 40 x (0.75 - 0.25)
    assert estimate_seconds(t, 100, 8, 2) == 90.5
    msg, total = estimate_line(t, 100, 8, torch.device("cpu"), epochs=2, one_step_steps=40)
    assert total == 70.5 and "60 unrolled steps" in msg and "40 one-step steps" in msg
    with pytest.raises(ValueError, match="one_step_s"):
        estimate_seconds(PassTimes(0.5, 0.0, 0.0), 10, 0, one_step_steps=3)
    with pytest.raises(ValueError, match="one_step_steps"):
        estimate_seconds(t, 10, 0, one_step_steps=11)


def _curriculum_config(run_dir: str) -> TrainConfig:
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1),
                      run_dir=run_dir, progress=True, cpu_threads=1, final_eval=False, early_stopping_patience=0)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size = 3, 7, 4
    cfg.loss.unroll, cfg.loss.unroll_after = 3, 0.5
    return cfg


def test_a_curriculum_run_is_estimated_with_the_steps_the_loop_runs_one_step(tmp_path, monkeypatch):
    """The estimate of a curriculum run (unroll 3, one-step loss for the first half of 21 steps)
    times a one-step step beside the unrolled one and counts exactly the steps that the training
    loop then runs on the one-step loss (11: progress 10/21 < 0.5 <= 11/21); a resume from epoch 1
    counts only the 4 of them left (steps 7-10)."""
    eps = pushing_episodes(8, seed=1, embodiment="ball", spec=PushingSpec(box_n=(3, 3, 2)))
    seen, flags = {}, []

    def capture(times, train_steps, val_batches, device, epochs, one_step_steps=0):
        seen.update(times=times, train_steps=train_steps, one_step_steps=one_step_steps)
        return "", 0.0

    real_loss = trainer._loss

    def spy(net, model, b, cfg, device, one_step_only=False):
        flags.append(one_step_only)
        return real_loss(net, model, b, cfg, device, one_step_only)

    monkeypatch.setattr(trainer, "estimate_line", capture)
    monkeypatch.setattr(trainer, "_loss", spy)
    cfg = _curriculum_config(str(tmp_path / "run"))
    timed = 6  # the estimate: warm-up + 2 timed passes of the unrolled step, then of the one-step step
    trainer.train(cfg, episodes_by_source=[eps])
    assert seen["train_steps"] == 21 and seen["one_step_steps"] == 11
    assert flags[:timed] == [False] * 3 + [True] * 3  # the one-step time is a one-step loss's
    ran = flags[timed:]
    assert len(ran) == 21 and sum(ran) == 11 and ran == [True] * 11 + [False] * 10
    t = seen["times"]
    assert t.one_step_s is not None and t.one_step_s > 0
    # without the curriculum nothing one-step is timed or counted
    flags.clear()
    cfg = _curriculum_config(str(tmp_path / "plain"))
    cfg.loss.unroll_after = 0.0
    trainer.train(cfg, episodes_by_source=[eps])
    assert seen["one_step_steps"] == 0 and seen["times"].one_step_s is None and not any(flags)
    # a resume after epoch 0 (7 steps done) estimates the 14 steps left, 4 of them one-step (7-10)
    monkeypatch.setattr(trainer, "_prepare_folder", lambda run, resumed: None)  # writes nothing
    run = trainer._setup(_curriculum_config(str(tmp_path / "unused")), DistContext(device=torch.device("cpu")), [eps])
    run.start_epoch = 1
    trainer._announce(run)
    assert seen["train_steps"] == 14 and seen["one_step_steps"] == 4
