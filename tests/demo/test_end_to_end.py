"""The real demo at its smallest knobs: every step runs through the project's tools, the index
links outputs that exist, and a second run skips every step. Minutes on a 2-core CPU (taichi
compiles the envs and the diagnosis engine, SAPIEN loads three hands): slow."""
from __future__ import annotations

import json
import re

import pytest

SMALLEST = ["sim.hands=[ability]", "sim.tasks=[plasticine]", "sim.episodes=2", "sim.steps_per_primitive=3",
            "measured.episodes=4", "measured.steps_per_primitive=4", "measured.camera_pixels=[128, 96]",
            "measured.points=150", "train.epochs=1", "train.steps_per_epoch=2", "train.batch_size=4",
            "train.hidden=16", "train.resample_points=100", "train.horizons=[2]", "plan.samples=4",
            "plan.iterations=1", "plan.replans=1", "diagnose.shortlist=1", "diagnose.max_rounds=1",
            "progress=false", "min_free_disk_mb=10"]


@pytest.mark.slow
def test_smallest_demo_runs_every_step_and_resumes(tmp_path):
    from crosshand.core.paths import REPO_ROOT
    from crosshand.pipeline.config import load_demo_config
    from crosshand.pipeline.run import STEPS, run_demo

    out = tmp_path / "demo"
    cfg = load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), SMALLEST + [f"out={out}"])
    lines: list[str] = []
    index = run_demo(cfg, log=lines.append)
    html = index.read_text()
    for step in STEPS:
        rec = json.loads((out / step.key / "step.json").read_text())
        assert rec["wall_s"] > 0 and rec["figures"], step.key
        for rel in rec["outputs"].values():
            assert (out / rel).exists(), rel
            assert rel in html, rel                     # every output is linked from the index
        assert "verdict" in rec["figures"] or step.key == "1_data"
    assert (out / "4_diagnose" / "report.html").stat().st_size > 10_000
    assert list((out / "3_plan" / "cotrain").glob("step_*.png"))
    # the human-only model never saw the simulated data: its training summary lists one source
    summary = json.loads((out / "2_train" / "human_only" / "summary.json").read_text())
    assert [s["domain"] for s in summary["sources"]] == ["real"]
    for href in re.findall(r"href='([^']+)'", html):
        assert (out / href).exists(), href
    # the story, not just the files: SNR, both models' measured Chamfer and their paired difference,
    # the renders, the diagnosis' answer scored against the labels, every verdict on the page
    from crosshand.pipeline.story import story_gaps

    assert story_gaps(out) == []
    assert not any("the index lacks" in x for x in lines), lines
    render = json.loads((out / "3_plan" / "step.json").read_text())["outputs"]["human_only final render"]
    moved = out / "moved.png"
    (out / render).rename(moved)                        # a broken folder is caught
    assert any("no final render of the human_only run" in g for g in story_gaps(out))
    moved.rename(out / render)
    lines.clear()
    run_demo(cfg, log=lines.append)
    assert sum("skipped" in x for x in lines) == len(STEPS), lines
