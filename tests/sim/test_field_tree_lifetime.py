"""An engine's fields live in one Taichi field tree, freed when the engine leaves the pool
(crosshand.sim.field_tree), so a process may build any number of distinct models.

Scenarios that destroy trees run in a child process (tests/sim/field_tree_worker.py): a Taichi
crash (it segfaults on its 513th tree) then fails the test instead of killing pytest, and the
compiled kernels Taichi drops when a tree is destroyed are not those of this process's tests.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

WORKER = Path(__file__).resolve().parent / "field_tree_worker.py"


def _worker(tmp_path: Path, scenario: str, state: bool = False, timeout: int = 600) -> tuple[dict, Path]:
    out, npz = tmp_path / f"{scenario.replace(':', '_')}.json", tmp_path / f"{scenario.replace(':', '_')}.npz"
    env = dict(os.environ, CROSSHAND_DETERMINISTIC="1")  # one CPU thread: float atomics in one order
    cmd = [sys.executable, str(WORKER), scenario, str(out)] + ([str(npz)] if state else [])
    run = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, f"{scenario}: exit {run.returncode} (negative: killed by a signal)\n{run.stderr[-3000:]}"
    return json.loads(out.read_text()), npz


def test_writes_wait_for_the_tree_and_every_field_of_a_block_shares_it(ti_backend):
    from crosshand.sim import backend, field_tree

    ti = backend.require()
    ti.sync()  # Taichi's first materialisation makes its root tree: not one of ours
    before = field_tree.field_trees()
    with field_tree.collect("two fields") as tree:
        a = field_tree.alloc().field(ti.f32, 4)
        b = field_tree.alloc().vector(3, ti.i32, (2,))
        field_tree.put(a, np.arange(4, dtype=np.float32))
        field_tree.fill(b, 7)
        assert not tree.finalized  # (a write now would make Taichi refuse the unfinished tree)
    assert field_tree.field_trees() == before + 1  # one tree for both fields, the writes done on leaving
    assert a.to_numpy().tolist() == [0.0, 1.0, 2.0, 3.0] and b.to_numpy().tolist() == [[7, 7, 7]] * 2
    assert field_tree.alloc().__class__.__name__ == "_ImplicitRoot"  # outside a block: Taichi's root


def test_600_trees_made_and_destroyed_in_turn_reuse_one_id(tmp_path):
    report, _ = _worker(tmp_path, "ids")
    # Taichi hands a destroyed id to the next tree: 600 > 512 trees without a crash, and the
    # process never holds more than the implicit root's tree and the one being used
    assert report["distinct_ids"] == 1 and report["end"] <= report["start"] + 1


def test_a_released_engine_raises_on_use_and_an_aborted_build_leaves_nothing(tmp_path):
    report, _ = _worker(tmp_path, "closed")
    assert report["trees_freed"] == 1
    errors = report["errors"]
    for use in ("step", "get_state", "set_param"):
        assert errors[use] and "closed" in errors[use], use
    for use in ("engine.substep", "material.set_param", "effect.set_active"):
        assert errors[use] and "destroyed" in errors[use], use
    # after the aborted build a new engine is built and its fields are written and read back
    assert report["rebuilt_reused"] is False
    assert report["rebuilt_x0"] == pytest.approx([0.05, 0.05, 0.05], abs=1e-8)


@pytest.mark.slow
def test_a_model_built_after_evictions_equals_one_of_a_fresh_process(tmp_path):
    # the pool's limit lowered from 512 to 40 trees: it must evict (least recently used first)
    # several times in 12 models, and the probe model then takes a freed tree id
    evicted, npz = _worker(tmp_path, "evict:12:40", state=True)
    assert evicted["engines_left"] < 12 and evicted["peak_live"] <= 40 - 32 + 1
    assert evicted["high"] <= 40 - 32 + 2 and evicted["probe_tree_reused"]
    _, fresh_npz = _worker(tmp_path, "fresh", state=True)
    after, fresh = np.load(npz), np.load(fresh_npz)
    assert fresh["x"].shape == after["x"].shape and np.abs(fresh["v"][0, :40]).max() > 1e-3  # a moving block
    if evicted["arch"] == "cpu":
        # pure same-arch determinism: the same kernels on one CPU thread in both processes, so a
        # stale or misplaced field after the evictions would show as any difference at all
        for k in ("x", "v", "C", "F"):
            np.testing.assert_array_equal(after[k], fresh[k], err_msg=k)
    else:
        pytest.skip("CUDA float atomics add in a varying order: no bitwise comparison off the CPU")


@pytest.mark.slow
def test_many_more_distinct_models_than_12_tree_engines_allowed(tmp_path):
    # 60 distinct models at Taichi's real limit: at ~12 trees each (before one tree per engine)
    # the 41st hit the guard; now each takes one tree
    report, _ = _worker(tmp_path, "evict:60:real", timeout=900)
    assert report["engines_left"] == 60 and report["peak_live"] <= 62  # Taichi's root tree + one per model
