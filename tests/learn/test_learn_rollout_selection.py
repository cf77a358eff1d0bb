"""Checkpoint selection on the validation episodes' rollout error (learn/train/rollout_selection.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.checkpoint import load_world_model, read_checkpoint
from crosshand.learn.data import DataConfig, SourceConfig
from crosshand.learn.data.synthetic import PushingSpec, pushing_episodes
from crosshand.learn.evaluate import CONTACT_DISTANCE, evaluate_episodes
from crosshand.learn.model import WorldModelConfig
from crosshand.learn.train import trainer as trainer_module
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.rollout_selection import (check_rollout_selection, parse_rollout_selection,
                                                     rollout_validation)
from crosshand.learn.train.run_dir import RunPaths
from crosshand.learn.train.trainer import train
from support.tolerance import rounding_atol

SPEC = PushingSpec(box_n=(3, 3, 2))
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(run_dir, epochs=3, steps=3, history=1, **kw) -> TrainConfig:
    cfg = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem:ball")], val_fraction=0.25, rotate_z=False,
                                      history=history),
                      model=WorldModelConfig(radius_object=0.015, radius_hand=0.02, max_neighbors=8, n_clusters=2,
                                             hidden=32, pre_steps=2, cluster_steps=1, post_steps=1, history=history),
                      run_dir=str(run_dir), progress=False, cpu_threads=1, early_stopping_patience=0,
                      final_eval=False, **kw)
    cfg.optim.epochs, cfg.optim.steps_per_epoch, cfg.optim.batch_size, cfg.optim.lr = epochs, steps, 8, 3e-3
    cfg.eval.emd, cfg.eval.horizons = False, [3, 5]
    return cfg


def _metrics(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_parse_names_horizon_metric_and_domain():
    sel = parse_rollout_selection("rollout10_mse")
    assert (sel.horizon, sel.metric, sel.domain, sel.key) == (10, "mse", None, "val_rollout10_mse")
    sel = parse_rollout_selection("real_rollout3_chamfer")
    assert (sel.horizon, sel.metric, sel.domain, sel.key) == (3, "chamfer", "real", "val_real_rollout3_chamfer")
    for other in ("loss", "auto", "sim_mse_m2", "rollout0_mse", "rollout10_emd", "rollout_mse", "lab_rollout3_mse"):
        assert parse_rollout_selection(other) is None


def test_unknown_and_unscorable_selections_are_config_errors(tmp_path):
    eps = pushing_episodes(8, seed=3, embodiment="ball", spec=SPEC)
    with pytest.raises(ConfigError, match="rollout<H>"):
        train(_cfg(tmp_path / "a", select_on="rollout10_emd"), episodes_by_source=[eps])
    with pytest.raises(ConfigError, match="no real validation episodes"):
        train(_cfg(tmp_path / "b", select_on="real_rollout3_chamfer"), episodes_by_source=[eps])
    # the episodes have 12 frames: from frame 1 (history 1) at most 10 steps fit
    with pytest.raises(ConfigError, match="long enough for a 11-step"):
        train(_cfg(tmp_path / "c", select_on="rollout11_mse"), episodes_by_source=[eps])
    check_rollout_selection(parse_rollout_selection("rollout10_mse"), eps, 1, 10)  # 10 steps fit: no error


def test_value_is_the_evaluations_rollout_error(tmp_path):
    """The selection metric is the number the evaluation reports for the model (the same start
    frames, the same per-episode and over-episode means), with episodes rolled out one at a time
    (the evaluation's batches: bit-equal per episode) and several to a batch."""
    eps = pushing_episodes(10, seed=4, embodiment="ball", spec=SPEC)
    res = train(_cfg(tmp_path / "run", epochs=1, steps=4), episodes_by_source=[eps])
    model = load_world_model(res.best_checkpoint)
    ev = evaluate_episodes(model, eps, horizons=[3, 5], emd=False, contact_distance=CONTACT_DISTANCE)
    for name in ("rollout5_mse", "rollout3_chamfer"):
        sel = parse_rollout_selection(name)
        want = ev["all"]["model"][name]["mean"]
        one = rollout_validation(model, eps, sel, torch.device("cpu"), CONTACT_DISTANCE, 5, batch_episodes=1)[sel.key]
        # per episode the same float64 values; the over-episode means sum 10 of them in another order
        assert one == pytest.approx(want, rel=0, abs=rounding_atol(np.float64, want, len(eps)))
        # several episodes in one batch: the same graph per scene, but float32 sums over other batch
        # sizes may round differently; positions of ~0.1 m after 5 steps of ~10 layers with 32-wide
        # sums: <= 5 * 10 * 32 float32 roundings of the position's size, an error of the metric
        # (a squared or plain distance of ~1e-2 m) of at most that relative size
        many = rollout_validation(model, eps, sel, torch.device("cpu"), CONTACT_DISTANCE, 5, batch_episodes=4)[sel.key]
        assert many == pytest.approx(want, rel=2 * rounding_atol(np.float32, 0.1, 5 * 10 * 32) / 1e-2)


def test_a_non_finite_rollout_makes_the_value_inf():
    eps = pushing_episodes(3, seed=5, embodiment="ball", spec=SPEC)
    sel = parse_rollout_selection("rollout3_mse")

    class Stub:  # nothing moves, except that the second scene of the batch turns NaN
        cfg = WorldModelConfig(history=0, n_clusters=2)

        def eval(self):
            return self

        def rollout(self, b, disps):
            out = b.obj_pos[None].repeat(disps.shape[0], 1, 1).clone()
            out[:, b.obj_batch == 1] = float("nan")
            return out

    assert rollout_validation(Stub(), eps, sel, torch.device("cpu"), CONTACT_DISTANCE, 3)[sel.key] == float("inf")

    class Still(Stub):
        def rollout(self, b, disps):
            return b.obj_pos[None].repeat(disps.shape[0], 1, 1)

    # nothing moves: per episode the mean over its start frames of |X_s - X_{s+3}|^2
    from crosshand.learn.evaluate.episode import start_frames

    want = np.mean([np.mean([((ep.obj[s].astype(np.float64) - ep.obj[s + 3]) ** 2).sum(1).mean()
                             for s in start_frames(ep, 0, 3, CONTACT_DISTANCE).values()]) for ep in eps])
    got = rollout_validation(Still(), eps, sel, torch.device("cpu"), CONTACT_DISTANCE, 3)[sel.key]
    # float32 positions in, float64 error out: one rounding of a ~0.1 m coordinate per point
    assert got == pytest.approx(want, rel=0, abs=2 * 0.1 * rounding_atol(np.float32, 0.1, 1) * 3)


def test_selection_picks_the_epoch_with_the_lowest_rollout_error(tmp_path, monkeypatch):
    """best.pt holds the weights of the epoch whose selection value is lowest: the value scripted
    (lowest in the second of four epochs: neither the first nor the last, and not where the
    one-step loss is lowest unless it happens to be), then the real values, each the re-score of that
    epoch's kept weights."""
    eps = pushing_episodes(12, seed=6, embodiment="ball", spec=SPEC)
    scripted = iter([3.0, 1.0, 2.0, 4.0])
    monkeypatch.setattr(trainer_module, "rollout_validation",
                        lambda *a, **k: {"val_rollout5_mse": next(scripted)})
    res = train(_cfg(tmp_path / "s", epochs=4, steps=2, select_on="rollout5_mse", keep_epoch_checkpoints=True),
                episodes_by_source=[eps])
    assert res.selection == "val_rollout5_mse" and res.best_val_loss == 1.0
    rows = _metrics(tmp_path / "s")
    assert [r["val_rollout5_mse"] for r in rows] == [3.0, 1.0, 2.0, 4.0]
    assert [r["best"] for r in rows] == [True, True, False, False]
    best = read_checkpoint(res.best_checkpoint)["state_dict"]
    kept = dict(RunPaths(tmp_path / "s").epoch_checkpoints())
    assert all(torch.equal(best[k], read_checkpoint(kept[1])["state_dict"][k]) for k in best)
    assert any(not torch.equal(best[k], read_checkpoint(kept[3])["state_dict"][k]) for k in best
               if best[k].is_floating_point())
    monkeypatch.undo()

    res = train(_cfg(tmp_path / "r", epochs=3, steps=3, select_on="rollout5_mse", keep_epoch_checkpoints=True),
                episodes_by_source=[eps])
    rows = _metrics(tmp_path / "r")
    val = [e for e in eps if e.name in read_checkpoint(res.best_checkpoint)["dataset"]["val_episode_names"]]
    sel = parse_rollout_selection("rollout5_mse")
    rescored = [rollout_validation(load_world_model(p), val, sel, torch.device("cpu"), CONTACT_DISTANCE, 5)[sel.key]
                for _, p in RunPaths(tmp_path / "r").epoch_checkpoints()]
    assert [r["val_rollout5_mse"] for r in rows] == rescored  # the same code on the same weights
    best = read_checkpoint(res.best_checkpoint)["state_dict"]
    pick = dict(RunPaths(tmp_path / "r").epoch_checkpoints())[int(np.argmin(rescored))]
    assert all(torch.equal(best[k], read_checkpoint(pick)["state_dict"][k]) for k in best)


def test_rescoring_kept_epochs_gives_the_values_and_the_pick_of_a_selecting_run(tmp_path):
    """bench/selection_rescore.py on a run trained with select_on a rollout metric: the same value
    per epoch as the run's metrics lines (the same code on the same weights and validation
    episodes, read back from the checkpoint and the run's sources), so the same pick; scored epochs
    are taken from the cache on a second call."""
    from crosshand.learn.data.synthetic import write_pushing_dataset
    from support.bench_script import load_bench_script

    bench = load_bench_script("selection_rescore")
    write_pushing_dataset(tmp_path / "data", 12, "ball", seed=7, spec=SPEC)
    cfg = _cfg(tmp_path / "run", epochs=3, steps=3, select_on="rollout5_chamfer", keep_epoch_checkpoints=True)
    cfg.data.sources = [SourceConfig(path=str(tmp_path / "data" / "ball" / "push"))]
    train(cfg)
    rows = _metrics(tmp_path / "run")
    cache = tmp_path / "cache.json"
    scores = bench.score_run(tmp_path / "run", ["rollout5_chamfer"], 0, cache)
    assert scores["epochs"] == [0, 1, 2] and scores["val_episodes"] >= 2
    assert scores["rollout5_chamfer"] == [r["val_rollout5_chamfer"] for r in rows]
    assert scores["val_loss"] == [r["val_loss"] for r in rows]
    picked = min(range(3), key=lambda j: (scores["rollout5_chamfer"][j], j))
    assert picked == max(r["epoch"] for r in rows if r["best"])  # the trainer's last improvement
    data = json.loads(cache.read_text())
    data["rollout5_chamfer/1"]["value"] = -1.0  # a cached value is used as it is
    cache.write_text(json.dumps(data))
    assert bench.score_run(tmp_path / "run", ["rollout5_chamfer"], 0, cache)["rollout5_chamfer"][1] == -1.0


def test_the_rollout_selection_leaves_the_training_as_it_is(tmp_path):
    """Scoring rollouts after every epoch draws no random numbers and touches no weights: a run
    selecting on a rollout error ends with the same weights, bit for bit, as one selecting on the
    loss (so a re-score of kept epochs says what a selecting run would have picked)."""
    eps = pushing_episodes(12, seed=8, embodiment="ball", spec=SPEC)
    a = train(_cfg(tmp_path / "a", epochs=3, steps=2, select_on="loss"), episodes_by_source=[eps])
    b = train(_cfg(tmp_path / "b", epochs=3, steps=2, select_on="rollout5_mse"), episodes_by_source=[eps])
    wa, wb = read_checkpoint(a.last_checkpoint)["state_dict"], read_checkpoint(b.last_checkpoint)["state_dict"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert [r["train_loss"] for r in _metrics(tmp_path / "a")] == [r["train_loss"] for r in _metrics(tmp_path / "b")]
