"""The whole loop on sealed hidden-effect data: attribution, the gate on a null dataset, the fall.

The `test` size (two datasets: gravity tilt at 10x the sensor noise and a null, four episodes of
ten frames, three candidates) took 10 min on two shared CPU cores (load 5-7), the `tiny` size
(floor friction, damping, hardening, gravity tilt at 10x, a null and an out-of-library effect,
twelve candidates) 27 min (23 min CPU, load 2-7): both are `slow` (make test-all), above the
default suite's budget and near or above pytest.ini's 900 s timeout, so each sets its own.
"""
import json

import pytest


def _results(out):
    return json.loads((out / "results.json").read_text())


def _run(size, out):
    from crosshand.diagnose.benchmark.run import run_benchmark

    return dict(line.split("=", 1) for line in run_benchmark(size, out))


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_small_benchmark_attributes_gates_and_falls(ti_backend, tmp_path, monkeypatch):
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.benchmark import run as R

    # a dataset that cannot be generated goes first: the run records it and goes on with the others
    test_specs = R.specs("test")
    broken = G.DatasetSpec("null_s9", 9, families=["press", "no_such_family"], n_frames=10)
    monkeypatch.setattr(R, "specs", lambda size: [broken] + test_specs)
    figures = _run("test", tmp_path)
    res = _results(tmp_path)
    assert res["null_s9"]["error"].startswith("ValueError: unknown action family 'no_such_family'")
    assert figures["datasets_failed"].startswith("1 (null_s9: ValueError")
    tilt, null = res["gravity_tilt_10x_s0"], res["null_s0"]
    assert tilt["error"] is None and null["error"] is None
    # the labels stay out of the data folder, and the diagnosis ran before reading them
    assert not list((tmp_path / "data").rglob("*.json"))
    assert tilt["accepted"][:1] == ["gravity_tilt"], tilt["answer"]
    assert tilt["top1"] == "gravity_tilt"
    assert null["accepted"] == [], null["answer"]
    # adding the accepted effect closes at least half of the gap to the true model
    assert tilt["error_fall"] is not None and tilt["error_fall"] >= 0.5, tilt["error_fall"]
    # the failed null is a miss, the finished one a pass
    assert figures["null_no_effect_accepted"] == "0.50 (1/2)"
    assert "benchmark_size" in figures and figures["benchmark_size"].startswith("test: 3 datasets")


@pytest.mark.slow
@pytest.mark.timeout(4 * 3600)
def test_tiny_benchmark(ti_backend, tmp_path):
    _run("tiny", tmp_path)
    res = _results(tmp_path)
    for name in ("floor_friction_10x_s0", "damping_10x_s0", "hardening_10x_s0", "gravity_tilt_10x_s0"):
        effect = name.rsplit("_10x", 1)[0]
        assert res[name]["top1"] == effect, (name, res[name]["answer"])
    assert res["null_s0"]["accepted"] == []
    out = res["outside_swelling_10x_s0"]
    assert out["accepted"] == [] and "unexplained" in out["answer"], out["answer"]


def test_each_dataset_takes_the_strengths_of_its_own_action_families():
    # the strengths are calibrated per reference key (families in order, frame count): a dataset
    # of presses and push-slides must not get those of the four-family reference (measured: a 3x
    # friction of 0.023 where its own families need ~0.24)
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.benchmark.run import reference_key, spec_strengths, specs

    pp = G.DatasetSpec("a", 1, hidden=[("floor_friction", 3.0)], families=["press", "push_slide"] * 4, n_frames=12)
    four = G.DatasetSpec("b", 2, hidden=[("floor_friction", 3.0)], families=list(G.probe.FAMILIES[:4]), n_frames=12)
    assert reference_key(pp) == "press+push_slide+press+push_slide+press+push_slide+press+push_slide/12"
    assert reference_key(four) != reference_key(pp)
    table = {("floor_friction", 3.0, reference_key(pp)): 0.24, ("floor_friction", 3.0, reference_key(four)): 0.023,
             ("damping", 10.0, reference_key(four)): 53.0}
    assert spec_strengths(table, pp) == {("floor_friction", 3.0): 0.24}
    assert spec_strengths(table, four) == {("floor_friction", 3.0): 0.023, ("damping", 10.0): 53.0}
    # tiny_levels: every effect's 3x dataset right after its 10x one (a run cut short has both)
    names = [s.name for s in specs("tiny_levels")]
    for e in ("floor_friction", "damping", "hardening", "gravity_tilt"):
        assert names.index(f"{e}_3x_s0") == names.index(f"{e}_10x_s0") + (3 if e == "floor_friction" else 1)


