"""Warm start (init_from): a new run begins from a checkpoint's weights; mismatches are refused."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.learn.checkpoint import read_checkpoint
from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.trainer import _setup, train
from crosshand.learn.train.warm_start import model_config_of
from crosshand.learn.train.distributed import DistContext
from support.tolerance import rounding_atol

SPEC = PushingSpec(box_n=(3, 3, 2))
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(run_dir, epochs=1, steps=3, **kw) -> TrainConfig:
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1),
                      run_dir=str(run_dir), progress=False, cpu_threads=1, early_stopping_patience=0,
                      final_eval=False, **kw)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size, cfg.optim.lr = epochs, steps, 8, 3e-3
    return cfg


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A finished run to start from, and the episodes of another dataset to fine-tune on."""
    root = tmp_path_factory.mktemp("warm")
    res = train(_cfg(root / "source"), episodes_by_source=[pushing_episodes(8, seed=1, embodiment="ball", spec=SPEC)])
    return root, res.best_checkpoint, pushing_episodes(8, seed=2, embodiment="ball", spec=SPEC)


def test_a_warm_started_run_begins_with_the_checkpoint_weights_and_statistics(source):
    root, ckpt, other = source
    cfg = _cfg(root / "setup", init_from=str(ckpt))
    run = _setup(cfg, DistContext(device=torch.device("cpu")), [other])
    want = read_checkpoint(ckpt)
    got = run.model.state_dict()
    assert set(got) == set(want["state_dict"])
    for k, v in want["state_dict"].items():  # loaded from the file: bit for bit
        assert torch.equal(got[k], v), k
    # the normalisation of the checkpoint, not of the new data (which has other statistics)
    assert run.model.stats() == want["stats"]
    fresh = _setup(_cfg(root / "fresh"), DistContext(device=torch.device("cpu")), [other])
    assert fresh.model.stats() != want["stats"]
    assert any(not torch.equal(fresh.model.state_dict()[k], v) for k, v in want["state_dict"].items())
    # a fine-tune: the optimiser and schedule start afresh
    assert run.start_epoch == 0 and not run.opt.state


def test_warm_start_refuses_another_architecture_before_touching_the_folder(source):
    root, ckpt, other = source
    cfg = _cfg(root / "mismatch", init_from=str(ckpt))
    cfg.model = dataclasses.replace(cfg.model, hidden=32, base="follows_hand")
    with pytest.raises(ConfigError) as e:
        train(cfg, episodes_by_source=[other])
    msg = str(e.value)
    assert "\n" not in msg and "model.hidden (16 in the checkpoint, 32 here)" in msg and "model.base" in msg
    assert not (root / "mismatch").exists()
    cfg.model = model_config_of(str(ckpt))  # the fix the message asks for: the checkpoint's model keys
    assert cfg.model == _cfg(root).model
    with pytest.raises(SchemaError, match="not found"):
        train(_cfg(root / "missing", init_from=str(root / "nope.pt")), episodes_by_source=[other])


def test_a_warm_started_run_resumes_from_its_own_checkpoint(source):
    """Killed after one epoch and re-run with more epochs: the resume continues from the run's own
    last.pt (not from init_from again) and ends where an uninterrupted warm-started run ends."""
    root, ckpt, other = source
    straight = train(_cfg(root / "straight", epochs=2, init_from=str(ckpt)), episodes_by_source=[other])
    first = train(_cfg(root / "cut", epochs=1, init_from=str(ckpt)), episodes_by_source=[other])
    after_one = read_checkpoint(first.last_checkpoint)["state_dict"]
    resumed = train(_cfg(root / "cut", epochs=2, init_from=str(ckpt)), episodes_by_source=[other])
    assert resumed.resumed_from_epoch == 0
    wa = read_checkpoint(straight.last_checkpoint)["state_dict"]
    wb = read_checkpoint(resumed.last_checkpoint)["state_dict"]
    # the same batches from the same restored state; the processes need not order float32 operations
    # alike: each of the 6 AdamW steps is ~4 roundings of values of the weights' size (n_ops = 24)
    for k in wa:
        if wa[k].is_floating_point():
            torch.testing.assert_close(wa[k], wb[k], rtol=0,
                                       atol=rounding_atol(np.float32, float(wa[k].abs().max()) + 1e-12, 24))
    # a resume that restarted from init_from would hold one epoch of training, not two
    far = max(float((wa[k] - after_one[k]).abs().max()) for k in wa if wa[k].is_floating_point())
    assert far > 100 * rounding_atol(np.float32, 1.0, 24)
    summary = json.loads((root / "cut" / "summary.json").read_text())
    assert summary["init_from"]["path"] == str(ckpt) and summary["init_from"]["stats"] == read_checkpoint(ckpt)["stats"]
    # another init_from is another run: refused like any other config change
    with pytest.raises(ConfigError, match="init_from"):
        train(_cfg(root / "cut", epochs=3, init_from=str(root / "straight" / "checkpoints" / "best.pt")),
              episodes_by_source=[other])


def test_the_warm_start_check_names_keys_missing_from_old_checkpoints_as_defaults():
    from crosshand.learn.train.warm_start import model_config_differences

    cfg = WorldModelConfig(hidden=16)
    old = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "prior_inputs"}  # written before the key
    assert model_config_differences(old, cfg) == []
    assert model_config_differences({**old, "radius_object": 0.05}, cfg) == [
        "model.radius_object (0.05 in the checkpoint, 0.03 here)"]
