"""bench/table1.py's statistics: the paired co-train minus human-only difference matches trials by
(letter, trial seed), and the sampling floors are ordered as the target's geometry says."""
from __future__ import annotations

import math

import pytest

from support.bench_script import load_bench_script


def _m(cd: float, emd: float = 0.0) -> dict:
    return {"final": {"cd": cd, "emd": emd}, "initial": {"cd": 1.0, "emd": 1.0}}


def test_paired_difference_matches_letter_and_trial():
    t1 = load_bench_script("table1")
    trials = {("co-train", "xhand"): {("X", 0): _m(5.0), ("X", 1): _m(7.0), ("R", 0): _m(4.0), ("T", 0): _m(9.0)},
              ("human only", "xhand"): {("X", 0): _m(6.0), ("X", 1): _m(7.5), ("R", 0): _m(7.0)}}
    p = t1.paired_difference(trials, "co-train", "human only", "xhand")
    # pairs X0, X1, R0 (T0 has no partner): differences -1, -0.5, -3; mean -1.5, sd sqrt(1.75)
    assert p["n"] == 3 and p["first_lower"] == 3
    assert p["mean"] == pytest.approx(-1.5, abs=1e-12)
    assert p["half"] == pytest.approx(4.302652729911275 * math.sqrt(1.75 / 3), rel=1e-9)  # t(0.975, 2 dof)
    # pairing is by key, not by the order the runs were stored in
    rev = {k: dict(reversed(list(v.items()))) for k, v in trials.items()}
    assert t1.paired_difference(rev, "co-train", "human only", "xhand")["mean"] == pytest.approx(-1.5, abs=1e-12)
    assert t1.paired_difference(trials, "co-train", "human only", "ability") is None


def test_pooled_pairs_keep_hands_apart_and_oracle_pairs_use_its_trials():
    t1 = load_bench_script("table1")
    trials = {("co-train", "xhand"): {("X", 0): _m(5.0, 1.0), ("X", 1): _m(7.0, 1.0)},
              ("human only", "xhand"): {("X", 0): _m(6.0, 3.0), ("X", 1): _m(9.0, 2.0)},
              # the same (letter, trial) keys on the other hand: pooling must not pair across hands
              ("co-train", "ability"): {("X", 0): _m(8.0, 1.0)},
              ("human only", "ability"): {("X", 0): _m(2.0, 1.0)},
              ("simulator oracle", "xhand"): {("X", 0): _m(4.0, 0.5)}}
    pooled = t1.paired_difference(trials, "co-train", "human only", ("ability", "xhand"))
    # pairs ability X0 (+6), xhand X0 (-1), xhand X1 (-2): mean 1, sample variance (25 + 4 + 9) / 2 = 19
    assert pooled["hand"] == "ability+xhand" and pooled["n"] == 3 and pooled["first_lower"] == 2
    assert pooled["mean"] == pytest.approx(1.0, abs=1e-12)
    assert pooled["half"] == pytest.approx(4.302652729911275 * math.sqrt(19 / 3), rel=1e-9)
    pairs = {(p["first"], p["second"], p["hand"], p["key"]): p for p in t1.all_pairs(trials, ["ability", "xhand"])}
    # EMD pairs: 1 - 1, 1 - 3, 1 - 2
    assert pairs[("co-train", "human only", "ability+xhand", "emd")]["mean"] == pytest.approx(-1.0, abs=1e-12)
    # the oracle ran trial 0 only: one pair on xhand (5 - 4), none on ability (no oracle run there)
    ox = pairs[("co-train", "simulator oracle", "xhand", "cd")]
    assert ox["n"] == 1 and ox["mean"] == pytest.approx(1.0, abs=1e-12) and math.isnan(ox["half"])
    assert pairs[("human only", "simulator oracle", "xhand", "emd")]["mean"] == pytest.approx(2.5, abs=1e-12)
    assert ("co-train", "simulator oracle", "ability", "cd") not in pairs
    # one hand: no pooled row
    assert not [p for p in t1.all_pairs(trials, ["xhand"]) if "+" in p["hand"]]


