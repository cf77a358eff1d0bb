"""The one place where Taichi is initialised (process-global backend state).

Entry points (CLI verbs, benchmarks) and the test fixture call `init()`; library code calls
`require()` to get the taichi module after checking that init happened.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Any, Iterator

_STATE: dict[str, Any] = {"arch": None}


def init(arch: str = "auto", debug: bool = False, random_seed: int = 0, **kwargs: Any) -> str:
    """Initialise Taichi once. arch: 'cpu', 'cuda' or 'auto' (cuda if present). Returns the arch used.

    Calling again with the same arch is a no-op; asking for a different arch after init is an error,
    because Taichi fields allocated under the first backend would become invalid.
    """
    import taichi as ti

    want = arch
    if arch == "auto":
        want = "cuda" if _cuda_available() else "cpu"
    if _STATE["arch"] is not None:
        if want != _STATE["arch"]:
            raise RuntimeError(f"taichi already initialised on {_STATE['arch']}; cannot switch to {want}")
        return _STATE["arch"]
    # The offline cache keeps kernel compilation out of every run after the first.
    kwargs.setdefault("offline_cache", True)
    if fast_compile():
        # Taichi's advanced optimisation passes dominate a cold compile: without them a coupled env
        # compiles ~4x faster and steps ~1.8x slower (measured on 2 CPU cores, docs/benchmarks.md):
        # the trade for short runs on a cold cache, not for long data generation
        kwargs.setdefault("advanced_optimization", False)
    if deterministic() and want == "cpu":
        # Taichi's CPU kernels spread a loop over threads, and the float atomics of the MPM
        # particle-to-grid scatter then add in an order that changes from run to run (scenes of one
        # batch diverge by ~1e-9 at first, ~1e-2 rad in a hand joint after an episode): one thread
        # fixes the order. CUDA atomics have no such switch.
        kwargs.setdefault("cpu_max_num_threads", 1)
    kwargs.setdefault("log_level", ti.WARN)
    # $TI_OFFLINE_CACHE_FILE_PATH is read by Taichi itself; passing it again as an argument only made
    # Taichi warn that the variable was "overridden" (by the same value) in every run's log
    ti.init(arch=ti.cuda if want == "cuda" else ti.cpu, debug=debug, random_seed=random_seed,
            default_fp=ti.f32, default_ip=ti.i32, **kwargs)
    _STATE["arch"] = want
    return want


FAST_COMPILE_ENV = "CROSSHAND_TI_FAST_COMPILE"


def fast_compile() -> bool:
    """$CROSSHAND_TI_FAST_COMPILE set to anything but '' or '0': compile kernels without Taichi's
    advanced optimisation (opt-in, for short runs on a cold cache; `make test` sets it;
    docs/benchmarks.md has the figures and the one replay test that does not yet hold under it)."""
    return os.environ.get(FAST_COMPILE_ENV, "0") not in ("", "0")


DETERMINISTIC_ENV = "CROSSHAND_DETERMINISTIC"


def deterministic() -> bool:
    """$CROSSHAND_DETERMINISTIC set to anything but '' or '0': Taichi on the CPU runs its kernels on
    one thread, so a run repeats bit for bit (slower on a machine of several cores)."""
    return os.environ.get(DETERMINISTIC_ENV, "0") not in ("", "0")


@contextmanager
def kernel_build(fast: bool) -> Iterator[None]:
    """Within the block, kernels built for the first time skip Taichi's advanced optimisation
    (fast=True); fast=False leaves the process's setting as it is ($CROSSHAND_TI_FAST_COMPILE). The
    flag is read when a kernel is built, and Taichi's offline cache keys include it, so steps of one
    process can build differently. Initialises Taichi on the CPU if nothing did yet."""
    if not fast:
        yield
        return
    if not initialized():
        init("cpu")
    from taichi.lang import impl

    cfg = impl.current_cfg()
    before = bool(cfg.advanced_optimization)
    cfg.advanced_optimization = False
    try:
        yield
    finally:
        cfg.advanced_optimization = before


def initialized() -> bool:
    return _STATE["arch"] is not None


def arch() -> str | None:
    return _STATE["arch"]


def require():
    """Return the taichi module, initialising on the CPU if nobody did (library use outside the CLI)."""
    import taichi as ti

    if _STATE["arch"] is None:
        init("cpu")
    return ti


# Taichi's limit of 512 field trees per process, and what the engines do about it: crosshand.sim.field_tree.


def device_name() -> str:
    """Human-readable device for benchmark lines."""
    if _STATE["arch"] == "cuda":
        try:
            import torch

            return torch.cuda.get_device_name(0).replace(" ", "_")
        except Exception:  # torch without CUDA: fall back to the arch name
            return "cuda"
    import platform

    return f"cpu-{os.cpu_count()}cores-{platform.machine()}"


def _cuda_available() -> bool:
    try:
        import torch

        return torch.cuda.is_available()
    except Exception:  # no torch: probe taichi's own cuda support lazily
        return False


# ---- taichi, imported on first use ---------------------------------------------------------------
# Materials, effects and the SDF helpers write their kernel hooks as `@ti.func` methods on config
# dataclasses. Importing them (to decode a YAML config, list parameters, check bounds) must not
# import taichi, so those modules take `ti` from here: a stand-in for the taichi module whose
# `ti.func` records the Python function and hands it to the real `taichi.func` the first time a
# kernel reaches it (`ti.template()` in a signature is a marker replaced then), and whose every
# other attribute is the real taichi attribute, imported on first access. Inside a kernel body the
# names resolve to taichi's own objects, so Taichi's AST transformer sees what it always sees.


class _TemplateMarker:
    """`ti.template()` written in a signature before taichi is imported."""


class LazyFunc:
    """A `@ti.func` whose taichi.func wrapping waits for the first kernel that calls it.

    As a class attribute it is a descriptor: `obj.hook` is the real Taichi function bound to obj
    (the first parameter, `self`, is passed as a template, as taichi.func does for methods)."""

    def __init__(self, fn: Any):
        self.fn = fn
        self._real: Any = None
        self.__name__ = getattr(fn, "__name__", "ti_func")
        self.__qualname__ = getattr(fn, "__qualname__", self.__name__)
        self.__doc__ = getattr(fn, "__doc__", None)
        self.__module__ = getattr(fn, "__module__", None)
        self.__wrapped__ = fn

    def real(self) -> Any:
        if self._real is None:
            import inspect

            import taichi

            ann = self.fn.__annotations__
            for k, v in list(ann.items()):
                if isinstance(v, _TemplateMarker):
                    ann[k] = taichi.template()
            params = list(inspect.signature(self.fn).parameters)
            if params and params[0] == "self" and "self" not in ann:
                ann["self"] = taichi.template()  # what taichi.func gives a method's self
            self._real = taichi.func(self.fn)
        return self._real

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        if obj is None:
            return self
        import types

        return types.MethodType(self.real(), obj)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.real()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # _is_taichi_function, func: what taichi asks a ti.func
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.real(), name)


class _LazyTaichi:
    """`from crosshand.sim.backend import ti`: taichi, imported when first used (see above)."""

    @staticmethod
    def func(fn: Any) -> LazyFunc:
        return LazyFunc(fn)

    @staticmethod
    def template() -> _TemplateMarker:
        return _TemplateMarker()

    def __getattr__(self, name: str) -> Any:
        import taichi

        return getattr(taichi, name)

    def __repr__(self) -> str:
        return "<taichi, imported on first use>"


ti: Any = _LazyTaichi()
