"""Sweeps at CPU scale: shared training runs, fewer hand particles, frames from a later start, and the
baselines in the scaling and co-training tables."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.learn.data.episodes import Episode
from crosshand.learn.sweep.aggregate import aggregate, cotrain_table, scaling_table, wide_markdown
from crosshand.learn.sweep.config import SweepConfig
from crosshand.learn.sweep.reduce import keep_hand_points
from crosshand.learn.sweep.runner import result_path, run_trials
from crosshand.learn.sweep.trials import (check_same_sweep, enumerate_trials, run_trial, sweep_dict,
                                          trial_train_config, write_json_atomic)

HANDS = ["a", "b", "c", "d"]


def test_shared_training_trains_each_hand_set_once():
    cfg = SweepConfig(hands=HANDS, tasks=["push"], seeds=[0, 1], share_training=True, backend="local")
    trials = enumerate_trials(cfg)
    assert len(trials) == 2 * 4 * (2 ** 3 - 1 + 2)  # the trials (and results) are those of an unshared sweep
    runs = {trial_train_config(cfg, t)["run_dir"] for t in trials}
    assert len(runs) == 2 * (2 ** 4 - 1)  # one training per non-empty hand set and seed
    by_run: dict[str, set] = {}
    for t in trials:
        by_run.setdefault(trial_train_config(cfg, t)["run_dir"], set()).add((tuple(t["train_hands"]), t["seed"]))
    assert all(len(v) == 1 for v in by_run.values())  # a run is one hand set at one seed
    # the all-hands model of every target is one run; the target-only model of a is b's one-hand model
    alls = {trial_train_config(cfg, t)["run_dir"] for t in trials if t["group"] == "all" and t["seed"] == 0}
    assert len(alls) == 1
    a_only = next(t for t in trials if t["group"] == "target_only" and t["target"] == "a" and t["seed"] == 0)
    b_with_a = next(t for t in trials if t["target"] == "b" and t["train_hands"] == ["a"] and t["seed"] == 0)
    assert trial_train_config(cfg, a_only)["run_dir"] == trial_train_config(cfg, b_with_a)["run_dir"]
    unshared = SweepConfig(hands=HANDS, tasks=["push"], seeds=[0, 1])
    assert len({trial_train_config(unshared, t)["run_dir"] for t in enumerate_trials(unshared)}) == len(trials)


def test_shared_training_is_refused_on_ray_and_bad_sizes_are_refused():
    with pytest.raises(ConfigError, match="backend=local"):
        enumerate_trials(SweepConfig(hands=HANDS, share_training=True, backend="ray"))
    with pytest.raises(ConfigError, match="hand_points"):
        enumerate_trials(SweepConfig(hands=HANDS, hand_points=-1))


def test_new_keys_at_their_defaults_keep_an_old_sweep_folder(tmp_path):
    cfg = SweepConfig(hands=["a", "b"], base_config="", out_dir=str(tmp_path))
    check_same_sweep(cfg)
    ident = tmp_path / "sweep_identity.json"
    old = json.loads(ident.read_text())
    assert not {"hand_points", "eval_first_frame", "share_training"} & set(old)  # as written before they existed
    check_same_sweep(cfg)
    with pytest.raises(ConfigError, match="hand_points"):
        check_same_sweep(SweepConfig(hands=["a", "b"], base_config="", out_dir=str(tmp_path), hand_points=64))


def _episode(n_hand: int, T: int = 4, seed: int = 0) -> Episode:
    rng = np.random.default_rng(seed)
    hand = np.cumsum(rng.normal(scale=1e-3, size=(T, n_hand, 3)), axis=0)
    return Episode(hand=hand, obj=rng.normal(scale=0.01, size=(T, 5, 3)), hand_disp=np.diff(hand, axis=0),
                   domain="sim", embodiment="toy", task="push", has_correspondence=True, name=f"e{seed}")


def test_keep_hand_points_keeps_the_same_particles_in_every_frame():
    e = _episode(30)
    (r,) = keep_hand_points([e], 7)
    assert r.hand.shape == (4, 7, 3) and r.hand_disp.shape == (3, 7, 3)
    # the kept particles are particles of the episode (one index set for all frames), and the
    # displacements are still the kept particles' own: exact, the same float64 values
    idx = [int(np.flatnonzero((e.hand[0] == p).all(1))[0]) for p in r.hand[0]]
    assert len(set(idx)) == 7
    np.testing.assert_array_equal(r.hand, e.hand[:, idx])
    np.testing.assert_array_equal(r.hand_disp, np.diff(r.hand, axis=0))
    np.testing.assert_array_equal(r.obj, e.obj)
    assert keep_hand_points([e], 0)[0] is e and keep_hand_points([e], 30)[0] is e
    with pytest.raises(ValueError, match=">= 0"):
        keep_hand_points([e], -2)


def _result(tmp_path, trial: dict, model: dict, base: dict) -> None:
    write_json_atomic(result_path(tmp_path, trial["id"]),
                      {"trial": trial, "metrics": {m: {"mean": v, "ci95": 0.0, "n": 4} for m, v in model.items()},
                       "baselines": {b: {m: {"mean": v, "ci95": 0.1, "n": 4} for m, v in vals.items()}
                                     for b, vals in base.items()}})


BASE = {"nothing_moves": {"m1": 3.0, "m2": 1.0}, "constant_velocity": {"m1": 2.0, "m2": 5.0},
        "follows_hand": {"m1": 2.5, "m2": 0.5}}


def test_scaling_table_marks_rows_below_every_baseline_and_lists_the_baselines(tmp_path):
    def t(group, hands, target="a"):
        return {"id": f"{target}-{group}-{'+'.join(hands)}", "kind": "embodiment_scaling", "task": "push",
                "target": target, "group": group, "x": len(hands), "train_hands": hands}

    _result(tmp_path, t("others", ["b"]), {"m1": 1.0, "m2": 0.4}, BASE)
    _result(tmp_path, t("target_only", ["a"]), {"m1": 2.1, "m2": 0.2}, BASE)   # m1: above constant velocity
    _result(tmp_path, t("all", ["a", "b"]), {"m1": 1.5, "m2": 0.7}, BASE)       # m2: above follows the hand
    _result(tmp_path, t("target_only", ["b"], "b"), {"m1": 0.1, "m2": 0.1}, {})  # no baselines recorded
    rows = scaling_table([json.loads(f.read_text()) for f in sorted((tmp_path / "results").glob("*.json"))], "m1")
    a = [r for r in rows if r["target"] == "a"]
    assert [r["train"] for r in a] == ["target_only", "1 others", "all", "baseline: nothing moves",
                                       "baseline: constant velocity", "baseline: follows the hand"]
    assert [r["beats_baselines"] for r in a[:3]] == ["no", "yes", "yes"]
    assert [r["mean"] for r in a[3:]] == [3.0, 2.0, 2.5]
    assert [r["beats_baselines"] for r in rows if r["target"] == "b"] == [""]  # nothing to compare with
    md = wide_markdown(tmp_path, "embodiment_scaling", ["m1", "m2"])
    line = next(x for x in md.splitlines() if "| target_only |" in x and "| a |" in x)
    assert line.endswith("| 2.1 | **0.2** |")  # bold only where below all three baselines
    agg = aggregate(tmp_path, "embodiment_scaling", "m2", suffix="__m2")
    assert agg["tables"][1].endswith("scaling__m2.md") and (tmp_path / "scaling_push__m2.png").is_file()


def test_cotrain_table_lists_the_real_baselines_after_the_ratios(tmp_path):
    for ratio, v in ((0.0, 2.2), (1.0, 1.5), (None, 4.0)):
        tid = f"r{ratio}"
        _result(tmp_path, {"id": tid, "kind": "cotrain_ratio", "task": "plasticine", "seed": 0, "ratio": ratio},
                {"m1": v}, {k: {"m1": b["m1"]} for k, b in BASE.items()})
    rows = cotrain_table([json.loads(f.read_text()) for f in sorted((tmp_path / "results").glob("*.json"))], "m1")
    assert [r["ratio"] for r in rows] == [0.0, 1.0, "sim_only", "baseline: nothing moves",
                                          "baseline: constant velocity", "baseline: follows the hand"]
    assert [r["beats_baselines"] for r in rows[:3]] == ["no", "yes", "no"]
    assert (aggregate(tmp_path, "cotrain_ratio", "m1")["plots"][0]).endswith("cotrain_plasticine.png")


def test_the_pushed_out_baseline_votes_where_it_applies_and_is_left_out_where_it_does_not(tmp_path):
    # a rigid task: pushed out of the hand (m1 = 1.2) is the strongest baseline and the model (1.5) is
    # above it, so the row does not beat the baselines; on dough the same baseline is n/a (no applicable
    # episode, NaN mean) and must neither vote (NaN would make every row lose) nor get a row
    na = {"mean": float("nan"), "ci95": float("nan"), "n": 0, "nonfinite": 0, "applicable": 0}
    for task, pushed in (("push", {"mean": 1.2, "ci95": 0.1, "n": 4, "applicable": 4}), ("plasticine", na)):
        base = {k: {"m1": {"mean": b["m1"], "ci95": 0.1, "n": 4, "applicable": 4}} for k, b in BASE.items()}
        base["pushed_out"] = {"m1": pushed}
        write_json_atomic(result_path(tmp_path, f"{task}-r0"),
                          {"trial": {"id": f"{task}-r0", "kind": "cotrain_ratio", "task": task, "seed": 0, "ratio": 0.0},
                           "metrics": {"m1": {"mean": 1.5, "ci95": 0.0, "n": 4}}, "baselines": base})
    rows = cotrain_table([json.loads(f.read_text()) for f in sorted((tmp_path / "results").glob("*.json"))], "m1")
    push = [r for r in rows if r["task"] == "push"]
    dough = [r for r in rows if r["task"] == "plasticine"]
    assert push[0]["beats_baselines"] == "no" and push[-1]["ratio"] == "baseline: pushed out of the hand"
    assert dough[0]["beats_baselines"] == "yes"      # below 2.0, 2.5, 3.0; the n/a baseline not counted
    assert "baseline: pushed out of the hand" not in [r["ratio"] for r in dough]


def test_a_shared_sweep_trains_once_per_hand_set_and_evaluates_every_target(tmp_path, monkeypatch):
    import crosshand.learn.train.trainer as trainer
    from crosshand.core.paths import REPO_ROOT
    from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset

    seen: list[int] = []
    real_train = trainer.train

    def spy(cfg, episodes_by_source=None, **kw):
        seen.extend(e.hand.shape[1] for eps in episodes_by_source for e in eps)
        return real_train(cfg, episodes_by_source, **kw)

    monkeypatch.setattr(trainer, "train", spy)

    spec = PushingSpec(frames=6, box_n=(3, 3, 2))
    for hand in ("ball", "fork"):  # 24 hand particles each
        write_pushing_dataset(tmp_path / "data", 5, hand, "sim", seed=0, spec=spec)
    cfg = SweepConfig(hands=["ball", "fork"], tasks=["push"], data_path=str(tmp_path / "data" / "{hand}" / "{task}"),
                      base_config=str(REPO_ROOT / "configs/learn/tiny.yaml"), out_dir=str(tmp_path / "sw"),
                      base_overrides=["optim.epochs=1", "optim.steps_per_epoch=1", "optim.batch_size=2", "device=cpu"],
                      eval_horizons=[2], eval_first_frame=2, hand_points=5, share_training=True, backend="local")
    trials = enumerate_trials(cfg)
    rep = run_trials(trials, run_trial, sweep_dict(cfg), cfg.out_dir, backend="local")
    assert not rep.failed and len(rep.completed) == 6
    runs = sorted(p.name for p in (tmp_path / "sw" / "trials").iterdir())
    assert len(runs) == 3  # {ball}, {fork}, {ball, fork}
    res = {t["id"]: json.loads(result_path(cfg.out_dir, t["id"]).read_text()) for t in trials}
    assert all(r["eval_first_frame"] == 2 for r in res.values())
    by_run: dict[str, set] = {}
    for t in trials:
        by_run.setdefault(t["train_id"], set()).add(res[t["id"]]["checkpoint"])
    assert all(len(v) == 1 for v in by_run.values())  # every trial of a hand set scored the one checkpoint
    allrun = next(t["train_id"] for t in trials if t["group"] == "all")
    assert sorted(p.name for p in (tmp_path / "sw" / "trials" / allrun).glob("eval__*.md")) == \
        ["eval__ball.md", "eval__fork.md"]
    # every training read the reduced episodes: 5 hand particles, not 24
    assert seen and all(n == 5 for n in seen)
    # and every checkpoint says so, for the planner (plan/dynamics.checkpoint_hand_points)
    from crosshand.learn.checkpoint import read_checkpoint

    assert {read_checkpoint(r["checkpoint"])["dataset"]["hand_points"] for r in res.values()} == {5}


def test_the_gpu_device_check_applies_to_ray_trials_only(tmp_path):
    from crosshand.core.paths import REPO_ROOT
    from crosshand.learn.sweep.trials import check_trial_devices
    from crosshand.learn.sweep.config import TrialResources

    kw = dict(hands=["a", "b"], base_config=str(REPO_ROOT / "configs/learn/tiny.yaml"), base_overrides=["device=cpu"],
              resources=TrialResources(gpus=0.25))
    local = SweepConfig(backend="local", **kw)
    check_trial_devices(local, enumerate_trials(local))  # serial trials reserve no GPU: nothing sits idle
    ray = SweepConfig(backend="ray", **kw)
    with pytest.raises(ConfigError, match="device=cpu"):
        check_trial_devices(ray, enumerate_trials(ray))


def test_measured_clouds_are_subsampled_per_frame_and_simulated_ones_kept():
    from crosshand.learn.sweep.reduce import subsample_measured

    sim = _episode(6)
    rng = np.random.default_rng(3)
    T, N = 4, 50
    real = Episode(hand=sim.hand, obj=rng.normal(size=(T, N, 3)) * 0.01, hand_disp=sim.hand_disp, domain="real",
                   embodiment="human", task="plasticine", has_correspondence=False, name="dir/real-7.h5")
    s, r = subsample_measured([sim, real], 20)
    assert s is sim and r.obj.shape == (T, 20, 3)
    for t in range(T):  # every kept point is a point of that frame, none twice
        rows = {tuple(p) for p in real.obj[t]}
        assert all(tuple(p) in rows for p in r.obj[t]) and len({tuple(p) for p in r.obj[t]}) == 20
    again = subsample_measured([real], 20)[0]
    np.testing.assert_array_equal(again.obj, r.obj)  # the same draw on every call
    still = dataclasses.replace(real, obj=np.repeat(real.obj[:1], T, axis=0))  # one cloud in every frame
    drawn = subsample_measured([still], 20)[0].obj
    assert not all(np.array_equal(drawn[0], drawn[t]) for t in range(1, T))  # a new draw per frame
    assert subsample_measured([real], 0)[0] is real and subsample_measured([real], 50)[0] is real
    with pytest.raises(ValueError, match=">= 0"):
        subsample_measured([real], -1)
