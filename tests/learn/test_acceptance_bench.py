"""bench/acceptance.py: its section of a shared results file, and the ablation rows."""
from __future__ import annotations

import types

from support.bench_script import load_bench_script


def test_the_section_is_written_between_markers_and_the_rest_kept(tmp_path):
    a = load_bench_script("acceptance")
    out = tmp_path / "results.md"
    a.write_section(out, "# acceptance v1\n")  # a missing file is created
    assert out.read_text() == f"{a.SECTION_BEGIN}\n# acceptance v1\n{a.SECTION_END}\n"
    out.write_text("# Results\n\n## Table I\nkept\n\n" + out.read_text() + "\n## Ablations\nalso kept\n")
    a.write_section(out, "# acceptance v2\n")
    text = out.read_text()
    assert "v1" not in text and text.count(a.SECTION_BEGIN) == 1
    assert text.startswith("# Results\n\n## Table I\nkept\n\n" + a.SECTION_BEGIN + "\n# acceptance v2\n")
    assert text.endswith(a.SECTION_END + "\n## Ablations\nalso kept\n")
    other = tmp_path / "other.md"
    other.write_text("no markers")
    a.write_section(other, "x\n")
    assert other.read_text() == f"no markers\n{a.SECTION_BEGIN}\nx\n{a.SECTION_END}\n"


def test_variants_are_rows_of_the_task_preset_with_their_overrides():
    a = load_bench_script("acceptance")
    args = types.SimpleNamespace(models=["ours"], variant=[["unroll3", "loss.unroll=3"], ["both", "a=1", "b=2"]])
    table = a.model_table(args)
    assert list(table) == ["ours", "unroll3", "both"]
    assert table["unroll3"] == ("configs/learn/{task}.yaml", ["loss.unroll=3"])
    assert table["both"][1] == ["a=1", "b=2"]


def test_paired_difference_cancels_the_shared_episode_spread():
    """Two predictors whose per-episode errors differ by a constant 1e-3 on episodes spread over
    two orders of magnitude: the paired interval is 0 (the spread cancels), while the difference of
    the two unpaired means would carry the whole spread; a missing value drops its episode."""
    import numpy as np

    a = load_bench_script("acceptance")
    base = [1e-3, 5e-2, 2e-1, 1e-2]
    mine = [v - 1e-3 for v in base]
    d = a.paired_difference(mine, base)
    # differences of float64 values below 0.2: each carries at most one rounding of 0.2
    assert d["n"] == 4 and abs(d["mean"] + 1e-3) < 4 * np.finfo(float).eps * 0.2 and d["ci95"] < 1e-15
    d = a.paired_difference([None, 2.0, 4.0], [1.0, 1.0, 1.0])
    # mean 2, sample std sqrt(2), t(0.975, 1) = 12.706: half-width 12.706 * sqrt(2) / sqrt(2)
    assert d["n"] == 2 and d["mean"] == 2.0 and abs(d["ci95"] - 12.7062047) < 1e-6


def _run(rows: dict, first_frame: int = 1, steps: int = 300) -> dict:
    stat = {"mean": 1.0, "ci95": 0.1, "n": 4, "nonfinite": 0, "applicable": 4}
    preds = {label: {"one_step_mse": dict(stat, mean=v)} for label, v in rows.items()}
    return {"machine": "cpu", "args": {"data": "d", "hands": ["a", "b"], "steps": steps, "epochs": 3, "batch": 8,
                                       "seed": 0, "hand_points": 64},
            "runs": {"push/b": {"train_hands": ["a"], "train_s": {k: 1.0 for k in rows if k != "nothing moves"},
                                "eval": {"episodes": 4, "first_frame": first_frame, "predictors": preds}}}}


def test_merge_unions_the_model_rows_and_keeps_the_baselines_last():
    import pytest

    a = load_bench_script("acceptance")
    m = a.merge_results([_run({"ours": 1.0, "nothing moves": 3.0}), _run({"DPI-Net config": 2.0, "nothing moves": 3.0})],
                        ["x.json", "y.json"])
    preds = m["runs"]["push/b"]["eval"]["predictors"]
    assert list(preds) == ["ours", "DPI-Net config", "nothing moves"]
    assert preds["DPI-Net config"]["one_step_mse"]["mean"] == 2.0 and set(m["runs"]["push/b"]["train_s"]) == {"ours", "DPI-Net config"}
    with pytest.raises(SystemExit, match="other frames"):  # models scored on other windows: no common table
        a.merge_results([_run({"ours": 1.0}), _run({"DPI-Net config": 2.0}, first_frame=3)], ["x", "y"])
    with pytest.raises(SystemExit, match="steps"):  # another budget
        a.merge_results([_run({"ours": 1.0}), _run({"DPI-Net config": 2.0}, steps=600)], ["x", "y"])


