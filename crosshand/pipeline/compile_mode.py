"""Which demo steps compile their Taichi kernels without the advanced optimisation passes.

A cold demo compiles one MPM solver model per scene it simulates (the robots' and the measured
hand's plasticine scenes in step 1, the planning hand's in step 3, the diagnosis model in step 4),
each a full build of the substep kernel. Measured on a cold cache (bench/compile.py --demo, this
2-core CPU): step 1 spent 117 of its 162 CPU s building kernels and step 3 45 of 54 s, while the
diagnosis spent 50 of 415 s (it steps its one model for minutes). Taichi's advanced optimisation
passes are most of a build: without them a model builds in ~0.3x the time and steps ~1.45x slower
(docs/benchmarks.md, "Cold compile vs run time"). So the compile-bound steps build fast and the
run-bound diagnosis keeps the optimised build.

The flag is read when a kernel is built, so it can change between steps of one process; kernels
built under either setting are cached separately by Taichi (its offline cache key includes it).
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator


@contextmanager
def kernel_build(fast: bool) -> Iterator[None]:
    """Within the block, kernels built for the first time skip Taichi's advanced optimisation
    (fast=True); fast=False leaves the process's setting as it is ($CROSSHAND_TI_FAST_COMPILE,
    crosshand.sim.backend). Initialises Taichi on the CPU if nothing did yet (the demo's arch)."""
    if not fast:
        yield
        return
    from crosshand.sim import backend

    if not backend.initialized():
        backend.init("cpu")
    from taichi.lang import impl

    cfg = impl.current_cfg()
    before = bool(cfg.advanced_optimization)
    cfg.advanced_optimization = False
    try:
        yield
    finally:
        cfg.advanced_optimization = before
