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
