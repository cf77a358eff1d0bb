"""Shared fixtures. Taichi is initialised once per test session, on the CPU unless CROSSHAND_TEST_ARCH says otherwise."""
from __future__ import annotations

import os

import pytest

# An absent hand asset skips the test that needs it (with the reason) instead of erroring; with
# $CROSSHAND_TEST_TIMES set, each process records its modules' CPU and wall times (support/unit_times.py).
pytest_plugins = ["support.asset_skip", "support.unit_times"]


def _cuda() -> bool:
    try:
        import torch

        return torch.cuda.is_available()
    except Exception:
        return False


# Modules that build the same compiled solver model. A model's kernels compile once per process (a
# cold compile costs 10-30 s of CPU; a later solver of the same model reuses them), so under
# pytest-xdist (`make test` runs `-n 2 --dist loadfile`) these modules go to one worker instead of
# compiling the model on both (see pytest_xdist_make_scheduler).
SHARED_MODEL_MODULES = {
    # configs/envs/plasticine_tiny.yaml, Ability hand, one scene
    "plasticine_tiny": ("tests/sim/envs/test_envs_plasticine.py", "tests/sim/envs/test_envs_placement.py",
                        "tests/sim/coupling/test_coupling_press.py", "tests/sim/coupling/test_coupling_stall.py",
                        "tests/real/test_deploy.py"),
    # crosshand.sim.mpm.testing.lab_config() at one, two and three scenes
    "lab_config": ("tests/sim/mpm/test_mpm_batch.py", "tests/sim/mpm/test_mpm_physics.py",
                   "tests/sim/mpm/test_mpm_errors.py", "tests/sim/mpm/test_mpm_layout.py",
                   "tests/sim/mpm/test_mpm_parity.py", "tests/sim/effects/test_effects_basic.py",
                   "tests/sim/materials/test_materials_particle_inputs.py", "tests/cli/test_mpm_cli.py"),
}
_GROUP_OF_MODULE = {m: g for g, mods in SHARED_MODEL_MODULES.items() for m in mods}

# The longest units of work, longest first (per-unit CPU time of a cold `make test`, measured with
# support/unit_times.py: CPU, because on this shared machine wall times say more about the others'
# load than about the tests). They are handed out before all others, so the two workers do not end
# with one of them alone on a long module while the other idles (longest-first scheduling); units
# not listed follow in xdist's own order. A stale list costs only balance, never a test.
LONGEST_FIRST = ("tests/diagnose/test_fast_benchmark.py", "plasticine_tiny", "lab_config",
                 "tests/learn/test_learn_ddp.py", "tests/learn/test_learn_train.py", "tests/learn/test_learn_sweep.py",
                 "tests/sim/effects/test_effects_walls.py", "tests/sim/effects/colliders/test_colliders_physics.py",
                 "tests/sim/effects/test_effects_contract.py", "tests/learn/test_learn_model.py",
                 "tests/sim/materials/test_materials_template.py", "tests/plan/test_plan_reach.py",
                 "tests/real/test_perception_object.py", "tests/sim/effects/colliders/test_colliders_config.py",
                 "tests/sim/generate/test_generate.py", "tests/learn/test_learn_physics_prior.py")


@pytest.hookimpl(optionalhook=True)  # a pytest-xdist hook: ignored where xdist is not installed
def pytest_xdist_make_scheduler(config, log):
    """`--dist loadfile`, with the modules of one SHARED_MODEL_MODULES entry as one unit of work.
    (Why not xdist's own `loadgroup`: it renames test ids, which pytest 9 no longer lets it do.)"""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class SharedModelScheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return _unit_of(nodeid)

    # units in collection order, which pytest_collection_modifyitems sorts longest first (xdist's
    # default orders them by test count, which puts a module of three long tests last)
    config.option.loadscopereorder = False
    return SharedModelScheduling(config, log)


def _unit_of(nodeid: str) -> str:
    """The unit of work of a test: its SHARED_MODEL_MODULES group, else its module."""
    module = nodeid.split("::", 1)[0]
    return _GROUP_OF_MODULE.get(module, module)


def pytest_collection_modifyitems(config, items):
    rank = {unit: i for i, unit in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(_unit_of(item.nodeid), len(rank)))  # stable: the rest keep their order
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