def test_noise_floor_orders_same_below_flat_for_carvable_strokes():
    # session 6: 300 points, strokes 12 mm wide and 1.5 cm deep in the 4 cm slab: a second sampling
    # of the letter (here of the env's 100 observed points) is ~1e-3 m closer to it than the
    # unpressed slab; at Table I's old 50 points and 8 mm strokes it is not
    t1 = load_bench_script("table1")
    f = t1.noise_floor("configs/plan/table1_cpu.yaml", [], ["X", "T"])
    assert f["n_points"] == 300 and f["observed_points"] == 100
    assert f["flat_slab"] - f["same_letter_resampled"] > 5e-4
    assert f["same_letter_resampled"] < f["other_letters"]
    small = t1.noise_floor("configs/plan/tiny.yaml", ["target.n_points=50"], ["X", "T"])
    assert small["flat_slab"] - small["same_letter_resampled"] < 2e-4


def test_summary_row_takes_the_change_run_by_run():
    t1 = load_bench_script("table1")

    def run(initial: float, final: float, held: list[bool]) -> dict:
        steps = [{"step": 0}] + [{"step": k + 1, "held": h} for k, h in enumerate(held)]
        return {"initial": {"cd": initial, "emd": 2 * initial}, "final": {"cd": final, "emd": 2 * final}, "steps": steps}

    # starts 7 and 8, each lowered by exactly 0.5: the change has zero spread, the finals do not
    r = t1.summary_row("oracle", "xhand", [run(7.0, 6.5, [False, True]), run(8.0, 7.5, [True, True])])
    assert r["n"] == 2 and r["held"] == 3 and r["replans"] == 4
    assert r["cd_change"][0] == pytest.approx(-0.5, abs=1e-12) and r["cd_change"][1] == pytest.approx(0.0, abs=1e-12)
    assert r["emd_change"][0] == pytest.approx(-1.0, abs=1e-12)
    assert r["cd"][0] == pytest.approx(7.0, abs=1e-12) and r["cd"][1] > 1.0  # t(0.975, 1) * 0.5 = 6.35
    assert r["initial_cd"][0] == pytest.approx(7.5, abs=1e-12)
    assert r["wrist_lag_end_max"] is None  # runs recorded before hand_lag: no lag column value


def test_summary_row_reports_the_largest_wrist_lag_at_the_runs_end():
    t1 = load_bench_script("table1")

    def run(lags: list[float]) -> dict:
        steps = [{"step": k, "held": False, "hand_lag": {"wrist_m": x, "joint_rad": 0.0}} for k, x in enumerate(lags)]
        return {"initial": {"cd": 1.0, "emd": 1.0}, "final": {"cd": 1.0, "emd": 1.0}, "steps": steps}

    # the last step's lag of each run (0.0008 and 0.0003), not the largest of any step (0.05)
    r = t1.summary_row("co-train", "xhand", [run([0.0, 0.05, 0.0008]), run([0.0, 0.0003])])
    assert r["wrist_lag_end_max"] == 0.0008
    line = t1.table_markdown([r]).splitlines()[-1]
    assert line.endswith("| 0.8 mm |")
    # final = initial: the change columns carry their sign (+0.00, as session 12's table printed them)
    assert "| +0.00 +- 0.00 | +0.00 +- 0.00 |" in line


