"""backend.kernel_build: kernels built inside the block skip Taichi's advanced optimisation, the
process's own setting is restored after it (errors included) and left alone by kernel_build(False)."""
from __future__ import annotations

import pytest

from crosshand.sim.backend import kernel_build


def test_fast_block_turns_the_optimisation_off_and_restores_it(ti_backend):
    from taichi.lang import impl

    cfg = impl.current_cfg()
    before = bool(cfg.advanced_optimization)
    for start in (True, False):
        cfg.advanced_optimization = start
        with kernel_build(True):
            assert cfg.advanced_optimization is False
        assert cfg.advanced_optimization is start          # restored, whatever it was
        with kernel_build(False):
            assert cfg.advanced_optimization is start      # the process's own setting, untouched
    with pytest.raises(RuntimeError, match="boom"):
        with kernel_build(True):
            raise RuntimeError("boom")
    assert cfg.advanced_optimization is False               # restored on an error too (set False above)
    cfg.advanced_optimization = before


def test_kernels_built_inside_are_cached_as_fast_builds(ti_backend, tmp_path):
    """Taichi keys its offline cache by the build settings: a kernel built inside the block is a
    fast build (the same key as a process started with $CROSSHAND_TI_FAST_COMPILE=1), not the
    optimised one. Checked in fresh interpreters on an empty offline cache."""
    import os
    import subprocess
    import sys

    child = r"""
import sys
from crosshand.sim import backend
backend.init("cpu")
import taichi as ti
from crosshand.sim.backend import kernel_build
x = ti.field(ti.f32, 8)
@ti.kernel
def k(a: ti.f32):
    for i in x:
        x[i] = ti.sin(a * i) + a
with kernel_build(sys.argv[1] == "block"):
    k(0.5)
"""

    script, cache = tmp_path / "child.py", tmp_path / "ti_cache"
    script.write_text(child)   # Taichi reads a kernel's source from its file

    def cached_after(mode: str, fast_env: str) -> set[str]:
        env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(cache), CROSSHAND_TI_FAST_COMPILE=fast_env)
        r = subprocess.run([sys.executable, str(script), mode], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        return {p.name for p in cache.glob("*.tic")}

    fast_block = cached_after("block", "0")
    assert fast_block
    assert cached_after("plain", "1") == fast_block          # the same build as a fast-compile process
    assert cached_after("plain", "0") > fast_block            # the optimised build is another entry
