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

    def capture(times, train_steps, val_batches, device, epochs):
        seen.update(times=times, train_steps=train_steps, val_batches=val_batches, epochs=epochs)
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