def _seed_run(rows: dict, seed: int) -> dict:
    """A run at one seed whose every column of a row has the row's value."""
    a = load_bench_script("acceptance")
    r = _run(rows)
    r["args"]["seed"] = seed
    stat = {"ci95": 0.1, "n": 4, "nonfinite": 0, "applicable": 4}
    r["runs"]["push/b"]["eval"]["predictors"] = {label: {k: dict(stat, mean=v) for k, _ in a.COLUMNS}
                                                 for label, v in rows.items()}
    return r


def test_runs_of_other_seeds_merge_into_seed_rows_with_their_spread():
    """Three seeds of "ours" (1, 2, 6) and of the DPI-Net config (2, 3, 4), a baseline at 5: the
    rows are named by seed, the seed mean and sd are 3 and 2.6458 (sqrt(7)) for ours, 3 and 1 for
    DPI-Net; paired by seed ours - DPI-Net is (-1, -1, +2): mean 0, sd sqrt(3), half-width
    t(0.975, 2) sqrt(3) / sqrt(3) = 4.3027; against the baseline (-4, -3, +1): mean -2."""
    import pytest

    a = load_bench_script("acceptance")
    runs = [_seed_run({"ours": o, "DPI-Net config": d, "nothing moves": 5.0}, s)
            for s, o, d in ((0, 1.0, 2.0), (1, 2.0, 3.0), (2, 6.0, 4.0))]
    m = a.merge_results(runs, ["s0", "s1", "s2"])
    preds = m["runs"]["push/b"]["eval"]["predictors"]
    assert set(preds) == {f"{x} [seed {s}]" for x in ("ours", "DPI-Net config") for s in (0, 1, 2)} | {"nothing moves"}
    assert m["args"]["seeds"] == [0, 1, 2]
    groups = a.seed_groups(preds)
    assert groups["ours"] == {0: "ours [seed 0]", 1: "ours [seed 1]", 2: "ours [seed 2]"}
    s = a.seed_summary(preds, groups["ours"])["one_step_mse"]
    assert s["mean"] == pytest.approx(3.0, abs=1e-15) and s["sd"] == pytest.approx(7 ** 0.5, abs=1e-12)
    assert s["range"] == 5.0 and s["values"] == [1.0, 2.0, 6.0]
    d = a.seed_paired(preds, groups["ours"], groups["DPI-Net config"])["rollout10_emd"]
    assert d["n"] == 3 and abs(d["mean"]) < 1e-15 and d["ci95"] == pytest.approx(4.302652729, abs=1e-8)
    assert a.seed_paired(preds, groups["ours"], "nothing moves")["one_step_mse"]["mean"] == pytest.approx(-2.0)
    text = "\n".join(a.seed_lines(m["runs"]["push/b"]))
    # ours' seed mean 3.0 ties DPI-Net's 3.0: not a win (strictly lower is asked)
    assert "ours: the seed mean beats every other model's seed mean and the baselines on 0 of 5" in text
    assert "3.00e+00 ± 3e+00 [5e+00]" in text
    # one seed alone (plain labels) merges as before, without seed rows
    plain = a.merge_results([_seed_run({"ours": 1.0, "nothing moves": 5.0}, 0),
                             _seed_run({"DPI-Net config": 2.0, "nothing moves": 5.0}, 0)], ["x", "y"])
    assert set(plain["runs"]["push/b"]["eval"]["predictors"]) == {"ours", "DPI-Net config", "nothing moves"}
    assert a.seed_lines(plain["runs"]["push/b"]) == []


def _curve(values: list[float], steps=(300, 600)) -> list[dict]:
    """A learning curve whose every column has value v at its step."""
    a = load_bench_script("acceptance")
    stat = {"ci95": 0.1, "n": 4, "nonfinite": 0, "applicable": 4}
    return [{"epoch": i, "steps": s, "model": {k: dict(stat, mean=v) for k, _ in a.COLUMNS}}
            for i, (s, v) in enumerate(zip(steps, values))]


