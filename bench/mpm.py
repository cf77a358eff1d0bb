"""Particle-substeps per second of the project's MLS-MPM solver against the plain reference
(`bench/mpm_reference.py`) on the same particles, grid, material and dt, measured in the same run.

    python bench/mpm.py                      # CPU, reduced sizes (this machine)
    python bench/mpm.py --arch cuda          # the reference cases: (a) 1 scene x 1M particles, 128^3
                                             # grid; (b) 256 scenes x 4k particles, 32^3 grids each

One line per case, ending in `ratio=<solver/reference> rate=<particle-substeps/s> device=<name>`.
Each side is timed in alternation (best of `--repeats` rounds) because these machines are noisy.

    --layouts "default;tb:touched_block=4"   one line per solver layout
                                             (crosshand.sim.mpm.solver.Layout fields), all against the same
                                             reference run
    --stages                                 also time each stage kernel of the solver (ms/call)
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

# name -> (scenes B, grid res per axis, particles per scene ~), for cuda and for the CPU stand-in
CASES = {
    "cuda": {"a_1x1M_128": (1, 128, 1_000_000), "b_256x4k_32": (256, 32, 4096)},
    "cpu": {"a_1x64k_64": (1, 64, 64_000), "b_16x4k_32": (16, 32, 4096)},
}
E, NU, RHO, YIELD = 2.0e5, 0.3, 1500.0, 5.0e3


def block_particles(B: int, R: int, n_target: int, dx: float, rng: np.random.Generator) -> np.ndarray:
    """A cube of particles, 8 per cell on a jittered lattice, centred in x/y and resting low in z."""
    side = int(round((n_target / 8) ** (1 / 3)))
    side = min(side, R - 10)
    g = (np.arange(2 * side) + 0.5) * dx / 2
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pts += (np.array([R / 2 - side / 2, R / 2 - side / 2, 4.0]) * dx)
    out = np.empty((B,) + pts.shape, np.float32)
    for b in range(B):
        out[b] = pts + rng.uniform(-0.2, 0.2, pts.shape) * dx / 2
    return out


def time_steps(step, sync, n: int) -> float:
    sync()
    t0 = time.perf_counter()
    step(n)
    sync()
    return time.perf_counter() - t0


def parse_layouts(text: str | None) -> list[tuple[str, dict]]:
    """'name:key=val,key=val;name2' -> [(name, {key: value})]; 'default' = the solver's default."""
    if not text:
        return [("default", {})]
    out = []
    for item in text.split(";"):
        name, _, opts = item.strip().partition(":")
        kw = {}
        for kv in filter(None, opts.split(",")):
            k, _, v = kv.partition("=")
            kw[k.strip()] = int(v)  # touched_block
        out.append((name, kw))
    return out


def time_stages(solver, ti, calls: int = 20) -> str:
    """ms per call of each stage kernel (the state is restored afterwards)."""
    saved = solver.get_state()
    st = solver.stages
    args = {"clear_grid": (), "p2g": (solver.dt,), "grid_update": (solver.dt, solver.time, 1.0),
            "g2p": (solver.dt, solver.time, 1.0)}
    parts = []
    solver.check()  # on the valid state (the repeated stages below leave garbage)
    ti.sync()
    t0 = time.perf_counter()
    for _ in range(calls):
        solver.check()
    check_ms = (time.perf_counter() - t0) / calls * 1e3
    for name in ("clear_grid", "p2g", "grid_update", "g2p"):
        st[name](*args[name])  # compile
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(calls):
            st[name](*args[name])
        ti.sync()
        parts.append(f"{name}={(time.perf_counter() - t0) / calls * 1e3:.3f}ms")
    parts.append(f"check+sync={check_ms:.3f}ms")
    solver.set_state(saved)
    return " ".join(parts)


def run_case(name: str, B: int, R: int, n_target: int, substeps: int, repeats: int, ti, device: str,
             layouts: list[tuple[str, dict]] | None = None, stages: bool = False) -> list[str]:
    from crosshand.sim.effects import Boundary, Gravity
    from crosshand.sim.materials import VonMises
    from crosshand.sim.mpm import GridConfig, MPMState, Solver, SolverConfig
    from crosshand.sim.mpm import solver as solver_mod
    from mpm_reference import build_reference

    dx = 1.0 / R
    dt = 1e-4 * (64 / R) if R > 64 else 1e-4
    x = block_particles(B, R, n_target, dx, np.random.default_rng(0))
    N = x.shape[1]
    vol = np.full((B, N), (dx / 2) ** 3, np.float32)

    ref_step, ref_set, _ = build_reference(B, N, (R, R, R), dx, (0.0, 0.0, 0.0), dt, E, NU, RHO, YIELD)
    ref_set(x, vol)

    def ref_n(n):
        for _ in range(n):
            ref_step()

    ref_n(10)  # compile + warm up
    lines = []
    default_layout = solver_mod.LAYOUT
    for lname, kw in (layouts or [("default", {})]):
        solver_mod.LAYOUT = solver_mod.Layout(**kw) if kw else default_layout
        try:
            cfg = SolverConfig(grid=GridConfig(res=(R, R, R), dx=dx, lo=(0.0, 0.0, 0.0), padding=3), dt=dt,
                               materials={"plasticine": VonMises(density=RHO, E=E, nu=NU, yield_stress=YIELD)},
                               effects={"gravity": Gravity(), "walls": Boundary(mode="slip")})
            solver = Solver(cfg, batch=B, n_particles=N)
        finally:
            solver_mod.LAYOUT = default_layout
        st = solver.empty_state()
        solver.set_state(MPMState(x=x, v=st.v, C=st.C, F=st.F, Jp=np.zeros((B, N)), material=st.material,
                                  vol=vol, active=np.ones((B, N), bool)))
        ref_set(x, vol)
        solver.step(10)  # compile + warm up
        ref_n(10)
        best_s, best_r = np.inf, np.inf
        for _ in range(repeats):
            best_s = min(best_s, time_steps(solver.step, ti.sync, substeps))
            best_r = min(best_r, time_steps(ref_n, ti.sync, substeps))
        rate_s = B * N * substeps / best_s
        rate_r = B * N * substeps / best_r
        tag = "" if lname == "default" and len(layouts or []) <= 1 else f"layout={lname} "
        lines.append(f"case={name} scenes={B} particles/scene={N} grid={R}^3 dt={dt:.1e} substeps={substeps} "
                     f"{tag}reference_rate={rate_r:.3e} ratio={rate_s / rate_r:.3f} rate={rate_s:.3e} "
                     f"device={device}")
        print(lines[-1], flush=True)
        if stages:
            print(f"  stages case={name} layout={lname}: {time_stages(solver, ti)}", flush=True)
        solver.close()
        del solver
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--substeps", type=int, default=None, help="timed substeps per round")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--case", default=None, help="run only this case name")
    ap.add_argument("--layouts", default=None, help="';'-separated name:key=val,... solver layouts to compare")
    ap.add_argument("--stages", action="store_true", help="also time each stage kernel of the solver")
    args = ap.parse_args(argv)
    from crosshand.sim import backend

    backend.init(args.arch)
    ti = backend.require()
    device = backend.device_name()
    substeps = args.substeps or (200 if args.arch == "cuda" else 20)
    for name, (B, R, n) in CASES[args.arch].items():
        if args.case and name != args.case:
            continue
        run_case(name, B, R, n, substeps, args.repeats, ti, device, parse_layouts(args.layouts), args.stages)
    return 0


if __name__ == "__main__":
    sys.exit(main())
