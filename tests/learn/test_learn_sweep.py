"""Sweeps: trial enumeration, skipping finished trials after a kill, failures, Ray, aggregation."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from crosshand.learn.sweep.aggregate import aggregate
from crosshand.learn.sweep.config import SweepConfig
from crosshand.learn.sweep.runner import result_path, run_trials
from crosshand.learn.sweep.trials import enumerate_trials, trial_train_config, write_json_atomic
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT
HANDS = ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm"]


def test_embodiment_scaling_enumerates_every_subset():
    trials = enumerate_trials(SweepConfig(hands=HANDS, tasks=["push", "plasticine"]))
    assert len(trials) == 2 * 6 * (2 ** 5 - 1 + 2)
    for target in HANDS:
        mine = [t for t in trials if t["target"] == target and t["task"] == "push"]
        others = [t for t in mine if t["group"] == "others"]
        for x in range(1, 6):
            subsets = {tuple(t["train_hands"]) for t in others if t["x"] == x}
            assert len(subsets) == math.comb(5, x)
            assert all(target not in s for s in subsets)
        assert [t["train_hands"] for t in mine if t["group"] == "target_only"] == [[target]]
        assert [sorted(t["train_hands"]) for t in mine if t["group"] == "all"] == [sorted(HANDS)]
        assert {t["eval"]["path"] for t in mine} == {f"runs/data/sim/{target}/push"}
    assert len({t["id"] for t in trials}) == len(trials)


def test_cotrain_trials_set_the_ratio(tmp_path):
    cfg = SweepConfig(kind="cotrain_ratio", tasks=["plasticine"], ratios=[0.0, 1.0, 4.0], base_config="",
                      out_dir=str(tmp_path))
    trials = enumerate_trials(cfg)
    assert [t["ratio"] for t in trials] == [0.0, 1.0, 4.0, None]
    real_only = trial_train_config(cfg, trials[0])["data"]
    assert [s["domain"] for s in real_only["sources"]] == ["real"] and real_only["cotrain_ratio"] == 0.0
    mixed = trial_train_config(cfg, trials[2])["data"]
    assert sorted(s["domain"] for s in mixed["sources"]) == ["real", "sim"] and mixed["cotrain_ratio"] == 4.0
    assert trial_train_config(cfg, trials[3])["data"]["cotrain_ratio"] is None
    assert {t["eval"]["domain"] for t in trials} == {"real"}


def test_failed_trial_is_reported_and_the_sweep_goes_on(tmp_path):
    trials = [{"id": f"t{i}"} for i in range(4)]

    def fn(trial, sweep):
        if trial["id"] == "t1":
            raise RuntimeError("diverged")
        return {"trial": trial, "value": int(trial["id"][1])}

    rep = run_trials(trials, fn, {}, tmp_path, backend="local")
    assert sorted(rep.completed) == ["t0", "t2", "t3"] and list(rep.failed) == ["t1"]
    assert "diverged" in json.loads((tmp_path / "failed" / "t1.json").read_text())["traceback"]
    rep2 = run_trials(trials, lambda t, s: {"trial": t}, {}, tmp_path, backend="local")
    assert rep2.completed == ["t1"] and sorted(rep2.skipped) == ["t0", "t2", "t3"]
    assert not (tmp_path / "failed" / "t1.json").exists()


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance for this module's Ray tests (starting one costs 15-20 s on 2 cores):
    2 CPUs and 4 fake GPUs. run_trials uses an instance already initialised as it is and leaves it
    running, so each test's trials run on it; it ends with the module."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, num_gpus=4, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_backend_runs_trials_and_reports_failures(tmp_path, ray_instance):
    def fn(trial, sweep):
        if trial["id"] == "bad":
            raise ValueError("bad trial")
        return {"trial": trial, "pid": os.getpid(), "factor": sweep["factor"] * 2}

    rep = run_trials([{"id": "a"}, {"id": "bad"}, {"id": "c"}], fn, {"factor": 3}, tmp_path, backend="ray",
                     cpus_per_trial=1)
    assert sorted(rep.completed) == ["a", "c"] and "bad trial" in rep.failed["bad"]
    res = json.loads(result_path(tmp_path, "a").read_text())
    assert res["factor"] == 6 and res["pid"] != os.getpid()  # ran in a Ray worker process
    assert ray_instance.is_initialized()  # an instance it did not start is left running


# one trial per GPU through Ray resources, on fake GPUs
def test_ray_places_trials_on_distinct_fake_gpus(tmp_path, ray_instance):
    def _barrier_trial(trial: dict, sweep: dict) -> dict:
        """Waits until all trials of its batch have started: they can only finish if Ray runs them at once.
        (Nested: Ray workers cannot import this test module; cloudpickle ships the function by value.)"""
        d = Path(sweep["barrier"])
        d.mkdir(parents=True, exist_ok=True)
        (d / trial["id"]).touch()
        deadline = time.time() + 90
        while len(list(d.iterdir())) < sweep["n"]:
            if time.time() > deadline:
                raise TimeoutError(f"only {len(list(d.iterdir()))} of {sweep['n']} trials ran at once")
            time.sleep(0.05)
        return {"trial": trial}

    def placements(out: Path, trials: list[dict]) -> list[dict]:
        return [json.loads(result_path(out, t["id"]).read_text())["placement"] for t in trials]

    whole = [{"id": f"w{i}"} for i in range(4)]
    half = [{"id": f"h{i}"} for i in range(8)]
    rep = run_trials(whole, _barrier_trial, {"barrier": str(tmp_path / "b1"), "n": 4}, tmp_path / "whole",
                     cpus_per_trial=0.5, gpus_per_trial=1)
    assert sorted(rep.completed) == [t["id"] for t in whole], rep.failed
    rep = run_trials(half, _barrier_trial, {"barrier": str(tmp_path / "b2"), "n": 8}, tmp_path / "half",
                     cpus_per_trial=0.25, gpus_per_trial=0.5)
    assert sorted(rep.completed) == [t["id"] for t in half], rep.failed
    with pytest.raises(ValueError, match="has 4"):
        run_trials([{"id": "big"}], _barrier_trial, {}, tmp_path / "big", gpus_per_trial=5)
    pw = placements(tmp_path / "whole", whole)
    # four trials at once on four GPUs: each got one GPU of its own, and CUDA sees only that one
    assert sorted(g for p in pw for g in p["gpu_ids"]) == ["0", "1", "2", "3"]
    assert all(len(p["gpu_ids"]) == 1 and p["cuda_visible_devices"] == p["gpu_ids"][0] for p in pw)
    assert len({p["pid"] for p in pw}) == 4 and all(p["pid"] != os.getpid() for p in pw)
    # eight half-GPU trials at once: two per GPU
    ph = placements(tmp_path / "half", half)
    assert all(len(p["gpu_ids"]) == 1 for p in ph)
    assert Counter(p["gpu_ids"][0] for p in ph) == {"0": 2, "1": 2, "2": 2, "3": 2}


def test_scaling_table_means_over_subsets(tmp_path):
    def res(group, hands, value):
        t = {"id": f"{group}-{'+'.join(hands)}", "kind": "embodiment_scaling", "task": "push", "target": "a",
             "group": group, "x": len(hands), "train_hands": hands}
        write_json_atomic(result_path(tmp_path, t["id"]), {"trial": t, "metrics": {"one_step_mse": {"mean": value, "ci95": 0.0, "n": 5}}})

    res("others", ["b"], 4.0)
    res("others", ["c"], 2.0)
    res("others", ["b", "c"], 1.0)
    res("target_only", ["a"], 3.0)
    res("all", ["a", "b", "c"], 0.5)
    agg = aggregate(tmp_path, "embodiment_scaling", "one_step_mse")
    rows = {r["train"]: r for r in agg["rows"]}
    assert rows["1 others"]["mean"] == 3.0 and rows["1 others"]["n_trials"] == 2
    assert np.isclose(rows["1 others"]["ci95"], 12.706204736174694 * np.std([4.0, 2.0], ddof=1) / np.sqrt(2))
    assert rows["2 others"]["mean"] == 1.0 and rows["target_only"]["mean"] == 3.0 and rows["all"]["x"] == 3
    assert (tmp_path / "scaling.csv").read_text().count("\n") == 5 and (tmp_path / "scaling_push.png").is_file()


def test_killed_sweep_resumes_and_skips_finished_trials(tmp_path):
    from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset

    spec = PushingSpec(frames=6, box_n=(3, 3, 2))
    for hand in ("ball", "bar", "fork"):
        write_pushing_dataset(tmp_path / "data", 4, hand, "sim", seed=0, spec=spec)
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "crosshand.cli", "sweep", "--config", str(ROOT / "configs/sweeps/tiny.yaml"),
           "--backend", "local", f"data_path={tmp_path / 'data'}/{{hand}}/push", f"out_dir={out}",
           f"base_config={ROOT / 'configs/learn/tiny.yaml'}", "base_overrides=[optim.epochs=1, optim.steps_per_epoch=1, optim.batch_size=4]", "eval_horizons=[1]"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    results = out / "results"
    deadline = time.time() + 180
    while time.time() < deadline and p.poll() is None:
        if results.is_dir() and len(list(results.glob("*.json"))) >= 2:
            break
        time.sleep(0.1)
    assert p.poll() is None, "the sweep finished before it could be killed"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    first = {f.name: f.read_bytes() for f in results.glob("*.json")}
    assert 2 <= len(first) < 5
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{5 - len(first)} trials run, {len(first)} skipped" in again.stdout
    assert {f.name: f.read_bytes() for f in results.glob("*.json") if f.name in first} == first  # untouched
    assert len(list(results.glob("*.json"))) == 5
    table = (out / "scaling.md").read_text()
    assert "target_only" in table and "all" in table and (out / "scaling_push.png").is_file()


def test_hand_uids_map_to_the_generators_folders_and_cannot_escape(tmp_path):
    from crosshand.core.errors import ConfigError

    trials = enumerate_trials(SweepConfig(hands=["procedural/7", "ability"], tasks=["push"], data_path="d/{hand}/{task}"))
    assert {t["eval"]["path"] for t in trials} == {"d/procedural_7/push", "d/ability/push"}
    assert all("/" not in t["id"] for t in trials)
    with pytest.raises(ConfigError, match="'..'"):
        enumerate_trials(SweepConfig(hands=["../../etc", "ability"], tasks=["push"]))


def test_a_changed_sweep_into_the_same_folder_is_refused(tmp_path):
    from crosshand.core.errors import ConfigError
    from crosshand.learn.sweep.trials import check_same_sweep

    base = tmp_path / "base.yaml"
    base.write_text("optim: {epochs: 2}\n")
    cfg = SweepConfig(hands=["a", "b"], base_config=str(base), out_dir=str(tmp_path / "sw"))
    check_same_sweep(cfg)
    check_same_sweep(SweepConfig(hands=["a", "b"], base_config=str(base), out_dir=str(tmp_path / "sw"), backend="local"))
    with pytest.raises(ConfigError, match="differs in base_overrides"):
        check_same_sweep(SweepConfig(hands=["a", "b"], base_config=str(base), out_dir=str(tmp_path / "sw"),
                                     base_overrides=["optim.lr=0.1"]))
    base.write_text("optim: {epochs: 3}\n")
    with pytest.raises(ConfigError, match="base_config_sha256"):
        check_same_sweep(cfg)


def test_a_sweep_may_grow_its_seeds_and_ratios_in_the_same_folder(tmp_path):
    """More seeds or ratios add trials (each is trained and scored alike whatever the lists hold); any
    other change is still refused, and a folder whose identity still lists them is accepted."""
    from crosshand.core.errors import ConfigError
    from crosshand.learn.sweep.trials import check_same_sweep

    def cot(**kw):
        return SweepConfig(kind="cotrain_ratio", base_config="", out_dir=str(tmp_path / "sw"), **kw)

    check_same_sweep(cot(ratios=[0.0, 1.0], seeds=[0]))
    ident = tmp_path / "sw" / "sweep_identity.json"
    assert not {"seeds", "ratios", "include_sim_only"} & set(json.loads(ident.read_text()))
    check_same_sweep(cot(ratios=[0.0, 0.25, 0.5, 1.0, 2.0, 4.0], seeds=[0, 1], include_sim_only=False))
    with pytest.raises(ConfigError, match="differs in metric"):
        check_same_sweep(cot(ratios=[0.0, 1.0], metric="rollout10_chamfer"))
    old = json.loads(ident.read_text())
    ident.write_text(json.dumps(dict(old, ratios=[0.0, 1.0], seeds=[0], include_sim_only=True)))  # as written before
    check_same_sweep(cot(ratios=[0.5], seeds=[1]))
    with pytest.raises(ConfigError, match="differs in base_overrides"):
        check_same_sweep(cot(ratios=[0.5], base_overrides=["optim.lr=0.1"]))