def test_the_small_and_full_sizes_run_the_figures_datasets_first():
    from crosshand.diagnose.benchmark.run import LIBRARY_EFFECTS, specs

    for size, seeds in (("small", 1), ("full", 3)):
        names = [s.name for s in specs(size)]
        assert len(names) == len(set(names)) == 42 * seeds
        # the 1x datasets (the weakest figure) come after every other one
        ones = [i for i, n in enumerate(names) if "_1x_" in n]
        assert len(ones) == len(LIBRARY_EFFECTS) * seeds and min(ones) == len(names) - len(ones)
        # a null and the 10x out-of-library case first, then each effect's 3x right after its 10x
        assert names[:2] == ["null_s0_0", "outside_swelling_10x_s0"]
        for e in LIBRARY_EFFECTS:
            assert names.index(f"{e}_3x_s0") == names.index(f"{e}_10x_s0") + 1
    # the same datasets as before the reordering: names and seeds unchanged
    small = {s.name: s.seed for s in specs("small")}
    assert small["floor_friction_10x_s0"] == 10 and small["null_s0_2"] == 5002 and small["depth_bias_1x_s0"] == 111


def test_the_commit_of_a_run_from_an_exported_tree(monkeypatch):
    from crosshand.diagnose.benchmark.run import source_commit

    monkeypatch.setenv("CROSSHAND_COMMIT", "abc123")
    assert source_commit() == "abc123"
    monkeypatch.delenv("CROSSHAND_COMMIT")
    assert source_commit() != "abc123" and source_commit()


def _null_row(name):
    # a finished null dataset's row, as _score_one writes it (the diagnosis itself is not under test here)
    return {"label": {"name": name, "hidden": [], "outside": None, "values": {}}, "answer": "no confident answer",
            "accepted": [], "top1": None, "top1_accepted": None, "correct_accepted": False, "error_fall": None,
            "true_ratio": None, "recovery": None, "localised": None, "cost_s": 1.0, "log": [], "error": None}


def test_a_failing_dataset_is_recorded_as_a_miss_and_the_run_goes_on(tmp_path, monkeypatch):
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.benchmark import run as R

    fam = ["press", "no_such_family"]
    # one whose hidden effect's strength cannot be calibrated (its reference worlds cannot be made),
    # one whose own episodes cannot be generated, and a dataset after them
    no_strength = G.DatasetSpec("damping_10x_s0", 1, hidden=[("damping", 10.0)], families=fam, n_frames=12)
    no_episodes = G.DatasetSpec("null_s1", 2, families=fam, n_frames=12)
    after = G.DatasetSpec("null_s0", 3, families=["press", "push_slide"], n_frames=12)
    monkeypatch.setattr(R, "specs", lambda size: [no_strength, no_episodes, after])
    real, calls = R._run_dataset, []

    def run_dataset(model, sp, *args, **kwargs):
        calls.append(sp.name)
        return _null_row(sp.name) if sp.name == "null_s0" else real(model, sp, *args, **kwargs)

    monkeypatch.setattr(R, "_run_dataset", run_dataset)
    figures = _run("tiny", tmp_path)
    assert calls == ["damping_10x_s0", "null_s1", "null_s0"]
    res = _results(tmp_path)
    assert res["damping_10x_s0"]["error"].startswith(
        "ConfigError: damping_10x_s0: the strength of damping at 10x could not be calibrated: ValueError: unknown "
        "action family 'no_such_family'")
    assert res["null_s1"]["error"].startswith("ValueError: unknown action family 'no_such_family'")
    assert "Traceback" in res["null_s1"]["traceback"]
    assert res["null_s0"]["error"] is None
    # every row, finished or failed, records the commit it ran at (a resumed run mixes commits)
    assert {r["commit"] for r in res.values()} == {R.source_commit()}
    # nothing half-sealed: no label of a dataset that was not written
    assert not (tmp_path / "labels" / "null_s1.truth.json").exists()
    # the failed 10x dataset is a miss in every figure a single hidden effect enters
    for k in ("attribution_top1_10x", "error_fall_at_least_50pct", "error_within_1.25x_true",
              "parameter_within_5pct_10x", "localisation_top_region_overlaps"):
        assert figures[k] == "0.00 (0/1)", (k, figures[k])
    assert figures["null_no_effect_accepted"] == "0.50 (1/2)"
    assert figures["datasets_failed"].startswith("2 (damping_10x_s0: ConfigError")
    assert figures["cost_seconds_per_dataset_median"].startswith("1.0 (CPU")   # the finished one's only
    table = (tmp_path / "datasets.md").read_text()
    assert "| damping_10x_s0 (damping 10x) | FAILED: ConfigError: damping_10x_s0: the strength" in table
    assert "| null_s1 (nothing hidden) | FAILED: ValueError: unknown action family" in table
    # resumed: the finished dataset is kept, the failed ones are tried again
    calls.clear()
    _run("tiny", tmp_path)
    assert calls == ["damping_10x_s0", "null_s1"]
    assert _results(tmp_path)["null_s0"]["cost_s"] == 1.0


