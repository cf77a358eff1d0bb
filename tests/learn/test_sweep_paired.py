"""Paired differences of sweep rows against the reference row, per episode (learn/sweep/paired.py), the
per-episode values a trial stores, and the backfill of older results (learn/sweep/episodes.py)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crosshand.learn.sweep.aggregate import aggregate
from crosshand.learn.sweep.episodes import backfill, check_against_means
from crosshand.learn.sweep.paired import chart_series, paired_markdown, paired_rows
from crosshand.learn.sweep.runner import result_path
from crosshand.learn.sweep.trials import write_json_atomic

ROOT = Path(__file__).resolve().parents[2]
EPS = ["e0", "e1", "e2", "e3"]
T975 = {3: 4.302652729911275, 4: 3.182446305284263}  # scipy.stats.t.ppf(0.975, n - 1) for n episodes
M = "rollout25_chamfer"


def _write(out, trial, values, episodes=EPS):
    vals = [float(v) for v in values]
    write_json_atomic(result_path(out, trial["id"]), {
        "trial": trial, "metrics": {M: {"mean": float(np.mean(vals)), "ci95": 0.0, "n": len(vals)}},
        "episode_values": {"episodes": list(episodes), "model": {M: vals}}})


def _cot(out, ratio, seed, values, episodes=EPS):
    tid = f"cot__r{'sim_only' if ratio is None else ratio}__s{seed}"
    _write(out, {"id": tid, "kind": "cotrain_ratio", "task": "dough", "seed": seed, "ratio": ratio, "group": "ratio"},
           values, episodes)


def _half(d):
    d = np.asarray(d, float)
    return T975[len(d)] * d.std(ddof=1) / math.sqrt(len(d))


def test_cotrain_differences_are_per_episode_against_ratio_0_of_the_same_seed(tmp_path):
    r0 = {0: [6.0, 6.2, 5.9, 6.4], 1: [6.1, 6.0, 6.0, 6.3]}
    r1 = {0: [6.3, 6.4, 6.0, 6.6], 1: [6.2, 6.5, 5.9, 6.5]}
    sim = {0: [7.0, 6.1, 6.9, 8.0]}  # seed 0 only: no pooled row
    for s in (0, 1):
        _cot(tmp_path, 0.0, s, r0[s])
        _cot(tmp_path, 1.0, s, r1[s])
    _cot(tmp_path, None, 0, sim[0])
    rows = paired_rows(json_results(tmp_path), "cotrain_ratio", M)
    by = {(r["row"], r["seed"]): r for r in rows}
    assert set(by) == {(1.0, 0), (1.0, 1), (1.0, "all"), ("sim_only", 0)}
    for s in (0, 1):
        d = np.subtract(r1[s], r0[s])
        assert math.isclose(by[(1.0, s)]["mean"], d.mean(), rel_tol=1e-12)
        assert math.isclose(by[(1.0, s)]["ci95"], _half(d), rel_tol=1e-9)
        assert by[(1.0, s)]["n_lower"] == int((d < 0).sum())
    pooled = (np.subtract(r1[0], r0[0]) + np.subtract(r1[1], r0[1])) / 2  # per episode, then over episodes
    assert math.isclose(by[(1.0, "all")]["mean"], pooled.mean(), rel_tol=1e-12)
    assert math.isclose(by[(1.0, "all")]["ci95"], _half(pooled), rel_tol=1e-9)
    assert by[(1.0, "all")]["n_trials"] == 2
    d = np.subtract(sim[0], r0[0])
    assert math.isclose(by[("sim_only", 0)]["mean"], d.mean(), rel_tol=1e-12)
    # the chart plots the pooled point where there is one, each seed's mean beside it, in mm
    ch = chart_series(rows)
    assert ch["labels"] == [1.0, "sim_only"] and ch["unit"] == "mm"
    np.testing.assert_allclose(ch["means"], [1e3 * pooled.mean(), 1e3 * d.mean()], rtol=1e-12)
    np.testing.assert_allclose(ch["errs"], [1e3 * _half(pooled), 1e3 * _half(d)], rtol=1e-9)
    np.testing.assert_allclose(ch["seed_means"][0], [1e3 * by[(1.0, 0)]["mean"], 1e3 * by[(1.0, 1)]["mean"]])
    assert ch["seed_means"][1] == []


def test_a_difference_hidden_by_the_spread_between_episodes_is_significant_when_paired(tmp_path):
    base = np.array([5.6, 6.4, 6.0, 6.9])  # episodes spread by ~0.6
    _cot(tmp_path, 0.0, 0, base)
    _cot(tmp_path, 2.0, 0, base + [0.2, 0.25, 0.3, 0.25])
    (row,) = paired_rows(json_results(tmp_path), "cotrain_ratio", M)
    assert row["significant"] == "yes" and row["n_lower"] == 0 and math.isclose(row["mean"], 0.25, rel_tol=1e-12)
    md = paired_markdown(json_results(tmp_path), "cotrain_ratio", [M])
    assert "| dough | 2 | 0 | 1 | 4 | +250 ± " in md and md.rstrip().endswith("(0/4) * |")


def test_the_markdown_gives_each_task_its_own_row_of_every_metric(tmp_path):
    # two co-training tasks with the same ratio and seed: their rows differ only by task, and each line of
    # the table must carry its own task's difference (a lookup by ratio and seed alone gave both one value)
    for task, d in (("dough", 0.25), ("box", -0.5)):
        for ratio, shift in ((0.0, 0.0), (1.0, d)):
            _write(tmp_path, {"id": f"cot__{task}__r{ratio}", "kind": "cotrain_ratio", "task": task, "seed": 0,
                              "ratio": ratio, "group": "ratio"}, np.array([5.6, 6.4, 6.0, 6.9]) + shift)
    md = paired_markdown(json_results(tmp_path), "cotrain_ratio", [M])
    lines = {ln.split(" | ")[0]: ln for ln in md.splitlines()[2:]}
    assert lines["| box"].startswith("| box | 1 | 0 | 1 | 4 | -500 ") and "(4/4)" in lines["| box"]
    assert lines["| dough"].startswith("| dough | 1 | 0 | 1 | 4 | +250 ") and "(0/4)" in lines["| dough"]


def test_only_episodes_every_trial_scored_are_paired_and_nonfinite_values_drop_out(tmp_path):
    _cot(tmp_path, 0.0, 0, [1.0, 2.0, 3.0, 4.0])
    _cot(tmp_path, 1.0, 0, [2.0, float("nan"), 4.0, 6.0, 9.0], episodes=EPS + ["e4"])
    (row,) = paired_rows(json_results(tmp_path), "cotrain_ratio", M)
    d = [1.0, 1.0, 2.0]  # e1 is NaN in the ratio-1 trial, e4 has no reference
    assert row["n_episodes"] == 3 and math.isclose(row["mean"], np.mean(d)) and math.isclose(row["ci95"], _half(d))


def test_an_episode_pairs_by_its_file_name_whatever_path_a_process_stored(tmp_path):
    _cot(tmp_path, 0.0, 0, [1.0, 2.0, 4.0], episodes=[f"runs/data/real/h/d/{e}.h5" for e in EPS[:3]])
    _cot(tmp_path, 1.0, 0, [2.0, 2.5, 4.0], episodes=[f"/elsewhere/runs/data/real/h/d/{e}.h5" for e in EPS[:3]])
    (row,) = paired_rows(json_results(tmp_path), "cotrain_ratio", M)
    assert row["n_episodes"] == 3 and math.isclose(row["mean"], 0.5)
    _cot(tmp_path, 2.0, 0, [1.0, 1.0], episodes=["a/x.h5", "b/x.h5"])
    with pytest.raises(ValueError, match="share a file name"):
        paired_rows(json_results(tmp_path), "cotrain_ratio", M)


def test_results_without_episode_values_give_no_paired_rows(tmp_path):
    for ratio in (0.0, 1.0):
        write_json_atomic(result_path(tmp_path, f"r{ratio}"), {
            "trial": {"id": f"r{ratio}", "kind": "cotrain_ratio", "task": "dough", "seed": 0, "ratio": ratio},
            "metrics": {M: {"mean": 1.0, "ci95": 0.1, "n": 4}}})
    agg = aggregate(tmp_path, "cotrain_ratio", M)
    assert agg["paired"] == [] and not list(tmp_path.glob("*paired*"))


def test_scaling_differences_average_the_subsets_per_episode_against_target_only(tmp_path):
    def res(group, hands, seed, values, target="a"):
        t = {"id": f"{target}-{group}-{'+'.join(hands)}-s{seed}", "kind": "embodiment_scaling", "task": "push",
             "target": target, "group": group, "x": len(hands), "train_hands": hands, "seed": seed}
        _write(tmp_path, t, values, EPS[:3])

    ref = [1.0, 2.0, 4.0]
    res("target_only", ["a"], 0, ref)
    res("others", ["b"], 0, [1.5, 2.0, 4.5])
    res("others", ["c"], 0, [1.1, 2.4, 4.1])
    res("others", ["b", "c"], 0, [0.9, 1.9, 3.6])
    res("all", ["a", "b", "c"], 0, [0.8, 2.1, 3.7])
    res("target_only", ["b"], 0, [9.0, 9.0, 9.0], target="b")  # another target: its own reference
    res("others", ["a"], 0, [8.0, 8.5, 9.5], target="b")
    agg = aggregate(tmp_path, "embodiment_scaling", M)
    by = {(r["target"], r["row"]): r for r in agg["paired"]}
    assert set(by) == {("a", "1 others"), ("a", "2 others"), ("a", "all"), ("b", "1 others")}
    one = (np.subtract([1.5, 2.0, 4.5], ref) + np.subtract([1.1, 2.4, 4.1], ref)) / 2
    assert math.isclose(by[("a", "1 others")]["mean"], one.mean()) and by[("a", "1 others")]["n_trials"] == 2
    assert math.isclose(by[("a", "1 others")]["ci95"], _half(one), rel_tol=1e-9)
    assert math.isclose(by[("a", "all")]["mean"], np.mean(np.subtract([0.8, 2.1, 3.7], ref)))
    assert math.isclose(by[("b", "1 others")]["mean"], np.mean([-1.0, -0.5, 0.5]))
    assert [r["row"] for r in agg["paired"] if r["target"] == "a"] == ["1 others", "2 others", "all"]  # by x
    assert (tmp_path / "scaling_paired.csv").is_file() and (tmp_path / "scaling_paired_push.png").stat().st_size > 0
    ch = chart_series([r for r in agg["paired"] if r["target"] == "a"])
    assert ch["unit"] == "mm" and math.isclose(ch["means"][0], 1e3 * one.mean())


def test_cotrain_aggregate_writes_the_paired_chart_and_clips_a_runaway(tmp_path):
    _cot(tmp_path, 0.0, 0, [6.0, 6.2, 5.9, 6.4])
    _cot(tmp_path, 0.5, 0, [6.1, 6.3, 5.9, 6.5])
    _cot(tmp_path, 1.0, 0, [6.2, 6.4, 6.1, 6.6])
    _cot(tmp_path, None, 0, [80.0, 85.0, 83.0, 84.0])
    agg = aggregate(tmp_path, "cotrain_ratio", M)
    assert (tmp_path / "cotrain_paired_dough.png").stat().st_size > 0
    assert str(tmp_path / "cotrain_paired_dough.png") in agg["plots"]
    assert (tmp_path / "cotrain_paired.csv").read_text().count("\n") == 4  # header + 3 rows


def test_check_against_means_names_what_does_not_reproduce():
    result = {"metrics": {"a": {"mean": 2.0}, "b": {"mean": float("nan")}},
              "baselines": {"nothing_moves": {"a": {"mean": 3.0}}}}
    values = {"model": {"a": [1.0, 3.0, float("nan")], "b": [None, None]}, "nothing_moves": {"a": [3.0, 3.0]}}
    assert check_against_means(result, values) == []
    values["nothing_moves"]["a"] = [3.0, 3.0 + 1e-4]  # a change far above float rounding
    assert check_against_means(result, values) == ["nothing_moves.a"]
    assert check_against_means(result, {"model": {"a": [2.0]}}) == ["nothing_moves.a"]  # missing values


def test_a_trial_stores_per_episode_values_and_the_backfill_reproduces_them(tmp_path):
    from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset

    spec = PushingSpec(frames=6, box_n=(3, 3, 2))
    for hand in ("ball", "bar"):
        write_pushing_dataset(tmp_path / "data", 4, hand, "sim", seed=0, spec=spec)
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "crosshand.cli", "sweep", "--config", str(ROOT / "configs/sweeps/tiny.yaml"),
           "--backend", "local", f"data_path={tmp_path / 'data'}/{{hand}}/push", f"out_dir={out}", "hands=[ball, bar]",
           f"base_config={ROOT / 'configs/learn/tiny.yaml'}",
           "base_overrides=[optim.epochs=1, optim.steps_per_epoch=1, optim.batch_size=4, cpu_threads=1]",
           "eval_horizons=[1, 2]"]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    files = sorted((out / "results").glob("*.json"))
    assert files
    stored = {f.name: json.loads(f.read_text()) for f in files}
    for r in stored.values():
        ev = r["episode_values"]
        assert ev["episodes"] == r["eval_episodes"] and set(ev) >= {"model", "nothing_moves", "follows_hand"}
        assert check_against_means(r, ev) == []
    # an older result: no per-episode values; another whose stored mean no longer matches its checkpoint
    old, bad = files[0], files[-1]
    write_json_atomic(old, {k: v for k, v in stored[old.name].items() if k != "episode_values"})
    tampered = {k: v for k, v in stored[bad.name].items() if k != "episode_values"}
    tampered["metrics"]["one_step_mse"]["mean"] *= 1.01
    write_json_atomic(bad, tampered)
    rep = backfill(out, progress=False)
    assert rep["added"] == [stored[old.name]["trial"]["id"]] and list(rep["mismatch"]) == [stored[bad.name]["trial"]["id"]]
    assert "model.one_step_mse" in rep["mismatch"][stored[bad.name]["trial"]["id"]]
    again = json.loads(old.read_text())["episode_values"]
    for pred, metrics in stored[old.name]["episode_values"].items():
        if pred == "episodes":
            assert again[pred] == metrics
            continue
        for m, vals in metrics.items():  # the same evaluation, same process settings: equal to float rounding
            np.testing.assert_allclose(np.array(again[pred][m], float), np.array(vals, float), rtol=1e-6, equal_nan=True)
    assert "episode_values" not in json.loads(bad.read_text())  # left alone


def test_backfill_refuses_a_folder_that_is_not_a_sweep(tmp_path):
    with pytest.raises(FileNotFoundError, match="sweep.yaml"):
        backfill(tmp_path, progress=False)


def json_results(out):
    from crosshand.learn.sweep.aggregate import load_results

    return load_results(out)
