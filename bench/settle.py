"""Dough settle: how many substeps bring the dough to rest, with and without viscous damping.

    python bench/settle.py                                   # tiny plasticine preset, seed 5
    python bench/settle.py 0,0,1500 400,200,100              # trials: n_damped,rate,n_free
    python bench/settle.py --preset configs/envs/plasticine.yaml articulation.convex=hull -- 0,0,3000

Each trial starts from the same freshly cut dough (the env's reset with dough.settle_time=0), runs
n_damped substeps with a drag dv/dt = -rate v (crosshand.sim.effects.Damping, on only here), then
n_free undamped substeps (the drag carries part of the weight, Damping.DAMPING_DEFICIT rate dt, so
an undamped tail lets the dough take up its full load), zeroes v and C as the env's settle does,
and then runs three frames (frame interval dt / mpm.dt substeps) with the hand's colliders off.
Printed per trial: the largest particle displacement in each of those frames (the env's settled
criterion is < 10 um per frame, tests/sim/envs/test_envs_plasticine.py), the largest distance to
the first trial's settled dough, and the CPU time. The env's settle is the first trial's form
(0,0,n: dough.settle_time / mpm.dt undamped substeps).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

DEFAULT_TRIALS = ["0,0,1500", "0,0,500", "0,0,1000", "400,200,100", "300,200,0", "400,100,100"]


def _trial(env, start, n_damped: int, rate: float, n_free: int, frames: int = 3):
    from crosshand.sim.envs.plasticine import COLLIDERS

    s, B = env.solver, env.B
    per_frame = int(round(env.config.dt / env.config.mpm.dt))
    s.set_state(start)
    s.set_active(COLLIDERS, np.zeros(B, bool))
    t = time.process_time()
    if n_damped:
        s.set_param("damping.rate", rate)
        s.set_active("damping", np.ones(B, bool))
        s.step(n_damped)
        s.set_active("damping", np.zeros(B, bool))
    if n_free:
        s.step(n_free)
    st = s.get_state()
    st.v[:] = 0.0
    st.C[:] = 0.0
    s.set_state(st)
    act = st.active[0]
    xs = [st.x[0][act].copy()]
    for _ in range(frames):
        s.step(per_frame)
        xs.append(s.get_state().x[0][act].copy())
    drift = [float(np.abs(b - a).max()) for a, b in zip(xs, xs[1:])]
    return drift, xs[0], time.process_time() - t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="configs/envs/plasticine_tiny.yaml")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("items", nargs="*", help="dotted config overrides, then '--', then trials n_damped,rate,n_free")
    args = ap.parse_args(argv)
    overrides = [a for a in args.items if "=" in a]
    trials = [a for a in args.items if "=" not in a and a != "--"] or DEFAULT_TRIALS

    from crosshand.sim.backend import init

    init(args.arch)
    from crosshand.sim.effects.forces import Damping
    from crosshand.sim.envs import load_env_config, make_env

    cfg = load_env_config(args.preset, ["dough.settle_time=0", *overrides])
    cfg.effects = {**cfg.effects, "damping": Damping(rate=1.0, active=False)}
    env = make_env(cfg)
    try:
        env.reset(args.seed)
        start = env.solver.get_state()
        print(f"{args.preset} seed {args.seed}: dough shape {env.shapes_drawn[0]}, "
              f"{int(start.active[0].sum())} particles, mpm.dt {cfg.mpm.dt} s, frame {cfg.dt} s")
        ref = None
        for spec in trials:
            nd, rate, nf = spec.split(",")
            drift, x0, cpu = _trial(env, start, int(nd), float(rate), int(nf))
            ref = x0 if ref is None else ref
            print(f"damped {int(nd):>5} @ {float(rate):>5g}/s + free {int(nf):>5} = {int(nd) + int(nf):>5} substeps: "
                  f"drift per frame [um] {' '.join(f'{d * 1e6:8.2f}' for d in drift)}; "
                  f"from the first trial's dough {np.abs(x0 - ref).max() * 1e6:8.1f} um; {cpu:.1f} s CPU", flush=True)
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