def test_learning_curves_merge_by_seed_with_their_seed_mean_and_the_baseline_rule():
    """Curves of "ours" at seeds 0 and 1 (6 then 3; 2 then 1) against a baseline at 4: merged they are
    named by seed, their seed mean is 4 then 2 at the steps both have, and a step is bold only
    where it is strictly below the best baseline (4.0 ties, not bold; 2.0 bold)."""
    a = load_bench_script("acceptance")
    runs = []
    for seed, values in ((0, [6.0, 3.0]), (1, [2.0, 1.0])):
        r = _seed_run({"ours": values[-1], "nothing moves": 4.0}, seed)
        r["runs"]["push/b"]["eval"]["curve"] = {"ours": _curve(values)}
        runs.append(r)
    m = a.merge_results(runs, ["s0", "s1"])
    curves = m["runs"]["push/b"]["eval"]["curve"]
    assert set(curves) == {"ours [seed 0]", "ours [seed 1]"}
    mean = a.curve_mean(curves, a.seed_groups(curves)["ours"])
    assert [p["steps"] for p in mean] == [300, 600]
    assert mean[0]["one_step_mse"] == 4.0 and mean[1]["rollout10_emd"] == 2.0
    text = "\n".join(a.curve_lines(m["runs"]["push/b"]))
    assert "Learning curve of ours [seed 0]" in text and "Learning curve of ours, mean over seeds 0, 1" in text
    assert "| 300 | 6.00e+00 |" in text and "| 600 | **3.00e+00** |" in text
    assert "| 300 | 4.00e+00 |" in text and "| 600 | **2.00e+00** |" in text  # the seed mean: a tie is no win
    assert "| best baseline | 4.00e+00 (nothing moves) |" in text
    # steps one seed lacks are left out of the mean; a run without curves has no curve lines
    curves["ours [seed 1]"] = _curve([2.0], steps=(300,))
    assert [p["steps"] for p in a.curve_mean(curves, a.seed_groups(curves)["ours"])] == [300]
    assert a.curve_lines(_seed_run({"ours": 1.0, "nothing moves": 4.0}, 0)["runs"]["push/b"]) == []


def test_the_last_curve_point_is_paired_per_episode_to_the_best_baseline():
    """Per-episode values of the last checkpoint 1 below the baseline's on every episode: the paired
    difference is -1 with a zero interval (significant); 1 above it: significantly worse."""
    a = load_bench_script("acceptance")
    for offset, word in ((-1.0, "(significant)"), (1.0, "(significantly worse)")):
        r = _seed_run({"ours": 1.0, "nothing moves": 4.0}, 0)
        ev = r["runs"]["push/b"]["eval"]
        ev["per_episode"] = {"nothing moves": {k: [4.0, 5.0, 9.0] for k, _ in a.COLUMNS}}
        point = _curve([4.0 + offset])[0]
        point["per_episode"] = {k: [4.0 + offset, 5.0 + offset, 9.0 + offset] for k, _ in a.COLUMNS}
        ev["curve"] = {"ours": [point]}
        text = "\n".join(a.curve_lines(r["runs"]["push/b"]))
        assert f"After 300 steps, paired per episode to the best baseline of each column: one-step MSE {offset:+.2e} ± 0e+00 {word}" in text


def test_runs_trained_on_other_data_merge_when_they_were_evaluated_on_the_same_episodes():
    """A row trained on a larger root merges with one trained on the small root when both read the
    held-out hand from the same --eval-data (the baselines are the same numbers); each row keeps its
    training root, listed under the table. Evaluated on other data: refused, naming it."""
    import pytest

    a = load_bench_script("acceptance")
    base = {b: 3.0 for b in a.BASELINE_LABELS.values()}
    small, large = _seed_run({"ours": 1.0, **base}, 0), _seed_run({"ours, more": 0.5, **base}, 0)
    small["args"].update(data="small", eval_data="large")
    large["args"].update(data="large", eval_data=None)  # no --eval-data: evaluated on its own --data
    small["runs"]["push/b"]["train_data"] = {"ours": "small"}
    large["runs"]["push/b"]["train_data"] = {"ours, more": "large"}
    m = a.merge_results([small, large], ["s.json", "l.json"])
    assert m["runs"]["push/b"]["train_data"] == {"ours": "small", "ours, more": "large"}
    text = a.markdown(m, types.SimpleNamespace(**m["args"]), ["bench/acceptance.py"])
    assert "Training episodes per row: ours: small; ours, more: large." in text
    large["args"]["eval_data"] = "elsewhere"
    with pytest.raises(SystemExit, match="evaluated data"):
        a.merge_results([small, large], ["s.json", "l.json"])
    # runs from before --eval-data (no such key) compare their --data
    old = _seed_run({"DPI-Net config": 2.0, **base}, 0)
    old["args"]["data"] = "large"
    assert "DPI-Net config" in a.merge_results([large | {"args": {**large["args"], "eval_data": None}}, old],
                                               ["l", "o"])["runs"]["push/b"]["eval"]["predictors"]


def test_paired_lines_mark_significant_losses_as_well_as_wins():
    """A row 1 above the baseline on every episode: its paired difference +1 ± 0 is marked
    significantly worse (a loss was printed like a tie before); 1 below: significant."""
    a = load_bench_script("acceptance")
    for offset, word in ((-1.0, "(significant)"), (1.0, "(significantly worse)")):
        r = _seed_run({"ours": 4.0 + offset, "nothing moves": 4.0}, 0)["runs"]["push/b"]
        r["eval"]["per_episode"] = {"nothing moves": {k: [4.0, 5.0, 9.0] for k, _ in a.COLUMNS},
                                    "ours": {k: [4.0 + offset, 5.0 + offset, 9.0 + offset] for k, _ in a.COLUMNS}}
        text = "\n".join(a.paired_lines(r, "ours", ["nothing moves"]))
        assert f"one-step MSE vs nothing moves: {offset:+.2e} ± 0e+00 {word}" in text
