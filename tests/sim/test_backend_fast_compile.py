"""The fast-compile switch: read from the environment, and handed to Taichi as
advanced_optimization=False only when set (checked on the keyword arguments init passes)."""
from __future__ import annotations

import pytest

from crosshand.sim import backend


@pytest.mark.parametrize("value,fast", [("1", True), ("yes", True), ("0", False), ("", False), (None, False)])
def test_fast_compile_reads_the_environment(monkeypatch, value, fast):
    if value is None:
        monkeypatch.delenv(backend.FAST_COMPILE_ENV, raising=False)
    else:
        monkeypatch.setenv(backend.FAST_COMPILE_ENV, value)
    assert backend.fast_compile() is fast


@pytest.mark.parametrize("value,want", [("1", False), ("0", None)])
def test_init_passes_advanced_optimization_only_when_fast(monkeypatch, value, want):
    import taichi as ti

    seen = {}
    monkeypatch.setenv(backend.FAST_COMPILE_ENV, value)
    monkeypatch.setattr(backend, "_STATE", {"arch": None})
    monkeypatch.setattr(ti, "init", lambda **kw: seen.update(kw))
    assert backend.init("cpu") == "cpu"
    assert seen.get("advanced_optimization") is want and seen["offline_cache"] is True


@pytest.mark.parametrize("value,arch,want", [("1", "cpu", 1), ("0", "cpu", None), ("1", "cuda", None)])
def test_deterministic_runs_cpu_kernels_on_one_thread(monkeypatch, value, arch, want):
    # the thread count is what fixes the order of the float atomics' additions on the CPU; CUDA has
    # no such switch, so nothing is passed there
    import taichi as ti

    seen = {}
    monkeypatch.setenv(backend.DETERMINISTIC_ENV, value)
    monkeypatch.setattr(backend, "_STATE", {"arch": None})
    monkeypatch.setattr(ti, "init", lambda **kw: seen.update(kw))
    assert backend.init(arch) == arch
    assert seen.get("cpu_max_num_threads") == want


def test_one_thread_repeats_a_batched_scatter_bit_for_bit(tmp_path):
    """Two scenes of one batch scattered into a grid with float atomics, in fresh interpreters: under
    $CROSSHAND_DETERMINISTIC the two runs are bitwise equal (the same additions in the same order)."""
    import os
    import subprocess
    import sys

    child = r"""
import sys
import numpy as np
from crosshand.sim import backend
backend.init("cpu")
import taichi as ti
n, g = 200000, 64
x = ti.field(ti.f32, (2, n)); grid = ti.field(ti.f32, (2, g))
x.from_numpy(np.random.default_rng(0).uniform(0, 1, (2, n)).astype(np.float32))
@ti.kernel
def scatter():
    for b, i in x:
        grid[b, ti.cast(x[b, i] * g, ti.i32) % g] += x[b, i] * 1.000001
scatter()
sys.stdout.write(grid.to_numpy().tobytes().hex())
"""
    script = tmp_path / "child.py"
    script.write_text(child)  # Taichi reads a kernel's source from its file
    env = dict(os.environ, CROSSHAND_DETERMINISTIC="1", TI_OFFLINE_CACHE_FILE_PATH=str(tmp_path / "ti"))
    runs = []
    for _ in range(2):
        r = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        runs.append(r.stdout)
    assert runs[0] and runs[0] == runs[1]
