"""Embodiment scaling with sampled subsets: K subsets per training size from a pool that may hold
training-only hands (procedural hands), the targets never in a subset; the every-subset mode unchanged."""
from __future__ import annotations

import itertools
import json
import math
from collections import Counter
from pathlib import Path

import pytest

from crosshand.core.errors import ConfigError
from crosshand.learn.sweep.config import SweepConfig
from crosshand.learn.sweep.subsets import draw_subsets, subset_pool
from crosshand.learn.sweep.trials import check_same_sweep, enumerate_trials, trial_train_config

REAL = ["ability", "xhand", "allegro", "leap"]
PROCEDURAL = [f"procedural/{s}" for s in range(12)]


def sampled(**kw) -> SweepConfig:
    args = dict(hands=REAL, targets=["ability", "xhand"], train_pool=PROCEDURAL, subset_sizes=[1, 2, 4, 8, 14],
                subsets_per_size=3, tasks=["plasticine"])
    args.update(kw)
    return SweepConfig(**args)


def others(trials, target):
    return [t for t in trials if t["target"] == target and t["group"] == "others"]


def test_sampled_subsets_are_distinct_of_their_size_and_never_hold_a_target():
    cfg = sampled()
    trials = enumerate_trials(cfg)
    pool = ["allegro", "leap"] + PROCEDURAL
    assert subset_pool(cfg) == pool
    for target in cfg.targets:
        mine = others(trials, target)
        for x in cfg.subset_sizes:
            subsets = [tuple(t["train_hands"]) for t in mine if t["x"] == x]
            assert len(subsets) == min(3, math.comb(14, x))  # x = 14 is the whole pool: one subset
            assert len(set(subsets)) == len(subsets)
            assert all(len(s) == x and len(set(s)) == x and set(s) <= set(pool) for s in subsets)
            assert all(not {"ability", "xhand"} & set(s) for s in subsets)
        assert {t["x"] for t in mine} == set(cfg.subset_sizes)
        assert [t["train_hands"] for t in trials if t["target"] == target and t["group"] == "target_only"] == [[target]]
        assert [t["train_hands"] for t in trials if t["target"] == target and t["group"] == "all"] == [REAL + PROCEDURAL]
        assert {t["eval"]["path"] for t in trials if t["target"] == target} == {f"runs/data/sim/{target}/plasticine"}
    # one list of subsets for every target: their curves compare models trained on the same hands
    assert [t["train_hands"] for t in others(trials, "ability")] == [t["train_hands"] for t in others(trials, "xhand")]
    assert len(trials) == 2 * (3 + 3 + 3 + 3 + 1 + 2)
    assert len({t["id"] for t in trials}) == len(trials)


def test_the_draw_is_seeded_and_a_size_keeps_its_subsets_when_others_change():
    ids = [t["id"] for t in enumerate_trials(sampled())]
    assert ids == [t["id"] for t in enumerate_trials(sampled())]
    other = enumerate_trials(sampled(subset_seed=1))
    assert ids != [t["id"] for t in other]
    for x in (2, 4, 8):  # C(14, x) >= 91: three draws of another seed are not the same three
        assert {tuple(t["train_hands"]) for t in others(other, "ability") if t["x"] == x} != \
            {tuple(t["train_hands"]) for t in others(enumerate_trials(sampled()), "ability") if t["x"] == x}
    at4 = lambda trials: [t["train_hands"] for t in others(trials, "ability") if t["x"] == 4]  # noqa: E731
    assert at4(enumerate_trials(sampled(subset_sizes=[4]))) == at4(enumerate_trials(sampled()))


