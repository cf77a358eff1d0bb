"""Dough settle: substeps spent and the per-frame drift reached, per seed, for the env's settle and
for fixed-length or viscously damped ones.

    python bench/settle.py                                          # tiny preset, seeds 0-2: env, fixed:1500
    python bench/settle.py --seeds 0-11 --preset configs/envs/plasticine.yaml articulation.convex=hull -- env fixed:3000
    python bench/settle.py --seeds 5 dough.blob_flat=0 -- env      # a blob as cut before flat bottoms
    python bench/settle.py env fixed:1500 drag:400,200,100          # trials

Each trial starts from the same freshly cut dough (the env's reset with dough.settle_max_time=0) and
runs, with the hand's colliders off:
  env                  the env's settle (sim/envs/settle.py: kinetic damping until the drift
                       criterion holds; the dough.settle_* keys of the preset and overrides)
  fixed:N              N undamped substeps (the env's settle before: dough.settle_time / mpm.dt)
  drag:N,RATE,FREE     N substeps with a drag dv/dt = -RATE v (crosshand.sim.effects.Damping, on only
                       here), then FREE undamped ones
then zeroes v and C (as every settle does) and runs three frames (dt / mpm.dt substeps each).
Printed per trial: the substeps spent, the largest particle displacement in each of the three
frames (the criterion: dough.settle_drift, 10 um), how far the settled dough's centre of mass
moved from the cut one, the largest distance to the first trial's settled dough, and the CPU time.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

DEFAULT_TRIALS = ["env", "fixed:1500"]


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


def _trial(env, start, spec: str, settle_cfg, frames: int = 3) -> dict:
    from crosshand.sim.envs.plasticine import COLLIDERS
    from crosshand.sim.envs.settle import settle_plasticine

    s, B, cfg = env.solver, env.B, env.config
    per_frame = int(round(cfg.dt / cfg.mpm.dt))
    kind, _, arg = spec.partition(":")
    nums = [float(a) for a in arg.split(",")] if arg else []
    s.set_state(start)
    s.set_active(COLLIDERS, np.zeros(B, bool))
    t = time.process_time()
    out: dict = {}
    if kind == "env":
        rep = settle_plasticine(s, settle_cfg)
        out.update(substeps=rep.substeps, settled=bool(rep.settled[0]), zeroings=int(rep.zeroings[0]))
    elif kind == "fixed":
        s.step(int(nums[0]))
        out.update(substeps=int(nums[0]))
    elif kind == "drag":
        n, rate, free = int(nums[0]), nums[1], int(nums[2])
        s.set_param("damping.rate", rate)
        s.set_active("damping", np.ones(B, bool))
        s.step(n)
        s.set_active("damping", np.zeros(B, bool))
        s.step(free)
        out.update(substeps=n + free)
    else:
        raise SystemExit(f"unknown trial {spec!r}: env | fixed:N | drag:N,RATE,FREE")
    st = s.get_state()
    st.v[:] = 0.0
    st.C[:] = 0.0
    s.set_state(st)
    out["cpu"] = time.process_time() - t
    act = st.active[0]
    xs = [st.x[0][act].copy()]
    for _ in range(frames):
        s.step(per_frame)
        xs.append(s.get_state().x[0][act].copy())
    out["drift"] = [float(np.abs(b - a).max()) for a, b in zip(xs, xs[1:])]
    out["x"] = xs[0]
    out["com"] = xs[0].mean(0) - start.x[0][act].mean(0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="configs/envs/plasticine_tiny.yaml")
    ap.add_argument("--seeds", default="0-2", help="e.g. 5 or 0-11 or 1,5,7")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("items", nargs="*", help="dotted config overrides, then '--', then trials (env | fixed:N | drag:N,RATE,FREE)")
    args = ap.parse_args(argv)
    overrides = [a for a in args.items if "=" in a]
    trials = [a for a in args.items if "=" not in a and a != "--"] or DEFAULT_TRIALS

    from crosshand.sim.backend import init

    init(args.arch)
    from crosshand.sim.envs import load_env_config, make_env

    settle_cfg = load_env_config(args.preset, overrides)  # the settle the env would run
    cfg = load_env_config(args.preset, [*overrides, "dough.settle_max_time=0"])
    if any(t.startswith("drag") for t in trials):
        from crosshand.sim.effects.forces import Damping

        cfg.effects = {**cfg.effects, "damping": Damping(rate=1.0, active=False)}
    env = make_env(cfg)
    print(f"{args.preset} {' '.join(overrides)}: mpm.dt {cfg.mpm.dt} s, frame {cfg.dt} s, criterion "
          f"{settle_cfg.dough.settle_drift * 1e6:g} um per frame, cap {settle_cfg.dough.settle_max_time} s")
    try:
        for seed in _seeds(args.seeds):
            env.reset(seed)
            start = env.solver.get_state()
            print(f"seed {seed}: {env.shapes_drawn[0]}, {int(start.active[0].sum())} particles", flush=True)
            ref = None
            for spec in trials:
                r = _trial(env, start, spec, settle_cfg)
                ref = r["x"] if ref is None else ref
                extra = (f" ({'settled' if r['settled'] else 'NOT settled'}, {r['zeroings']} zeroings)"
                         if "settled" in r else "")
                print(f"  {spec:<18} {r['substeps']:>6} substeps{extra}: drift per frame [um] "
                      f"{' '.join(f'{d * 1e6:8.2f}' for d in r['drift'])}; centre of mass moved [mm] "
                      f"{' '.join(f'{c * 1e3:6.2f}' for c in r['com'])}; from the first trial's dough "
                      f"{np.abs(r['x'] - ref).max() * 1e6:7.1f} um; {r['cpu']:.1f} s CPU", flush=True)
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