def test_scoring_lets_no_failed_dataset_pass():
    # a failed row has no answer: "nothing accepted" and "no confident answer" must not read as a
    # pass of the null, the 1x or the out-of-library figures (its message even says "unexplained")
    from crosshand.diagnose.benchmark.run import score

    def failed(name, hidden, outside=None):
        return {"label": {"name": name, "hidden": hidden, "outside": outside, "values": {}}, "error": "X: unexplained",
                "answer": "failed: X: unexplained", "accepted": [], "top1": None, "top1_accepted": None,
                "correct_accepted": False, "error_fall": None, "true_ratio": None, "recovery": None,
                "localised": None, "cost_s": None}

    rows = [failed("a", [["damping", 1.0]]), failed("b", []), failed("c", [], "swelling"),
            failed("d", [["damping", 3.0], ["floor_friction", 3.0]]), failed("e", [["time_offset", 3.0]]),
            _null_row("f")]
    fig = score(rows)
    assert fig["attribution_1x_correct_or_no_answer"] == "0.00 (0/1)"
    assert fig["null_no_effect_accepted"] == "0.50 (1/2)"
    assert fig["outside_library_unexplained"] == "0.00 (0/1)"
    assert fig["two_effect_both_accepted"] == "0.00 (0/1)"
    assert fig["attribution_top1_3x"] == "0.00 (0/1)"
    assert fig["parameter_within_10pct_3x"] == "0.00 (0/1)"
    # a measurement effect moves no particle: localisation counts only the 1x damping dataset
    assert fig["localisation_top_region_overlaps"] == "0.00 (0/1)"
    assert fig["datasets_failed"].startswith("5 (a: X: unexplained; b: X")


def test_the_table_row_tells_the_accepted_effect_from_others_that_passed_the_gates():
    from crosshand.diagnose.benchmark.run import dataset_row

    row = dict(_null_row("d"), accepted=["damping"], answer="missing effect(s): damping",
               label={"name": "d", "hidden": [["damping", 10.0]], "outside": None, "values": {"damping": [180.0]}},
               log=[{"round": 1, "candidate": c, "held_out_gain": g, "gain_threshold": 0.05, "reason": why}
                    for c, g, why in (("floor_friction", 0.4, "accepted"), ("damping", 0.8, "accepted"),
                                      ("hardening", 0.01, "failed: held_out_gain"))])
    assert dataset_row(row).endswith("| round 1 held-out gains: damping 0.800 (gate 0.050, accepted); floor_friction "
                                     "0.400 (gate 0.050, passed every gate, not chosen); hardening 0.010 (gate 0.050, "
                                     "failed: held_out_gain) |")
    assert dataset_row(row).startswith("| d (damping [180]) | missing effect(s): damping |")


def test_a_wrong_effect_accepted_after_the_right_one_is_counted():
    from crosshand.diagnose.benchmark.run import score

    def found(name, accepted):
        return dict(_null_row(name), label={"name": name, "hidden": [["hand_adhesion", 10.0]], "outside": None,
                                            "values": {}}, accepted=accepted, top1="hand_adhesion",
                    top1_accepted=accepted[0], correct_accepted=accepted[0] == "hand_adhesion")

    fig = score([found("a", ["hand_adhesion", "hardening"]), found("b", ["hand_adhesion"]), found("c", ["damping"])])
    # c named a wrong effect first: attribution's miss, not this figure's
    assert fig["single_effect_nothing_else_accepted"] == "0.50 (1/2)"
    assert fig["attribution_top1_10x"] == "1.00 (3/3)"