def test_draw_subsets_picks_every_hand_about_equally_often():
    # over 600 seeds, the 3 subsets of size 2 from 6 hands hold each hand with probability 1/3; a draw
    # biased to the first hands (or one that repeats a subset) fails this. 1800 subsets: the count of
    # a hand is binomial(1800, 1/3) to within the repeats' rejection (mean 600, sd 20); 5 sd allowed
    pool = list("abcdef")
    counts: Counter = Counter()
    for seed in range(600):
        subsets = draw_subsets(pool, 2, 3, seed)
        assert len({tuple(s) for s in subsets}) == 3
        counts.update(h for s in subsets for h in s)
    assert all(abs(counts[h] - 600) < 100 for h in pool), counts
    assert draw_subsets(pool, 6, 3, 0) == [pool]
    assert draw_subsets(pool, 5, 10, 0) == [list(c) for c in itertools.combinations(pool, 5)]  # 6 < 10: all


def test_shared_training_trains_each_sampled_subset_once_for_every_target():
    cfg = sampled(share_training=True, backend="local")
    trials = enumerate_trials(cfg)
    runs = {trial_train_config(cfg, t)["run_dir"] for t in trials}
    assert len(runs) == (3 + 3 + 3 + 3 + 1) + 2 + 1  # the subsets, two target-only models, one all-hands model
    by_run: dict[str, set] = {}
    for t in trials:
        by_run.setdefault(trial_train_config(cfg, t)["run_dir"], set()).add(tuple(t["train_hands"]))
    assert all(len(v) == 1 for v in by_run.values())


def test_a_set_of_tens_of_hands_gets_a_file_name_sized_id():
    pool = [f"procedural/{s}" for s in range(100, 130)]
    cfg = sampled(train_pool=pool, subset_sizes=[16, 20], share_training=True, backend="local")
    trials = enumerate_trials(cfg)
    assert all(len((t["id"] + ".json").encode()) <= 255 and len(t["train_id"]) <= 255 for t in trials)
    assert len({t["id"] for t in trials}) == len(trials)
    labels = {}
    for t in trials:  # one training set, one name; two sets, two names
        labels.setdefault(t["train_id"], set()).add(tuple(t["train_hands"]))
    assert all(len(v) == 1 for v in labels.values())
    assert any(len(t["train_hands"]) == 34 for t in trials)  # "all" keeps its hands even with a short id


@pytest.mark.parametrize("kw, match", [
    (dict(subset_sizes=[1, 15]), r"subset_sizes \[15\] outside 1\.\.14"),
    (dict(subset_sizes=[0, 2]), r"outside 1\.\.14"),
    (dict(subsets_per_size=0), "subsets_per_size must be >= 1"),
    (dict(subset_seed=-1), "subset_seed >= 0"),
    (dict(train_pool=["xhand"] + PROCEDURAL), "train_pool holds target hand"),
    (dict(train_pool=["allegro"] + PROCEDURAL), "repeats a hand"),
    (dict(subset_sizes=[]), "train_pool needs subset_sizes"),
    (dict(max_subset_size=3), "max_subset_size bounds the every-subset mode"),
    (dict(subset_sizes=[2, 2]), "duplicates"),
    (dict(train_pool=["procedural/1", "procedural_1"]), "both map to the folder"),
])
def test_bad_sampled_configs_are_refused_with_what_is_wrong(kw, match):
    with pytest.raises(ConfigError, match=match):
        enumerate_trials(sampled(**kw))


def test_every_subset_mode_is_unchanged():
    # the ids name result files of sweeps already run (a re-run skips them): they, the training sets and
    # the shared runs' names must be those the every-subset mode always wrote
    hands = ["ability", "xhand", "allegro", "procedural/7"]
    cfg = SweepConfig(hands=hands, tasks=["plasticine"], seeds=[0, 2], share_training=True, backend="local",
                      data_path="d/{hand}/{task}")
    got = enumerate_trials(cfg)
    name = lambda h: h.replace("/", "_")  # noqa: E731
    want = []
    for seed in (0, 2):
        for target in hands:
            rest = [h for h in hands if h != target]
            sets = [("others", list(c)) for x in (1, 2, 3) for c in itertools.combinations(rest, x)]
            for group, train in sets + [("target_only", [target]), ("all", hands)]:
                label = "+".join(map(name, train))
                want.append({"id": f"emb__plasticine__{name(target)}__{group}__{label}__s{seed}",
                             "kind": "embodiment_scaling", "task": "plasticine", "seed": seed, "target": target,
                             "group": group, "x": len(train), "train_hands": train,
                             "sources": [{"path": f"d/{name(h)}/plasticine", "domain": "sim", "name": h} for h in train],
                             "eval": {"path": f"d/{name(target)}/plasticine", "domain": "sim"},
                             "train_id": f"emb__plasticine__train__{label}__s{seed}"})
    assert got == want


