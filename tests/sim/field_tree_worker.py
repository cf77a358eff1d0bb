"""Field-tree scenarios run in a child process (tests/sim/test_field_tree_lifetime.py), so that a
Taichi crash fails the test instead of killing pytest, and so that destroying trees (which drops
every compiled kernel of the process) does not slow the other tests down.

    python tests/sim/field_tree_worker.py <scenario> <out.json> [<state.npz>]

Arch: $CROSSHAND_TEST_ARCH (default cpu). Writes a JSON report (and a final state where the
scenario runs a model).
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

TINY_N = 40          # particles of the tiny model's block (4 x 5 x 2)
PROBE_N = 97         # capacity of the model compared with a fresh process (no other model has it)


def tiny_config():
    """One elastic material, gravity and a Coulomb floor on a 12^3 grid: few fields, fast to build."""
    from crosshand.sim.effects import Boundary, Gravity
    from crosshand.sim.materials import FixedCorotated
    from crosshand.sim.mpm.config import GridConfig, SolverConfig

    return SolverConfig(grid=GridConfig(res=(12, 12, 12), dx=0.01, lo=(0.0, 0.0, 0.0), padding=3), dt=2e-4,
                        materials={"elastic": FixedCorotated(density=1000.0, E=2.0e4, nu=0.3)},
                        effects={"gravity": Gravity(), "floor": Boundary(mode="friction", friction=0.5)})


def probe_run(solver) -> dict:
    """A block dropped onto the floor for 200 substeps; the final state's arrays."""
    from crosshand.sim.mpm.particles import ParticleSet, assemble_state

    g = np.stack(np.meshgrid(np.arange(4), np.arange(5), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    x = 0.04 + 0.005 * g + 0.0004 * np.sin(np.arange(g.size)).reshape(g.shape)  # not a perfect lattice
    vol = np.full(len(x), 0.005 ** 3)
    st = assemble_state([[ParticleSet(x, vol, material="elastic", velocity=(0.05, -0.02, -0.1))]],
                        solver.config.materials, n_particles=solver.n_particles)
    solver.set_state(st)
    solver.step(200)
    out = solver.get_state()
    return {"x": out.x, "v": out.v, "C": out.C, "F": out.F}


def scenario_ids(report: dict) -> None:
    """600 trees made and destroyed in turn (more than Taichi's 512); every 60th written and read
    back (a copy kernel compiles per field: ~0.1 s of CPU each)."""
    from crosshand.sim import backend, field_tree

    ti = backend.require()
    start = field_tree.field_trees()
    seen = set()
    for k in range(600):
        with field_tree.collect("probe") as tree:
            f = field_tree.alloc().field(ti.f32, 3)
            if k % 60 == 59:
                field_tree.put(f, np.array([k, k + 1, k + 2], np.float32))
        if k % 60 == 59 and f.to_numpy().tolist() != [k, k + 1, k + 2]:
            raise AssertionError(f"tree {k}: wrote {[k, k + 1, k + 2]}, read {f.to_numpy().tolist()}")
        seen.add(tree.tree_id)
        tree.destroy()
    report.update(start=start, end=field_tree.field_trees(), distinct_ids=len(seen))


def scenario_closed(report: dict) -> None:
    """A released engine, and the solver and objects that held it, raise instead of crashing; an
    aborted build leaves no half-built tree behind."""
    from crosshand.core.errors import SimulationError
    from crosshand.sim import backend, field_tree
    from crosshand.sim.mpm.solver import Solver

    solver = Solver(tiny_config(), batch=1, n_particles=TINY_N)
    engine, elastic, floor = solver._engine, solver.materials["elastic"], solver.effects["floor"]
    live = field_tree.field_trees()
    solver.close(release=True)
    report["trees_freed"] = live - field_tree.field_trees()
    errors = {}
    for name, use in [("step", lambda: solver.step(1)), ("get_state", solver.get_state),
                      ("set_param", lambda: solver.set_param("elastic.E", 3.0e4)),
                      ("engine.substep", lambda: engine.substep(2e-4, 0.0, 1.0)),
                      ("material.set_param", lambda: elastic.set_param("E", 3.0e4)),
                      ("effect.set_active", lambda: floor.set_active(True))]:
        try:
            use()
            errors[name] = None
        except SimulationError as e:
            errors[name] = str(e)
    report["errors"] = errors
    ti = backend.require()
    try:
        with field_tree.collect("aborted"):
            field_tree.alloc().field(ti.f32, 4)
            raise KeyError("aborted build")
    except KeyError:
        pass
    again = Solver(tiny_config(), batch=1, n_particles=TINY_N)  # rebuilt: kernel launches still work
    state = again.empty_state()
    state.x[0, 0] = (0.05, 0.05, 0.05)
    state.vol[0, 0], state.active[0, 0] = 1e-7, True
    again.set_state(state)
    report["rebuilt_reused"] = again.reused_engine
    report["rebuilt_x0"] = again.get_state().x[0, 0].tolist()


def scenario_evict(report: dict, n_models: int, limit: int | None, state_path: str | None) -> None:
    """n_models distinct models built and given up (the pool evicts when trees run low; `limit`
    lowers Taichi's 512 for the pool so that it has to), then the probe model."""
    from crosshand.sim import backend, field_tree
    from crosshand.sim.mpm import solver as solver_mod

    backend.require()
    if limit is not None:
        field_tree.FIELD_TREE_LIMIT = limit
    start_high = field_tree._tree_count()
    peak = 0
    for k in range(n_models):
        s = solver_mod.Solver(tiny_config(), batch=1, n_particles=TINY_N + k)  # distinct sizes: new models
        assert not s.reused_engine, k
        s.close()
        peak = max(peak, field_tree.field_trees())
    engines_left = sum(len(v) for v in solver_mod._POOL.values())
    before_probe = field_tree._tree_count()
    probe = solver_mod.Solver(tiny_config(), batch=1, n_particles=PROBE_N)
    report.update(start_high=start_high, high=field_tree._tree_count(), peak_live=peak,
                  engines_left=engines_left, probe_tree_reused=probe._engine.fields.tree_id < before_probe)
    if state_path:
        np.savez(state_path, **probe_run(probe))


def main(argv: list[str]) -> int:
    from crosshand.sim import backend

    scenario, out = argv[0], argv[1]
    state = argv[2] if len(argv) > 2 else None
    backend.init(os.environ.get("CROSSHAND_TEST_ARCH", "cpu"))
    report: dict = {"arch": backend.arch()}
    if scenario == "ids":
        scenario_ids(report)
    elif scenario == "closed":
        scenario_closed(report)
    elif scenario == "fresh":
        from crosshand.sim.mpm.solver import Solver

        np.savez(state, **probe_run(Solver(tiny_config(), batch=1, n_particles=PROBE_N)))
    elif scenario.startswith("evict"):  # evict:<n models>:<limit or 'real'>
        _, n, limit = scenario.split(":")
        scenario_evict(report, int(n), None if limit == "real" else int(limit), state)
    else:
        raise SystemExit(f"unknown scenario {scenario!r}")
    with open(out, "w") as f:
        json.dump(report, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
