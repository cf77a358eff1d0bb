"""Shared fixtures. Taichi is initialised once per test session, on the CPU unless CROSSHAND_TEST_ARCH says otherwise."""
from __future__ import annotations

import os

import pytest

# An absent hand asset skips the test that needs it (with the reason) instead of erroring.
pytest_plugins = ["support.asset_skip"]


def _cuda() -> bool:
    try:
        import torch

        return torch.cuda.is_available()
    except Exception:
        return False


def pytest_collection_modifyitems(config, items):
    if _cuda():
        return
    skip = pytest.mark.skip(reason="needs CUDA")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def ti_backend():
    """Initialise taichi (the only place tests do). Returns the arch string."""
    from crosshand.sim import backend

    return backend.init(os.environ.get("CROSSHAND_TEST_ARCH", "cpu"))


@pytest.fixture(scope="module")
def isolated_cache(tmp_path_factory):
    """A fresh $CROSSHAND_CACHE for one test module, so generated hands and caches are built anew."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CROSSHAND_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture
def one_torch_thread():
    """One intra-op torch thread: on a shared 2-core machine oversubscribed threads make small graphs
    ~20x slower."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

