"""The demo's per-step kernel build mode: compile-bound steps build without Taichi's advanced
optimisation (crosshand.sim.backend.kernel_build), the run-bound diagnosis keeps the process's setting."""
from __future__ import annotations

import pytest

from crosshand.core.errors import ConfigError
from crosshand.pipeline.config import DemoConfig
from crosshand.pipeline.run import STEPS


def test_default_builds_data_and_planning_fast_and_checks_the_names():
    cfg = DemoConfig()
    taichi = {s.key for s in STEPS if s.taichi}
    assert taichi == {"1_data", "3_plan", "4_diagnose"}
    assert set(cfg.fast_compile) == {"1_data", "3_plan"}
    cfg.fast_compile = ["2_train"]
    with pytest.raises(ConfigError, match="fast_compile"):
        cfg.validate()
