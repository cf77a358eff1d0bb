"""Coupled env throughput against the bare MPM step at the same particle count, and episodes per
hour, measured in the same run.

    python bench/env.py                          # CPU: configs/envs/plasticine.yaml, B = 1
    python bench/env.py --arch cuda --batch 16   # GPU (MPM on CUDA; SAPIEN stays on the CPU)
    python bench/env.py --preset configs/envs/plasticine_tiny.yaml --steps 4 mpm.dx=0.008

What is compared (both sides run the same particles, grid, material, dt and number of substeps):
  coupled  env.step(): B SAPIEN scenes + link colliders in the MPM + the host side of the coupling
           (link poses, collider motion upload, reaction readout, forces back to SAPIEN), during a
           PalmPress into the dough, timed from the first step with contact on (printed)
  mpm+col  the env's solver alone (materials, effects and the hand's colliders), solver.step(n)
           per coupling interval: the kernel share of the coupled step
  bare     a solver of the same model without the hand's colliders, the same call pattern
Lines end in `ratio=<coupled or mpm+col / bare> ... device=<name>`; the goal is coupled / bare >= 0.7.
Episodes per hour: B * 3600 / (episode_steps * seconds per control step), plasticine and push.
Each side is timed in alternation, best of `--repeats` rounds (shared machines are noisy).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _sync():
    from crosshand.sim import backend

    backend.require().sync()


def bench_plasticine(args, device: str) -> None:
    from crosshand.sim.envs import load_env_config, make_env
    from crosshand.sim.mpm import SolverConfig
    from crosshand.sim.mpm.solver import Solver

    cfg = load_env_config(args.preset, [f"batch={args.batch}", f"hand={args.hand}"] + args.overrides)
    t0 = time.perf_counter()
    env = make_env(cfg)
    env.reset(args.seed)
    build_s = time.perf_counter() - t0
    # a press deep enough to touch every dough size: the primitive's own dz range
    rng = np.random.default_rng(args.seed)
    name = "PalmPress" if "PalmPress" in env.primitive_names() else env.primitive_names()[0]
    params = env.sample_primitive(name, rng)
    seq = env.primitive_actions(name, params, args.episode_steps)
    t0 = time.perf_counter()
    obs = env.step(seq[0])  # compiles the coupled kernels
    _sync()
    compile_s = time.perf_counter() - t0
    # time the coupled step in contact (the costly regime): advance, untimed, until the hand
    # touches the dough, keeping enough steps of the press for the timed rounds
    t = 1
    last_start = len(seq) - args.steps * args.repeats
    while not obs.contact.any() and t < last_start:
        obs = env.step(seq[t])
        t += 1
    contact_from = t if obs.contact.any() else None

    sc = env.solver_config
    bare_cfg = SolverConfig(grid=sc.grid, dt=sc.dt, materials=sc.materials,
                            effects={k: v for k, v in sc.effects.items() if k != "hand"}, stability=sc.stability)
    bare = Solver(bare_cfg, batch=env.B, n_particles=env.capacity)
    bare.set_state(env.solver.get_state())
    n_sub = cfg.substeps()
    n_phys = cfg.physics_steps()

    def run_bare(k: int) -> None:
        for _ in range(k * n_phys):
            bare.step(n_sub)

    def run_kernels(k: int) -> None:  # the env's solver with its colliders, colliders held still
        saved = env.solver.get_state()
        for _ in range(k * n_phys):
            env.solver.step(n_sub)
        env.solver.set_state(saved)

    run_bare(1)
    best = {"coupled": np.inf, "mpm+col": np.inf, "bare": np.inf}
    touching = []
    for _ in range(args.repeats):
        _sync()
        a = time.perf_counter()
        for _ in range(args.steps):
            touching.append(int(env.step(seq[t]).contact.sum()))
            t += 1
        _sync()
        best["coupled"] = min(best["coupled"], time.perf_counter() - a)
        a = time.perf_counter()
        run_kernels(args.steps)
        _sync()
        best["mpm+col"] = min(best["mpm+col"], time.perf_counter() - a)
        a = time.perf_counter()
        run_bare(args.steps)
        _sync()
        best["bare"] = min(best["bare"], time.perf_counter() - a)
    n_particles = int(env.solver.get_state().counts().sum())
    substeps = args.steps * n_phys * n_sub
    rate = {k: env.B * substeps / v for k, v in best.items()}  # scene-substeps per second
    per_step = best["coupled"] / args.steps
    eph = env.B * 3600.0 / (args.episode_steps * per_step)
    tag = f"plasticine hand={cfg.hand} B={env.B} particles={n_particles} grid={'x'.join(map(str, env.solver.res))} " \
          f"shapes={env.colliders.n_shapes} substeps/step={n_phys * n_sub}"
    print(f"{tag} build={build_s:.1f}s first_step(compile)={compile_s:.1f}s contact_from_step={contact_from} "
          f"links_in_contact_while_timed={min(touching)}-{max(touching)}")
    print(f"{tag} coupled_vs_bare_mpm ratio={best['bare'] / best['coupled']:.3f} (goal >= 0.7) coupled={rate['coupled']:.4g} "
          f"bare={rate['bare']:.4g} scene-substeps/s device={device}")
    print(f"{tag} mpm_with_colliders_vs_bare_mpm ratio={best['bare'] / best['mpm+col']:.3f} "
          f"rate={rate['mpm+col']:.4g} scene-substeps/s device={device}")
    print(f"{tag} control_step={per_step * 1e3:.1f}ms episodes_per_hour={eph:.1f} "
          f"(episode={args.episode_steps} steps x {cfg.dt}s) device={device}")
    bare.close()
    env.close()


def bench_push(args, device: str) -> None:
    from crosshand.sim.envs import load_env_config, make_env

    cfg = load_env_config(args.push_preset, [f"batch={args.batch}", f"hand={args.hand}"])
    env = make_env(cfg)
    env.reset(args.seed)
    rng = np.random.default_rng(args.seed)
    seq = env.primitive_actions("Push", env.sample_primitive("Push", rng), args.episode_steps)
    best = np.inf
    for _ in range(args.repeats):
        env.reset(args.seed)
        a = time.perf_counter()
        env.rollout(seq)
        best = min(best, time.perf_counter() - a)
    per_step = best / args.episode_steps
    print(f"push hand={cfg.hand} B={env.B} physics_steps/step={cfg.physics_steps()} control_step={per_step * 1e3:.2f}ms "
          f"episodes_per_hour={env.B * 3600.0 / best:.1f} (episode={args.episode_steps} steps x {cfg.dt}s) device=cpu-physx")
    env.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arch", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--preset", default="configs/envs/plasticine.yaml")
    ap.add_argument("--push-preset", default="configs/envs/push.yaml")
    ap.add_argument("--hand", default="ability")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--steps", type=int, default=3, help="control steps per timed round")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--episode-steps", type=int, default=40, help="control steps per episode (episodes/hour)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-push", action="store_true")
    ap.add_argument("overrides", nargs="*", help="dotted overrides of the plasticine preset, e.g. mpm.dx=0.008")
    args = ap.parse_args(argv)
    from crosshand.sim import backend

    backend.init(args.arch)
    device = backend.device_name()
    bench_plasticine(args, device)
    if not args.skip_push:
        bench_push(args, device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
