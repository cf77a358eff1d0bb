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
