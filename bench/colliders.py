"""Cost of the colliders inside the MPM step, and mesh SDF bake times (a benchmark, not a test).

    python bench/colliders.py                 # CPU, small sizes
    python bench/colliders.py --arch cuda     # GPU sizes

A plasticine block per scene is pressed by S "finger" shapes (capsules: analytic, or the same
capsules as baked mesh SDFs), driven with `set_motion` every physics step as the SAPIEN coupling
will do. One line per case ending in `ratio=<with colliders / without> rate=<particle-substeps/s>
device=<name>`; the bare solver (gravity + walls) is timed in the same run, in alternation.
Then the bake time of the XHand link meshes (if the hand assets are present).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

SIZES = {"cpu": (4, 32, 8000), "cuda": (64, 48, 8000)}  # scenes, grid res, particles per scene


def _fingers(S: int, centre: np.ndarray, top: float, dx: float) -> tuple[np.ndarray, float, float]:
    """S capsule centres in a row pattern just above the block top; radius, half length."""
    r, h = 1.2 * dx, 3.0 * dx
    cols = int(np.ceil(np.sqrt(S)))
    ij = np.array([(i % cols, i // cols) for i in range(S)], float)
    xy = (ij - (cols - 1) / 2) * 3.0 * r
    z = np.full(S, top + r + h + 0.2 * dx)
    return np.column_stack([xy + centre[:2], z]), r, h


def build(kind: str, B: int, R: int, n: int, S: int, guard: bool = True):
    import trimesh

    from crosshand.sim.effects import Boundary, Gravity
    from crosshand.sim.effects.colliders import Colliders, ShapeSpec
    from crosshand.sim.materials import VonMises
    from crosshand.sim.mpm import GridConfig, Solver, SolverConfig
    from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box

    dx = 1.0 / R
    side = (n / 8) ** (1 / 3) * dx
    centre = np.array([0.5, 0.5, 4 * dx + side / 2])
    effects = {"gravity": Gravity(), "walls": Boundary(mode="friction")}
    pos, r, h = _fingers(S, centre, centre[2] + side / 2, dx)
    if kind != "none":
        if kind == "analytic":
            shapes = [ShapeSpec(kind="capsule", name=f"f{i}", radius=r, half_length=h, mu=0.5) for i in range(S)]
        else:
            mesh = trimesh.creation.capsule(height=2 * h, radius=r, count=[16, 16])
            shapes = [ShapeSpec.from_arrays(mesh.vertices, mesh.faces, name=f"f{i}", mu=0.5) for i in range(S)]
        effects["hand"] = Colliders(shapes=shapes, guard=guard)
    cfg = SolverConfig(grid=GridConfig(res=(R, R, R), dx=dx), dt=2e-4 * (32 / R),
                       materials={"dough": VonMises()}, effects=effects)
    x, vol = sample_box(centre, (side,) * 3, dx / 2)
    state = assemble_state([[ParticleSet(x, vol, "dough")]] * B, cfg.materials)
    solver = Solver(cfg, batch=B, n_particles=state.n_particles)
    solver.set_state(state)
    if kind != "none":
        solver.effects["hand"].set_pose(pos)
    return solver, pos, dx, state.n_particles


def run(arch: str, S: int, substeps: int, repeats: int, guard: bool = True, bake: bool = True) -> None:
    from crosshand.sim import backend

    backend.init(arch)
    import taichi as ti

    device = backend.device_name()
    B, R, n = SIZES["cuda" if arch == "cuda" else "cpu"]
    solvers = {k: build(k, B, R, n, S, guard) for k in ("none", "analytic", "mesh")}
    best = {k: np.inf for k in solvers}
    for _ in range(repeats + 1):  # the first round compiles
        for k, (solver, pos, dx, N) in solvers.items():
            if k != "none":  # press down by 0.1 dx per physics step of `substeps` substeps
                hand = solver.effects["hand"]
                p, q = hand.pose()
                hand.set_motion(p - [0, 0, 0.1 * dx], q, substeps * solver.dt)
            ti.sync()
            t0 = time.perf_counter()
            solver.step(substeps)
            ti.sync()
            best[k] = min(best[k], time.perf_counter() - t0)
    for k in ("analytic", "mesh"):
        N = solvers[k][3]
        rate = B * N * substeps / best[k]
        print(f"colliders {k} S={S} guard={guard} B={B} N={N} grid={R}^3 ratio={best['none'] / best[k]:.3f} "
              f"rate={rate:.3g} device={device}")
    if bake:
        _bake_times()


def _bake_times() -> None:
    from crosshand.core.errors import AssetError
    from crosshand.sim.sdf.mesh_bake import bake_mesh_file

    try:
        from crosshand.robots.asset_paths import asset_root

        root = asset_root()
    except AssetError:
        print("bake: hand assets not found, skipped")
        return
    files = sorted((root / "xhand" / "meshes").glob("*.STL"))
    total, nodes = 0.0, 0
    for f in files:
        t0 = time.perf_counter()
        bk = bake_mesh_file(f, spacing=1e-3, allow_open=True, cache=False)
        total += time.perf_counter() - t0
        nodes += int(np.prod(bk.shape))
    print(f"bake xhand links={len(files)} spacing=1mm nodes={nodes} seconds={total:.1f} (warp on the CPU, uncached)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--shapes", type=int, default=20, help="collider shapes (a hand has ~20 links)")
    ap.add_argument("--substeps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-guard", action="store_true", help="without the particle-stage guard")
    ap.add_argument("--no-bake", action="store_true", help="skip the hand-mesh bake timing")
    args = ap.parse_args(argv)
    run(args.arch, args.shapes, args.substeps, args.repeats, not args.no_guard, not args.no_bake)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
