"""`crosshand deploy`: the resolved config, and bad input as one line."""
from __future__ import annotations

import subprocess
import sys

from crosshand.core.paths import REPO_ROOT


def _run(*args):
    return subprocess.run([sys.executable, "-m", "crosshand.cli", "deploy", *args], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=300)


def test_print_config_resolves_the_preset_with_overrides():
    r = _run("--config", "configs/real/sim_tiny.yaml", "--print-config", "steps=3", "safety.dry_run=true")
    assert r.returncode == 0, r.stderr
    assert "steps: 3" in r.stdout and "dry_run: true" in r.stdout and "backend: sim" in r.stdout


def test_bad_input_is_one_line():
    r = _run("--config", "configs/real/sim_tiny.yaml", "--print-config", "planner.dynamics=oracle")
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert len(lines) == 1 and "planner.dynamics 'oracle'" in lines[0]
    r = _run("--config", "configs/real/sim_tiny.yaml", "--print-config", "no_such_key=1")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1
