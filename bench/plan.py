"""Planning benchmarks.

    python bench/plan.py reach [--hands ...] [--seeds 16] [--per-seed 4]
        Per hand and plasticine primitive, the share of random primitives (parameters uniform in the
        bounds) whose commanded hand reaches the dough: some hand particle, at some control step,
        comes within one particle spacing of a dough particle. The dough is drawn and the hand
        placed as the env's reset does (paper-scale preset: random shape and size per seed);
        kinematic, no physics. --no-descent: the pinches with dz = 0 (as they were before it).

    python bench/plan.py latency [--samples 300 --iterations 10 --horizon 3 --steps 10]
        Replan latency of CEM with a world model as dynamics: all samples batched, against the same
        search run one sample at a time, in the same run (ratio). --warmup untimed replans first
        (CUDA start-up and kernel compiles), then the median of --repeats (warm-started, as in a
        running controller); on CUDA the timers wait for the device (torch.cuda.synchronize).
        --device cuda: every tensor of the search lives there (FK, hand particles, the model, the
        costs); the host gets the [S] costs once per iteration (the CEM refit is numpy).

    python bench/plan.py lag [--hand xhand --primitive PalmPress --params yaw=-0.7854 dz=-0.0154 --settle 0 4 8]
        Whether a primitive ends with the scene at rest: from the preset's reset (seed 0), one primitive
        with the preset's steps and return_steps and each --settle count of steps holding its last
        targets, then --hold more held steps; per held step, how far the wrist is behind its targets
        and how far the observed dough particles moved (mean). The drives lag a fast return; a hand
        still catching up moves the dough after the primitive "ended" (plan/motion.py settle_steps).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

REACH_HANDS = ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm", "human"]


def reach(hands: list[str], seeds: int, per_seed: int, steps: int, preset: str, no_descent: bool = False) -> dict:
    """no_descent: the pinches' dz set to 0 (the primitives as they were before the descent).
    The measurement is crosshand.plan.reach.primitive_reach (what tests/plan/test_plan_reach.py runs)."""
    from crosshand.plan.reach import primitive_reach, reach_interval
    from crosshand.sim import backend
    from crosshand.sim.envs import load_env_config, make_env

    backend.init("cpu")
    out: dict[str, dict[str, float]] = {}
    for uid in hands:
        t0 = time.perf_counter()
        env = make_env(load_env_config(preset, [f"hand={uid}", "articulation.convex=hull"]))
        print(f"{uid}: env built in {time.perf_counter() - t0:.1f} s", flush=True)
        if no_descent:
            out[uid] = primitive_reach(env, seeds, per_seed, steps, no_descent=True)
        else:   # the same draws as primitive_reach, plus a 95 % interval over the doughs
            ci = reach_interval(env, seeds, per_seed, steps)
            out[uid] = {k: v["mean"] for k, v in ci.items()}
            print(uid, "95% over doughs:", " ".join(f"{k} {v['low']:.3f}-{v['high']:.3f}" for k, v in ci.items()),
                  flush=True)
        env.close()
        print(uid, " ".join(f"{k} {v:.2f}" for k, v in out[uid].items()), flush=True)
    return out


def latency(samples: int, iterations: int, horizon: int, steps: int, hand: str, device: str, no: int,
            serial_samples: int, prune: bool = True, warmup: int = 1, repeats: int = 3) -> dict:
    """Batched replan vs the same number of candidates evaluated one at a time (`serial_samples` of
    them timed and scaled, when the serial search would take too long)."""
    import torch

    from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig
    from crosshand.plan.cem import CEMConfig, PlanSearch
    from crosshand.plan.costs import ChamferCost, TablePenalty
    from crosshand.plan.dynamics import PlanState, WorldModelDynamics
    from crosshand.plan.motion import ActionSpace, ActionSpaceConfig
    from crosshand.plan.mpc import MPC
    from crosshand.plan.targets import letter_target
    from crosshand.robots.registry import get_hand

    torch.manual_seed(0)
    h = get_hand(hand)
    model = ParticleWorldModel(WorldModelConfig())  # untrained weights: the cost of a step does not depend on them
    model.set_stats({"hand_disp_rms": 1e-3, "object_disp_rms": 1e-4})
    margin = 0.03 if prune else None
    dyn = WorldModelDynamics(model, device, chunk=samples, prune_margin=margin)
    rng = np.random.default_rng(0)
    obj = np.concatenate([rng.uniform(-0.02, 0.02, (no, 2)), rng.uniform(0.0, 0.03, (no, 1))], 1)
    target = letter_target("X", n_points=no)
    space = ActionSpace(h, "plasticine", ActionSpaceConfig(horizon=horizon, steps=steps), device=device)
    W = np.eye(4)
    W[:3, 3] = [0.0, 0.0, 0.06]
    state = PlanState(obj, h.rest_q, W)
    cfg = CEMConfig(samples=samples, iterations=iterations)
    mpc = MPC(dyn, ChamferCost(), PlanSearch(len(space.names), horizon, space.param_dim, cfg, space.active), space,
              target, [TablePenalty()])
    def sync() -> None:  # CUDA work is asynchronous: a timer must wait for it (replan's costs come to the host anyway)
        if torch.device(device).type == "cuda":
            torch.cuda.synchronize()

    # warm-up replans first: CUDA context, cuBLAS handles and the Triton kernels' JIT compile land in
    # the first call and are not what a replan costs in a running controller
    for _ in range(warmup):
        mpc.replan(state)
    times = []
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        plan = mpc.replan(state)
        sync()
        times.append(time.perf_counter() - t0)
    batched = float(np.median(times))
    # the same search, one candidate per dynamics call
    one = MPC(WorldModelDynamics(model, device, chunk=1, prune_margin=margin), ChamferCost(),
              PlanSearch(len(space.names), horizon, space.param_dim, CEMConfig(samples=2, iterations=1), space.active),
              space, target, [TablePenalty()])
    choice, u = space.uniform(serial_samples, rng)
    one.score(state, choice[:1], u[:1])  # warm-up (the batch-of-one shapes)
    sync()
    t0 = time.perf_counter()
    for i in range(serial_samples):
        one.score(state, choice[i:i + 1], u[i:i + 1])
    sync()
    serial = (time.perf_counter() - t0) / serial_samples * samples * iterations
    res = {"device": device, "hand": hand, "samples": samples, "iterations": iterations, "horizon": horizon,
           "steps_per_primitive": steps, "model_steps": horizon * steps, "object_particles": no,
           "hand_particles": int(h.particles().points.shape[0]), "batched_s": batched,
           "serial_s_estimated": serial, "serial_candidates_timed": serial_samples, "ratio": serial / batched,
           "best_cost": plan.cost, "torch_threads": torch.get_num_threads(), "pruned": prune,
           "batched_s_all": times, "warmup_replans": warmup,
           "device_name": torch.cuda.get_device_name(torch.device(device)) if torch.device(device).type == "cuda"
           else "cpu"}
    print(json.dumps(res, indent=1))
    return res


def lag(preset: str, hand: str, primitive: str, params: dict[str, float], settles: list[int], hold: int,
        seed: int = 0) -> dict:
    """Per settle count: the wrist lag (m) after the primitive, then per held step the wrist lag and the
    dough's mean motion (m) (module doc)."""
    import dataclasses

    from crosshand.core.config import load_config
    from crosshand.plan.closed_loop import PlanRunConfig, build_env, hand_lag
    from crosshand.plan.dynamics import PlanState
    from crosshand.plan.motion import ActionSpace
    from crosshand.sim import backend
    from crosshand.sim.envs.base import Action

    backend.init("cpu")
    cfg = load_config(PlanRunConfig, preset, [f"hand={hand}", f"seed={seed}"])
    env = build_env(cfg)
    out: dict = {"preset": preset, "hand": hand, "primitive": primitive, "params": params, "seed": seed,
                 "action": dataclasses.asdict(cfg.action), "settle": {}}
    try:
        for k in settles:
            space = ActionSpace(env.hand, env.spec.task, dataclasses.replace(cfg.action, settle_steps=k))
            env.reset(seed)
            state = PlanState.from_env(env)
            j = list(space.names).index(primitive)
            prim = space.prims[j]
            unknown = sorted(set(params) - set(prim.param_names))
            if unknown:
                raise SystemExit(f"lag: {primitive} takes {list(prim.param_names)}, not {unknown}")
            vec = np.zeros((1, 1, space.param_dim))
            vec[0, 0, :prim.dim] = [params.get(n, 0.5 * (lo + hi)) for n, lo, hi in zip(prim.param_names, prim.low, prim.high)]
            m = space.motion(np.array([[j]]), space.to_unit(np.array([[j]]), vec), state.qpos, state.wrist)
            w7 = m.wrist_poses()
            for t in range(1, m.n_steps + 1):
                obs = env.step(Action(m.q[:, t].astype(np.float32), w7[:, t].astype(np.float32)))
            row = {"after_primitive_wrist_lag_m": hand_lag(env)["wrist_m"], "held": []}
            x = np.asarray(obs.object_particles[0], np.float64)
            q, w = env.targets()
            for _ in range(hold):
                obs = env.step(Action(q.astype(np.float32), w.astype(np.float32)))
                y = np.asarray(obs.object_particles[0], np.float64)
                row["held"].append({"wrist_lag_m": hand_lag(env)["wrist_m"],
                                    "dough_mean_move_m": float(np.linalg.norm(y - x, axis=1).mean())})
                x = y
            out["settle"][k] = row
            print(f"settle {k}: wrist lag after the primitive {row['after_primitive_wrist_lag_m'] * 1e3:.1f} mm; per "
                  f"held step, dough mean move / wrist lag (mm): "
                  + " ".join(f"{h['dough_mean_move_m'] * 1e3:.2f}/{h['wrist_lag_m'] * 1e3:.1f}" for h in row["held"]),
                  flush=True)
    finally:
        env.close()
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("reach")
    r.add_argument("--hands", nargs="+", default=REACH_HANDS)
    r.add_argument("--seeds", type=int, default=16)
    r.add_argument("--per-seed", type=int, default=4)
    r.add_argument("--steps", type=int, default=10)
    r.add_argument("--preset", default="configs/envs/plasticine.yaml")
    r.add_argument("--no-descent", action="store_true", help="pinches without their descent (dz = 0)")
    r.add_argument("--out")
    lat = sub.add_parser("latency")
    lat.add_argument("--samples", type=int, default=300)
    lat.add_argument("--iterations", type=int, default=10)
    lat.add_argument("--horizon", type=int, default=3)
    lat.add_argument("--steps", type=int, default=10)
    lat.add_argument("--hand", default="xhand")
    lat.add_argument("--device", default="cpu")
    lat.add_argument("--object-particles", type=int, default=300)
    lat.add_argument("--serial-samples", type=int, default=20)
    lat.add_argument("--warmup", type=int, default=1, help="untimed replans first (CUDA start-up, kernel compiles)")
    lat.add_argument("--repeats", type=int, default=3, help="timed replans; the median is reported")
    lat.add_argument("--no-prune", action="store_true", help="keep every hand particle (the model's rollout_samples)")
    lat.add_argument("--out")
    lg = sub.add_parser("lag")
    lg.add_argument("--preset", default="configs/plan/table1_cpu.yaml", help="closed-loop config (scene, action space)")
    lg.add_argument("--hand", default="xhand")
    lg.add_argument("--primitive", default="PalmPress")
    lg.add_argument("--params", nargs="*", default=["yaw=-0.7854", "dz=-0.0154"],
                    help="name=value of the primitive's parameters (others: the middle of their bounds)")
    lg.add_argument("--settle", nargs="+", type=int, default=[0, 4, 8], help="settle_steps values to compare")
    lg.add_argument("--hold", type=int, default=13, help="held steps after the primitive")
    lg.add_argument("--seed", type=int, default=0)
    lg.add_argument("--out")
    a = ap.parse_args(argv)
    if a.what == "reach":
        res = reach(a.hands, a.seeds, a.per_seed, a.steps, a.preset, a.no_descent)
    elif a.what == "lag":
        try:
            params = {k: float(v) for k, v in (x.split("=", 1) for x in a.params)}
        except ValueError:
            raise SystemExit(f"lag: --params takes name=value pairs, got {a.params}") from None
        res = lag(a.preset, a.hand, a.primitive, params, a.settle, a.hold, a.seed)
    else:
        res = latency(a.samples, a.iterations, a.horizon, a.steps, a.hand, a.device, a.object_particles,
                      a.serial_samples, not a.no_prune, a.warmup, a.repeats)
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
