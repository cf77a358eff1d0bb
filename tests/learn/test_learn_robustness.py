"""A run folder belongs to one run, bad inputs give one-line errors, nothing is changed before a run starts."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

from crosshand.core.atomic import temp_path_for
from crosshand.core.errors import ConfigError, SchemaError
from crosshand.learn.checkpoint import load_weights, read_checkpoint
from crosshand.learn.data import DataConfig, Mixture, SourceConfig
from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.model import ParticleWorldModel, WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.trainer import TrainingDiverged, train
from support.folder_bytes import folder_bytes

SPEC = PushingSpec(frames=8, box_n=(3, 3, 2))
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(run_dir, epochs=2, steps=2, sources=1, **kw) -> TrainConfig:
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path=f"mem:{i}") for i in range(sources)], val_fraction=0.25,
                                      rotate_z=False),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=16, pre_steps=1, cluster_steps=1, post_steps=1),
                      run_dir=str(run_dir), progress=False, cpu_threads=1, early_stopping_patience=0, final_eval=False, **kw)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size = epochs, steps, 4
    return cfg


def test_rerun_with_other_data_or_config_is_refused_and_changes_nothing(tmp_path):
    run = tmp_path / "run"
    first = pushing_episodes(6, seed=0, embodiment="ball", spec=SPEC)
    train(_cfg(run), episodes_by_source=[first])
    before = folder_bytes(run)
    other = pushing_episodes(6, seed=9, embodiment="ball", spec=SPEC)
    with pytest.raises(ConfigError, match="trained on other episodes"):
        train(_cfg(run, epochs=3), episodes_by_source=[other])
    with pytest.raises(ConfigError, match=r"another config \(differs in optim.lr\)"):
        cfg = _cfg(run, epochs=3)
        cfg.optim.lr = 0.1
        train(cfg, episodes_by_source=[first])
    assert folder_bytes(run) == before
    more = train(_cfg(run, epochs=3), episodes_by_source=[first])  # the same run with more epochs: a resume
    assert more.resumed_from_epoch == 1 and more.epochs_run == 3


def test_resume_false_keeps_the_old_run_until_the_new_one_starts(tmp_path):
    run = tmp_path / "run"
    eps = pushing_episodes(6, seed=0, embodiment="ball", spec=SPEC)
    train(_cfg(run), episodes_by_source=[eps])
    before = folder_bytes(run)
    cfg = _cfg(run, resume=False)
    cfg.data.sources[0].path = str(tmp_path / "nothing_here")
    with pytest.raises(ConfigError, match="matches no episode files"):
        train(cfg)
    assert folder_bytes(run) == before
    stale = temp_path_for(run / "checkpoints" / "last.pt")
    stale.write_bytes(b"")  # a writer killed mid-write (this pid is alive: change it to a dead one)
    dead = stale.with_name(stale.name.replace(f".{__import__('os').getpid()}.", ".999999999."))
    stale.rename(dead)
    fresh = train(_cfg(run, epochs=1, resume=False), episodes_by_source=[eps])
    assert fresh.resumed_from_epoch is None and fresh.epochs_run == 1 and not dead.exists()


def test_diverging_learning_rate_is_one_clear_error(tmp_path):
    cfg = _cfg(tmp_path / "run", epochs=1, steps=8)
    cfg.optim.lr, cfg.optim.grad_clip = 1e8, 0.0
    with pytest.raises(TrainingDiverged, match="lower optim.lr"):
        train(cfg, episodes_by_source=[pushing_episodes(6, seed=0, embodiment="ball", spec=SPEC)])


def test_corrupt_coordinates_are_refused_at_load():
    ep = pushing_episodes(1, seed=0, embodiment="ball", spec=SPEC)[0]
    obj = ep.obj.copy()
    obj[3, 2, 0] = 1e30
    with pytest.raises(SchemaError, match="coordinate of 1e\\+30 m"):
        Episode(hand=ep.hand, obj=obj, hand_disp=ep.hand_disp, domain="sim", embodiment="ball", task="push",
                has_correspondence=True, name="bad.h5")


def test_mixed_time_steps_warn_and_oversized_resampling_is_refused():
    a = pushing_episodes(4, seed=0, embodiment="ball", spec=SPEC)
    b = pushing_episodes(4, seed=1, embodiment="ball", spec=SPEC)
    for e in b:
        e.dt = 0.1
    cfg = DataConfig(sources=[SourceConfig(path="a"), SourceConfig(path="b")])
    with pytest.warns(UserWarning, match="different time steps dt = 0.05, 0.1 s"):
        Mixture(cfg, episodes_by_source=[a, b])
    real = pushing_episodes(4, seed=0, embodiment="ball", domain="real", spec=SPEC)  # 18 points per frame
    with pytest.raises(ConfigError, match="resample_points=50 but 4 measured episode"):
        Mixture(DataConfig(sources=[SourceConfig(path="r", domain="real")], resample_points=50), episodes_by_source=[real])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Mixture(DataConfig(sources=[SourceConfig(path="r", domain="real")], resample_points=18), episodes_by_source=[real])


def test_cotraining_selects_the_checkpoint_on_the_measured_domain(tmp_path):
    sim = pushing_episodes(6, seed=0, embodiment="ball", spec=SPEC)
    real = pushing_episodes(6, seed=1, embodiment="ball", domain="real", spec=SPEC)
    cfg = _cfg(tmp_path / "run", epochs=2, sources=2)
    cfg.data.sources[1].domain, cfg.data.cotrain_ratio = "real", 1.0
    res = train(cfg, episodes_by_source=[sim, real])
    assert res.selection == "val_real_chamfer_m"
    rows = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert res.best_val_loss == min(r["val_real_chamfer_m"] for r in rows)
    for r in rows:  # each domain in its own units, with the nothing-moves reference
        assert r["val_sim_mse_m2"] > 0 and r["val_real_chamfer_m"] > 0 and r["ref_real_chamfer_m"] > 0
        assert r["val_real_mse_m2"] is None  # measured clouds: no correspondences, no MSE


def test_weights_of_another_model_and_foreign_pickles_are_one_line_errors(tmp_path):
    small = ParticleWorldModel(WorldModelConfig(hidden=8, n_clusters=2))
    big = ParticleWorldModel(WorldModelConfig(hidden=16, n_clusters=2))
    with pytest.raises(SchemaError, match=r"another shape \(first: .* is \(8, .*\) in the file, \(16, .*\) in the model\)"):
        load_weights(big, small.state_dict(), "small.pt")
    torch.save({"format": "crosshand.world_model", "x": np.dtype("float32")}, tmp_path / "pickle.pt")
    with pytest.raises(SchemaError) as e:
        read_checkpoint(tmp_path / "pickle.pt")
    assert "weights_only=False" not in str(e.value) and "\n" not in str(e.value)