def test_sampled_keys_at_their_defaults_keep_an_old_sweep_folder(tmp_path):
    cfg = SweepConfig(hands=["a", "b"], base_config="", out_dir=str(tmp_path))
    check_same_sweep(cfg)
    old = json.loads((tmp_path / "sweep_identity.json").read_text())
    assert not {"subset_sizes", "subsets_per_size", "subset_seed", "train_pool"} & set(old)
    with pytest.raises(ConfigError, match="subset_sizes"):
        check_same_sweep(SweepConfig(hands=["a", "b"], base_config="", out_dir=str(tmp_path), subset_sizes=[1]))


@pytest.mark.slow  # five tiny trainings: ~15 s on a loaded 2-core CPU
def test_a_sampled_sweep_runs_trains_each_set_once_and_tabulates_by_size(tmp_path):
    from crosshand.core.paths import REPO_ROOT
    from crosshand.learn.data.synthetic import PushingSpec, write_pushing_dataset
    from crosshand.learn.sweep.aggregate import aggregate
    from crosshand.learn.sweep.runner import result_path, run_trials
    from crosshand.learn.sweep.trials import run_trial, sweep_dict

    spec = PushingSpec(frames=6, box_n=(3, 3, 2))
    for hand in ("ball", "bar", "fork", "pad"):
        write_pushing_dataset(tmp_path / "data", 5, hand, "sim", seed=0, spec=spec)
    cfg = SweepConfig(hands=["ball", "bar"], targets=["ball"], train_pool=["fork", "pad"], subset_sizes=[1, 3],
                      subsets_per_size=2,
                      tasks=["push"], data_path=str(tmp_path / "data" / "{hand}" / "{task}"),
                      base_config=str(REPO_ROOT / "configs/learn/tiny.yaml"), out_dir=str(tmp_path / "sw"),
                      base_overrides=["optim.epochs=1", "optim.steps_per_epoch=1", "optim.batch_size=2", "device=cpu"],
                      eval_horizons=[2], eval_first_frame=2, share_training=True, backend="local")
    trials = enumerate_trials(cfg)
    assert len(trials) == 2 + 1 + 2  # x = 1 twice (of bar, fork, pad), x = 3 once (the pool), target only, all
    rep = run_trials(trials, run_trial, sweep_dict(cfg), cfg.out_dir, backend="local")
    assert not rep.failed and len(rep.completed) == 5
    for t in trials:
        res = json.loads(result_path(cfg.out_dir, t["id"]).read_text())
        assert res["eval_episodes"] and all(Path(e).parent.parent.name == t["target"] for e in res["eval_episodes"])
        if t["group"] == "others":  # a subset's model never trained on the hand it is scored on
            assert t["target"] not in t["train_hands"] and set(t["train_hands"]) <= {"bar", "fork", "pad"}
    agg = aggregate(cfg.out_dir, cfg.kind, cfg.plotted_metric())
    rows = [r for r in agg["rows"] if not r["train"].startswith("baseline")]
    assert [(r["train"], r["x"], r["n_trials"]) for r in rows] == \
        [("target_only", 0, 1), ("1 others", 1, 2), ("3 others", 3, 1), ("all", 4, 1)]
    assert agg["plots"]