def test_run_order_trial_major_keeps_pairs_together_and_runs_each_once():
    t1 = load_bench_script("table1")
    methods = [("co-train", "a.pt"), ("human only", "b.pt"), ("simulator oracle", "simulator")]
    by_method = t1.run_order(methods, ["X", "R"], 2, 1, "method")
    by_trial = t1.run_order(methods, ["X", "R"], 2, 1, "trial")
    # the same runs either way: 2 letters x 2 trials per model, 2 x 1 for the oracle
    assert sorted(by_method) == sorted(by_trial) and len(by_trial) == 2 * 2 * 2 + 2
    assert [(m, lt, k) for m, _, lt, k in by_method[:3]] == [("co-train", "X", 0), ("co-train", "X", 1),
                                                              ("co-train", "R", 0)]
    assert [(m, lt, k) for m, _, lt, k in by_trial] == [
        ("co-train", "X", 0), ("human only", "X", 0), ("simulator oracle", "X", 0),
        ("co-train", "R", 0), ("human only", "R", 0), ("simulator oracle", "R", 0),
        ("co-train", "X", 1), ("human only", "X", 1), ("co-train", "R", 1), ("human only", "R", 1)]
    with pytest.raises(ValueError, match="run order"):
        t1.run_order(methods, ["X"], 1, None, "letter")


def _seeds() -> dict:
    """Two training seeds on xhand, letters X and R, trials 0-1; the oracle ran X 0 and R 0 (a copy in both
    folders). Final CD: co-train s0 5 7 4 6, human only s0 6 8 6 6; co-train s1 6 7 5 8, human only s1 6 9 5 7
    (keys X0 X1 R0 R1); EMD = CD / 2."""
    def m(cd: float, emd: float) -> dict:
        return {**_m(cd, emd), "steps": [{"step": 0}]}  # summary_row reads the steps

    def runs(cds):
        return {k: m(c, c / 2) for k, c in zip([("X", 0), ("X", 1), ("R", 0), ("R", 1)], cds)}
    oracle = {("X", 0): m(4.0, 2.0), ("R", 0): m(3.0, 1.5)}
    return {"s0": {("co-train", "xhand"): runs([5, 7, 4, 6]), ("human only", "xhand"): runs([6, 8, 6, 6]),
                   ("simulator oracle", "xhand"): oracle},
            "s1": {("co-train", "xhand"): runs([6, 7, 5, 8]), ("human only", "xhand"): runs([6, 9, 5, 7]),
                   ("simulator oracle", "xhand"): dict(oracle)}}


def test_pool_seeds_pairs_within_seeds_and_across_them():
    t1 = load_bench_script("table1")
    pool = t1.pool_seeds(_seeds(), ["xhand"])
    get = lambda pairs, first, second, key="cd": next(  # noqa: E731
        p for p in pairs if p["first"] == first and p["second"] == second and p["key"] == key)
    # per seed: s0 gaps -1 -1 -2 0 (mean -1), s1 gaps 0 -2 0 +1 (mean -0.25)
    assert get(pool["per_seed"]["s0"], "co-train", "human only")["mean"] == pytest.approx(-1.0, abs=1e-12)
    assert get(pool["per_seed"]["s1"], "co-train", "human only")["mean"] == pytest.approx(-0.25, abs=1e-12)
    # pooled: the 8 gaps together (keys carry the seed, so s0's X0 is not overwritten by s1's)
    pooled = get(pool["pooled"], "co-train", "human only")
    gaps = [-1, -1, -2, 0, 0, -2, 0, 1]
    assert pooled["n"] == 8 and pooled["first_lower"] == 4
    assert pooled["mean"] == pytest.approx(-0.625, abs=1e-12)
    var = sum((g + 0.625) ** 2 for g in gaps) / 7
    assert pooled["half"] == pytest.approx(2.364624251592785 * math.sqrt(var / 8), rel=1e-9)  # t(0.975, 7 dof)
    # each seed's models against the oracle's 2 runs; pooled: 2 per seed
    assert get(pool["per_seed"]["s1"], "co-train", "simulator oracle")["mean"] == pytest.approx(2.0, abs=1e-12)
    assert get(pool["pooled"], "co-train", "simulator oracle")["n"] == 4
    # seed to seed: co-train s1 - s0 = 1 0 1 2 (mean 1), human only 0 1 -1 1 (0.25); the gap s1 - s0 = 1 -1 2 1
    s2s = pool["seed_to_seed"]
    assert get(s2s, "co-train s1", "co-train s0")["mean"] == pytest.approx(1.0, abs=1e-12)
    assert get(s2s, "human only s1", "human only s0", "emd")["mean"] == pytest.approx(0.125, abs=1e-12)
    gap = get(s2s, "gap s1", "gap s0")
    assert gap["n"] == 4 and gap["mean"] == pytest.approx(0.75, abs=1e-12)
    # rows: each model over both seeds (n 8), the oracle once (n 2, not 4)
    rows = {(r["method"], r["hand"]): r for r in pool["rows"]}
    assert rows[("co-train (s0+s1)", "xhand")]["n"] == 8 and rows[("simulator oracle", "xhand")]["n"] == 2
    assert rows[("human only (s0+s1)", "xhand")]["cd"][0] == pytest.approx(53 / 8, abs=1e-12)


