"""Import a script of bench/ (not a package: the scripts run as `python bench/x.py`) as a module."""
from __future__ import annotations

import importlib.util
import types

from crosshand.core.paths import REPO_ROOT


def load_bench_script(name: str) -> types.ModuleType:
    """bench/<name>.py, executed as a fresh module named `bench_<name>`."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", REPO_ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
