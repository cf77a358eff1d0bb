"""The demo's orchestration (crosshand.pipeline.run / steps / index) with cheap stand-in steps:
resume skips complete steps, a missing output or --force reruns them, a failed step leaves the
finished ones and the index, changed knobs are refused, missing disk or libraries are one line.
The real steps at their smallest scale run in test_end_to_end.py (slow)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.pipeline.config import DemoConfig
from crosshand.pipeline.run import MissingRequirement, check_dependencies, check_disk, run_demo
from crosshand.pipeline.steps import Step, StepResult

CHROMIUM = "/usr/bin/chromium"


def _png(path: Path) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.zeros((120, 400, 3), np.uint8)
    img[..., 0] = 230  # saturated red: visible in a screenshot only if the page loaded the image
    Image.fromarray(img).save(path)


def _steps(calls: dict[str, int], fail_second: bool = False) -> list[Step]:
    def first(ctx):
        calls["first"] = calls.get("first", 0) + 1
        f = ctx.folder("a_first") / "numbers.txt"
        f.write_text("1 2 3")
        return StepResult(figures={"count": 3, "verdict": "three numbers"}, outputs={"numbers": ctx.rel(f)},
                          notes=["made three numbers"])

    def second(ctx):
        calls["second"] = calls.get("second", 0) + 1
        if fail_second:
            raise RuntimeError("second step broke")
        prev = ctx.records["a_first"]["figures"]["count"]   # a step reads the records of the steps before
        png = ctx.folder("b_second") / "picture.png"
        _png(png)
        return StepResult(figures={"from first": prev}, outputs={"picture": ctx.rel(png)})

    return [Step("a_first", "First step", first, ("sim",)), Step("b_second", "Second step", second, ("train",), ("a_first",))]


def _cfg(tmp_path: Path, **kw) -> DemoConfig:
    return DemoConfig(out=str(tmp_path / "demo"), progress=False, min_free_disk_mb=0.0, **kw)


def test_resume_skips_complete_steps_and_reruns_incomplete_or_forced(tmp_path):
    calls: dict[str, int] = {}
    cfg = _cfg(tmp_path)
    index = run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 1, "second": 1}
    text = index.read_text()
    for needle in ("First step", "Second step", "three numbers", "a_first/numbers.txt", "b_second/picture.png",
                   "made three numbers"):
        assert needle in text, needle
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 1, "second": 1}                   # both complete: skipped
    assert "skipped (complete from an earlier run)" in index.read_text()
    (tmp_path / "demo" / "b_second" / "picture.png").unlink()   # an output gone: that step is incomplete
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 1, "second": 2}
    (tmp_path / "demo" / "a_first" / "numbers.txt").unlink()    # the first again: it and the steps after it
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 2, "second": 3}
    run_demo(cfg, force=True, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 3, "second": 4}


def test_a_failed_step_keeps_the_finished_ones_and_the_index(tmp_path):
    calls: dict[str, int] = {}
    cfg = _cfg(tmp_path)
    with pytest.raises(RuntimeError, match="second step broke"):
        run_demo(cfg, steps=_steps(calls, fail_second=True), log=lambda s: None)
    out = tmp_path / "demo"
    assert (out / "a_first" / "step.json").is_file()
    assert not (out / "b_second" / "step.json").exists()        # no record: not complete
    assert "First step" in (out / "index.html").read_text()
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)       # the re-run finishes only what is left
    assert calls == {"first": 1, "second": 2}
    # a step cut off with other knobs starts afresh, not on top of the other knobs' partial outputs
    cfg.train.epochs = 9
    (out / "b_second" / "step.json").unlink()
    (out / "b_second" / "partial.tmp").write_text("from the other knobs")
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 1, "second": 3} and not (out / "b_second" / "partial.tmp").exists()


def test_changed_knobs_redo_their_step_and_the_later_ones_only(tmp_path):
    calls: dict[str, int] = {}
    cfg = _cfg(tmp_path)
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    cfg.train.epochs = 7                      # only the second step depends on train.*
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 1, "second": 2}
    cfg.sim.episodes = 7                      # the first step's knobs: it and every step after it
    lines: list[str] = []
    run_demo(cfg, steps=_steps(calls), log=lines.append)
    assert calls == {"first": 2, "second": 3}
    assert any("made with other sim knobs" in x for x in lines), lines
    cfg.plan.samples = 3                      # no step here depends on plan.*
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 2, "second": 3}


def test_a_changed_kernel_build_mode_redoes_that_taichi_step_only(tmp_path):
    """fast_compile changes a Taichi step's outputs at float level (unoptimised kernels round
    differently): toggling it for a step redoes that step and those reading it; toggling it for
    another step, or for a step that builds no kernels, redoes nothing."""
    calls: dict[str, int] = {}

    def make(key):
        def run(ctx):
            calls[key] = calls.get(key, 0) + 1
            f = ctx.folder(key) / "out.txt"
            f.write_text(key)
            return StepResult(outputs={"out": ctx.rel(f)})
        return run

    # keyed as the real data step (fast_compile names real steps); the second builds no kernels
    steps = [Step("1_data", "Data", make("1_data"), ("sim",), taichi=True),
             Step("2_train", "Train", make("2_train"), ("train",), ("1_data",))]
    cfg = _cfg(tmp_path)
    assert "1_data" in cfg.fast_compile
    run_demo(cfg, steps=steps, log=lambda s: None)
    assert calls == {"1_data": 1, "2_train": 1}
    cfg.fast_compile = ["3_plan"]             # the data step now builds optimised kernels
    lines: list[str] = []
    run_demo(cfg, steps=steps, log=lines.append)
    assert calls == {"1_data": 2, "2_train": 2}
    assert any("made with other fast_compile knobs" in x for x in lines), lines
    cfg.fast_compile = []                     # only another step's mode changed
    run_demo(cfg, steps=steps, log=lambda s: None)
    assert calls == {"1_data": 2, "2_train": 2}


def test_disk_and_dependency_errors_are_one_line(tmp_path):
    with pytest.raises(MissingRequirement) as e:
        check_disk(tmp_path / "not" / "yet", need_mb=1e12)
    assert "free disk" in str(e.value) and "\n" not in str(e.value)
    assert check_disk(tmp_path / "not" / "yet", need_mb=0.0) > 0
    with pytest.raises(MissingRequirement) as e:
        check_dependencies({"json": "json", "no_such_module_for_the_demo": "no-such-dist"})
    msg = str(e.value)
    assert "no_such_module_for_the_demo" in msg and "no-such-dist" in msg and "json" not in msg.split("(")[0]
    assert "\n" not in msg
    check_dependencies()   # everything the real steps import is installed here


def test_cli_prints_one_line_and_writes_nothing_when_the_disk_is_short(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "crosshand.cli", "demo", "--out", str(out), "min_free_disk_mb=1e12"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("crosshand demo: error: not enough free disk"), r.stderr
    assert not out.exists()


def test_preset_decodes_and_refuses_a_seen_planning_hand(tmp_path):
    from crosshand.core.paths import REPO_ROOT
    from crosshand.pipeline.config import load_demo_config

    cfg = load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), ["sim.episodes=2"])
    assert cfg.sim.episodes == 2 and cfg.plan.hand not in cfg.sim.hands
    with pytest.raises(ConfigError, match="neither model saw"):
        load_demo_config(str(REPO_ROOT / "configs" / "demo" / "default.yaml"), ["sim.hands=[ability, xhand]"])


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is absent (Debian: apt-get install chromium)")
def test_index_renders_in_headless_chromium_with_its_pictures(tmp_path):
    from PIL import Image

    index = run_demo(_cfg(tmp_path), steps=_steps({}), log=lambda s: None)
    shot = tmp_path / "shot.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--virtual-time-budget=5000", "--window-size=1200,1600", f"--screenshot={shot}", index.as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (1600, 1200)
    red = (img[..., 0] > 200) & (img[..., 1] < 40) & (img[..., 2] < 40)
    # the step's 400 x 120 picture is drawn inline (a broken link would leave no red at all)
    assert red.sum() > 0.8 * 400 * 120, red.sum()
    dark = (img.max(axis=2) < 100).mean()   # text of the table is drawn too
    assert dark > 0.002, dark


def test_preset_bootstrap_refits_decode_and_a_single_refit_is_refused():
    # the demo turns the parametric-bootstrap correction off for its time budget; a refit count
    # of 1 has no spread to read an interval from and must be refused before any step runs
    from crosshand.core.paths import REPO_ROOT
    from crosshand.pipeline.config import load_demo_config

    preset = str(REPO_ROOT / "configs" / "demo" / "default.yaml")
    assert load_demo_config(preset, []).diagnose.bootstrap_refits == 0
    assert load_demo_config(preset, ["diagnose.bootstrap_refits=3"]).diagnose.bootstrap_refits == 3
    with pytest.raises(ConfigError, match="bootstrap_refits"):
        load_demo_config(preset, ["diagnose.bootstrap_refits=1"])


def test_an_edited_preset_redoes_the_step_that_names_it(tmp_path):
    """A step's knobs include the contents of the YAML files its config sections name, and of the
    files those name: editing a preset (not the demo config) redoes the step; an untouched one skips."""
    calls: dict[str, int] = {}
    inner = tmp_path / "inner.yaml"
    inner.write_text("dx: 0.01\n")
    outer = tmp_path / "outer.yaml"
    outer.write_text(f"env: {inner}\nsteps: 3\n")
    cfg = _cfg(tmp_path)
    cfg.sim.preset = str(outer)                # the first step's section names the outer preset
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 1, "second": 1}
    outer.write_text(f"env: {inner}\nsteps: 4\n")
    lines: list[str] = []
    run_demo(cfg, steps=_steps(calls), log=lines.append)
    assert calls == {"first": 2, "second": 2}
    assert any("made with other preset files knobs" in x for x in lines), lines
    inner.write_text("dx: 0.02\n")             # a file the preset names, one level down
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 3, "second": 3}
    inner.write_text("# a comment and another layout\ndx:   0.02\n")   # the same content: skipped
    run_demo(cfg, steps=_steps(calls), log=lambda s: None)
    assert calls == {"first": 3, "second": 3}
