"""story_gaps: a finished demo folder that tells the whole story has no gaps, and each way of
breaking one (a figure gone, a number not finite, a render or report missing, a verdict or link
left off the page) is named. The folder is made of hand-written step records with the figure
names the real steps write, rendered by the real index writer."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from crosshand.pipeline.index import render_index
from crosshand.pipeline.story import REPORT_MIN_BYTES, story_gaps


def _records(out: Path) -> list[dict]:
    def rec(key, figures, outputs):
        for rel in outputs.values():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            (out / rel).write_bytes(b"x" * (REPORT_MIN_BYTES + 1))
        return {"key": key, "title": key, "wall_s": 1.0, "cpu_s": 1.0, "figures": figures, "outputs": outputs,
                "notes": []}
    return [
        rec("1_data", {"measured object motion / observation noise": {"human/plasticine": 1.68}},
            {"measured data": "1_data/measured"}),
        rec("2_train", {"co-trained (sim + measured): held-out measured 4-step Chamfer (4 episodes)":
                        {"model": "5.75 ± 0.20 mm"},
                        "measured (human) only: held-out measured 4-step Chamfer (4 episodes)": {"model": "5.61 ± 0.36 mm"},
                        "paired difference (the same held-out episodes)":
                        "co-trained minus measured-only, paired over 4 held-out episodes: +0.15 +- 0.21 mm",
                        "verdict": "co-trained does not beat measured-only"},
            {"cotrain checkpoint": "2_train/cotrain/best.pt"}),
        rec("3_plan", {"co-trained (sim + measured): Chamfer / EMD, start -> end [mm]": "8.47 / 6.1 -> 9.51 / 7.0",
                       "the target's own scale: two samplings of the letter / the letter vs the unpressed slab [mm]":
                       "7.07 / 7.69", "verdict": "lower for: none"},
            {"cotrain final render": "3_plan/cotrain/step_2.png", "human_only final render": "3_plan/human_only/step_2.png"}),
        rec("4_diagnose", {"answer": "missing effect(s): floor_friction",
                           "RMS error, model as given -> with the effect added [mm]": "4.005 -> 3.469",
                           "scored against the sealed labels": "the hidden effect was named",
                           "verdict": "floor_friction added: the error falls"},
            {"report.html": "4_diagnose/report.html"}),
    ]


def _write(out: Path, records: list[dict]) -> None:
    for r in records:
        (out / r["key"]).mkdir(parents=True, exist_ok=True)
        (out / r["key"] / "step.json").write_text(json.dumps(r))
    (out / "demo_config.yaml").write_text("{}")   # the runner writes it beside the page, which links it
    render_index(out, records, "{}", 2, 4.0)


def test_a_complete_folder_has_no_gaps_and_each_break_is_named(tmp_path):
    out = tmp_path / "demo"
    recs = _records(out)
    _write(out, recs)
    assert story_gaps(out) == []

    (out / "3_plan" / "human_only" / "step_2.png").unlink()
    gaps = story_gaps(out)
    assert any("no final render of the human_only run" in g for g in gaps)
    assert any("links 3_plan/human_only/step_2.png, which does not exist" in g for g in gaps)

    broken = json.loads(json.dumps(recs))
    del broken[0]["figures"]["measured object motion / observation noise"]
    broken[1]["figures"]["paired difference (the same held-out episodes)"] = "no held-out measured episode"
    broken[2]["figures"]["co-trained (sim + measured): Chamfer / EMD, start -> end [mm]"] = "nan -> nan"
    broken[3]["figures"]["answer"] = ""
    _write(out, broken)
    (out / "3_plan" / "human_only" / "step_2.png").write_bytes(b"x")
    gaps = story_gaps(out)
    for needle in ("1_data: no figure for the measured signal / noise", "2_train: no paired",
                   "3_plan: the figure for the co-trained plan's Chamfer", "4_diagnose: no answer"):
        assert any(needle in g for g in gaps), (needle, gaps)
    assert len(gaps) == 4, gaps


def test_a_verdict_or_link_missing_from_the_page_and_a_thin_report_are_named(tmp_path):
    out = tmp_path / "demo"
    recs = _records(out)
    _write(out, recs)
    page = (out / "index.html").read_text()
    (out / "index.html").write_text(page.replace("floor_friction added: the error falls", "")
                                    .replace("href='2_train/cotrain/best.pt'", "href='1_data/measured'"))
    (out / "4_diagnose" / "report.html").write_bytes(b"<html></html>")
    gaps = story_gaps(out)
    assert any("4_diagnose: its verdict is not on the index page" in g for g in gaps)
    assert any("cotrain checkpoint (2_train/cotrain/best.pt) is not linked" in g for g in gaps)
    assert any("the report is missing or nearly empty" in g for g in gaps)
    (out / "2_train" / "step.json").unlink()
    assert any("2_train: no step record" in g for g in story_gaps(out))


@pytest.mark.parametrize("value,finite", [("5.75 ± 0.20 mm", True), ({"a": 1.68}, True), ("nan mm", False),
                                          ({"a": float(np.inf)}, False), ("none", False)])
def test_a_figure_counts_only_with_finite_numbers(tmp_path, value, finite):
    out = tmp_path / "demo"
    recs = _records(out)
    recs[0]["figures"]["measured object motion / observation noise"] = value
    _write(out, recs)
    assert (story_gaps(out) == []) is finite