def test_pool_seeds_refuses_oracle_copies_that_differ():
    t1 = load_bench_script("table1")
    seeds = _seeds()
    seeds["s1"][("simulator oracle", "xhand")][("X", 0)] = _m(4.5, 2.0)
    with pytest.raises(ValueError, match="oracle's run xhand"):
        t1.pool_seeds(seeds, ["xhand"])


def test_collect_runs_reads_the_trial_folders_and_pool_labels(tmp_path):
    import json

    t1 = load_bench_script("table1")
    for tag, cd in (("co-train/xhand/X/0", 5.0), ("human_only/xhand/X/0", 6.0), ("simulator_oracle/xhand/R/3", 4.0)):
        (tmp_path / "a" / tag).mkdir(parents=True)
        (tmp_path / "a" / tag / "metrics.json").write_text(json.dumps(_m(cd, 1.0)))
    (tmp_path / "a" / "co-train/xhand/X/tmp").mkdir()  # not a trial: skipped
    (tmp_path / "a" / "co-train/xhand/X/tmp/metrics.json").write_text("{}")
    runs = t1.collect_runs(tmp_path / "a", ["xhand", "ability"], ["X", "R"])
    assert set(runs) == {("co-train", "xhand"), ("human only", "xhand"), ("simulator oracle", "xhand")}
    assert runs[("human only", "xhand")] == {("X", 0): _m(6.0, 1.0)}
    assert list(runs[("simulator oracle", "xhand")]) == [("R", 3)]
    # trials below a limit only; the oracle's own limit
    assert ("co-train", "xhand") not in t1.collect_runs(tmp_path / "a", ["xhand"], ["X", "R"], trials=0)
    assert ("simulator oracle", "xhand") in t1.collect_runs(tmp_path / "a", ["xhand"], ["X", "R"], trials=4)
    assert ("simulator oracle", "xhand") not in t1.collect_runs(tmp_path / "a", ["xhand"], ["X", "R"], trials=3)
    assert ("simulator oracle", "xhand") not in t1.collect_runs(tmp_path / "a", ["xhand"], ["X", "R"], 5, 3)
    assert ("co-train", "xhand") in t1.collect_runs(tmp_path / "a", ["xhand"], ["X", "R"], trials=1)
    (tmp_path / "b").mkdir()
    assert t1.parse_pool([f"s0={tmp_path / 'a'}", str(tmp_path / "b")]) == [("s0", tmp_path / "a"), ("b", tmp_path / "b")]
    with pytest.raises(ValueError, match="labels repeat"):
        t1.parse_pool([f"x={tmp_path / 'a'}", f"x={tmp_path / 'b'}"])
    with pytest.raises(FileNotFoundError, match="no folder"):
        t1.parse_pool([f"s0={tmp_path / 'a'}", f"s1={tmp_path / 'missing'}"])
    with pytest.raises(ValueError, match="two or more"):
        t1.parse_pool([str(tmp_path / "a")])
