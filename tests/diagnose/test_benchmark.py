"""The whole loop on sealed hidden-effect data: attribution, the gate on a null dataset, the fall.

The `test` size (two datasets: gravity tilt at 10x the sensor noise and a null, four episodes of
ten frames, three candidates) takes minutes on two shared CPU cores, the `tiny` size (floor
friction, damping, hardening, gravity tilt at 10x, a null and an out-of-library effect, nine
candidates) about twenty: both are `slow` (make test-all), above the default suite's budget.
"""
import json

import pytest


def _results(out):
    return json.loads((out / "results.json").read_text())


def _run(size, out):
    from crosshand.diagnose.benchmark.run import run_benchmark

    return dict(line.split("=", 1) for line in run_benchmark(size, out))


@pytest.mark.slow
def test_small_benchmark_attributes_gates_and_falls(ti_backend, tmp_path):
    figures = _run("test", tmp_path)
    res = _results(tmp_path)
    tilt, null = res["gravity_tilt_10x_s0"], res["null_s0"]
    # the labels stay out of the data folder, and the diagnosis ran before reading them
    assert not list((tmp_path / "data").rglob("*.json"))
    assert tilt["accepted"][:1] == ["gravity_tilt"], tilt["answer"]
    assert tilt["top1"] == "gravity_tilt"
    assert null["accepted"] == [], null["answer"]
    # adding the accepted effect closes at least half of the gap to the true model
    assert tilt["error_fall"] is not None and tilt["error_fall"] >= 0.5, tilt["error_fall"]
    assert float(figures["null_no_effect_accepted"].split()[0]) == 1.0
    assert "benchmark_size" in figures and figures["benchmark_size"].startswith("test: 2 datasets")


@pytest.mark.slow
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