def test_the_coverage_figure_counts_a_truth_outside_its_reported_interval():
    from crosshand.diagnose.benchmark.run import score, truth_in_interval

    def found(name, truth, lo, hi):
        # base parameters first in the all-episode estimate, the effect's (two for a tilt) last
        k = len(truth)
        return dict(_null_row(name), label={"name": name, "hidden": [["gravity_tilt", 10.0]], "outside": None,
                                            "values": {"gravity_tilt": truth}},
                    accepted=["gravity_tilt"], top1="gravity_tilt", top1_accepted="gravity_tilt",
                    correct_accepted=True, recovery=0.07,
                    all_episodes={"theta": [10.0, 7.0] + [0.0] * k, "interval": [[9.0, 6.0] + lo, [11.0, 8.0] + hi]})

    inside = found("a", [0.02, -0.01], [0.01, -0.02], [0.03, 0.0])
    one_out = found("b", [0.02, -0.01], [0.01, -0.005], [0.03, 0.0])   # the second component misses
    assert truth_in_interval(inside) is True and truth_in_interval(one_out) is False
    assert truth_in_interval(_null_row("c")) is None
    fig = score([inside, one_out, _null_row("c")])
    assert fig["parameter_truth_in_reported_interval"] == "0.50 (1/2)"


def test_the_bias_corrected_rows_are_scored_before_and_after():
    from crosshand.diagnose.benchmark.run import score, truth_in_interval

    def corrected(name, truth, before, after, rec_before, rec_after):
        return dict(_null_row(name), label={"name": name, "hidden": [["damping", 10.0]], "outside": None,
                                            "values": {"damping": [truth]}},
                    accepted=["damping"], top1="damping", top1_accepted="damping", correct_accepted=True,
                    recovery=rec_after, recovery_uncorrected=rec_before,
                    all_episodes={"theta": [10.0, 7.0, 0.0], "interval": [[9.0, 6.0, after[0]], [11.0, 8.0, after[1]]],
                                  "bias_correction": {"theta_uncorrected": [10.0, 7.0, 0.0],
                                                      "interval_uncorrected": [[9.0, 6.0, before[0]],
                                                                               [11.0, 8.0, before[1]]]}})

    a = corrected("a", 15.6, (15.7, 16.1), (15.5, 16.0), 0.02, 0.010)     # missed before, held after
    b = corrected("b", 14.8, (13.9, 15.5), (13.4, 16.5), 0.006, 0.012)    # held both times
    assert truth_in_interval(a, uncorrected=True) is False and truth_in_interval(a) is True
    assert truth_in_interval(_null_row("c"), uncorrected=True) is None
    fig = score([a, b, _null_row("c")])
    assert fig["bias_corrected_rows_truth_in_interval_before_after"] == "0.50 (1/2) -> 1.00 (2/2)"
    assert fig["bias_corrected_rows_recovery_median_before_after"] == "0.013 -> 0.011 (n=2)"
    assert score([_null_row("c")])["bias_corrected_rows_truth_in_interval_before_after"].startswith("n/a")


def test_first_moves_the_named_datasets_to_the_front_and_keeps_the_rest_in_order():
    from crosshand.diagnose.benchmark.run import run_first, specs

    default = specs("small")
    names = [s.name for s in default]
    picked = ["hand_friction_10x_s0", "null_s0_1", "floor_friction_1x_s0"]
    got = run_first(default, picked)
    assert [s.name for s in got[:3]] == picked
    assert [s.name for s in got[3:]] == [n for n in names if n not in picked]
    # the same dataset objects: reordering changes no seed, family or level
    assert {s.name: (s.seed, tuple(s.families), tuple(s.hidden)) for s in got} == \
        {s.name: (s.seed, tuple(s.families), tuple(s.hidden)) for s in default}
    assert [s.name for s in run_first(default, None)] == names


def test_first_rejects_an_unknown_or_repeated_name_before_building_anything(tmp_path):
    from crosshand.diagnose.benchmark.run import run_benchmark, run_first, specs

    with pytest.raises(ValueError, match="no dataset named hand_friction_30x_s0"):
        run_first(specs("small"), ["null_s0_1", "hand_friction_30x_s0"])
    with pytest.raises(ValueError, match="names a dataset twice"):
        run_first(specs("small"), ["null_s0_1", "null_s0_1"])
    with pytest.raises(ValueError, match="no dataset named"):
        next(run_benchmark("small", tmp_path / "out", first=["nope"]))
    assert not (tmp_path / "out").exists()
