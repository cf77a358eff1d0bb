"""Taichi's limit of 512 field trees per process: a clear error before the crash."""
import pytest

from crosshand.core.errors import SimulationError
from crosshand.sim.mpm.testing import lab_config


def test_a_new_model_counts_field_trees_and_a_reused_one_does_not(ti_backend):
    from crosshand.sim import backend, field_tree
    from crosshand.sim.mpm.solver import Solver

    backend.require().sync()  # Taichi's first materialisation makes its root tree: not the model's
    before = field_tree.field_trees()
    s = Solver(lab_config(), batch=1, n_particles=7)  # a size no other test builds: a new model
    after = field_tree.field_trees()
    assert after == before + 1  # every field of the engine in one tree (crosshand.sim.field_tree)
    del s  # its engine is free now: the same model again reuses it and makes no tree
    again = Solver(lab_config(), batch=1, n_particles=7)
    assert again.reused_engine and field_tree.field_trees() == after


def test_too_few_trees_left_is_a_clear_error_not_a_crash(ti_backend, monkeypatch):
    from crosshand.sim import field_tree
    from crosshand.sim.mpm.solver import Solver

    from crosshand.sim.mpm import solver as solver_mod

    keep = Solver(lab_config(), batch=1, n_particles=5)  # built while trees are left
    # pretend the process already used all but the headroom, in engines that live solvers hold (the
    # pool's eviction of free engines, tested in test_field_tree_lifetime.py, finds none to destroy):
    # a NEW model is refused up front ...
    released = []
    monkeypatch.setattr(solver_mod, "release_engines", lambda keep_trees=0: released.append(keep_trees) or 0)
    monkeypatch.setattr(field_tree, "FIELD_TREE_LIMIT", field_tree.field_trees() + field_tree.FIELD_TREE_HEADROOM - 1)
    with pytest.raises(SimulationError, match=r"field trees.*several processes"):
        Solver(lab_config(), batch=1, n_particles=6)
    assert released  # ... after the pool tried to free trees
    # ... while a model whose engine is free is still reused (it makes no tree)
    del keep
    assert Solver(lab_config(), batch=1, n_particles=5).reused_engine
