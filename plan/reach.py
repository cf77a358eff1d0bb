"""Reach of a hand's primitives: does a random primitive's commanded hand come to the object at all?

A planner can only choose among primitives that touch the object; a hand whose random primitives
close in the air plans nothing. Per primitive, the share of random parameter vectors (uniform in
the bounds) whose commanded hand reaches the dough: some hand particle, at some control step,
comes within one particle spacing of a dough particle. Kinematic (FK of the commanded motion, no
physics); the dough is drawn and the hand placed as the plasticine env's reset does (its own
placement rule, `_start_wrist`, on the drawn dough's top and footprint), one dough per seed.

    from crosshand.plan.reach import primitive_reach
    env = make_env(load_env_config("configs/envs/plasticine.yaml", ["hand=human", "articulation.convex=hull"]))
    primitive_reach(env, seeds=16, per_seed=4)   # {"FingersPinch": 1.0, ..., "all": 0.96}
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np


def place_over_dough(env: Any, dough: np.ndarray, seed: int) -> np.ndarray:
    """The reset's wrist pose [7] (xyz + wxyz) for scene 0 of a plasticine env over `dough` [n, 3]
    (the env's placement rule reads the dough's top and footprint; no physics is run)."""
    env._dough_top[0] = dough[:, 2].max()
    env._dough_xy[0] = dough[:, :2].min(0), dough[:, :2].max(0)
    return env._start_wrist(0, np.random.default_rng(seed))


def primitive_reach(env: Any, seeds: int | Sequence[int] = 16, per_seed: int = 4, steps: int = 10,
                    no_descent: bool = False, primitives: Optional[Sequence[str]] = None,
                    rng: Optional[np.random.Generator] = None) -> dict[str, float]:
    """{primitive: share of random primitives reaching the dough, "all": the share over all of
    them} for the hand of a plasticine env (module doc). `seeds`: how many doughs (0..n-1) or
    their seeds; `no_descent`: the pinches with dz = 0 (the primitives before they had a descent)."""
    import torch
    from scipy.spatial import cKDTree

    from crosshand.core.frames import pose_to_matrix
    from crosshand.sim.envs.dough import sample_dough

    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    spacing = env.config.dough.particle_spacing(env.config.mpm.dx)
    names = list(primitives) if primitives is not None else env.primitive_names()
    prims = {n: env.hand.primitives()[n] for n in names}
    hits = {n: 0 for n in prims}
    rng = rng if rng is not None else np.random.default_rng(0)
    for seed in seed_list:
        dough, _, _ = sample_dough(env.config.dough, env.config.mpm.dx, np.random.default_rng(seed))
        W0 = pose_to_matrix(*np.split(place_over_dough(env, dough, seed), [3]))
        tree = cKDTree(dough)
        for name, prim in prims.items():
            params = prim.sample(per_seed, rng)
            if no_descent and "dz" in prim.param_names and name != "PalmPress":
                params[:, prim.param_names.index("dz")] = 0.0
            tr = prim.trajectory(params, steps, start_wrist=W0)
            with torch.no_grad():
                X = env.kin.particles(torch.as_tensor(tr.q.reshape(-1, env.hand.dof), dtype=env.kin.dtype),
                                      torch.as_tensor(tr.wrist.reshape(-1, 4, 4), dtype=env.kin.dtype)).numpy()
            d = tree.query(X.reshape(-1, 3))[0].reshape(per_seed, -1)
            hits[name] += int((d.min(1) < spacing).sum())
    n = len(seed_list) * per_seed
    out = {k: v / n for k, v in hits.items()}
    out["all"] = sum(hits.values()) / (n * len(prims))
    return out


def reach_interval(env: Any, seeds: int | Sequence[int] = 16, per_seed: int = 4, steps: int = 10,
                   rng: Optional[np.random.Generator] = None) -> dict[str, dict[str, float]]:
    """The reach of `primitive_reach` with a 95 % interval that counts doughs, not draws.

    The draws on one dough share its shape and the hand's placement over it, so they are not
    independent (a hard dough fails most of its draws together): the unit is the dough. Per
    primitive, the share on each dough, then their mean and the Student t half-width over the n
    doughs (n - 1 degrees of freedom). Returns {primitive: {"mean", "half_width", "low", "high",
    "doughs", "draws"}}, "all" included."""
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    rng = rng if rng is not None else np.random.default_rng(0)
    rows = [primitive_reach(env, [s], per_seed, steps, rng=rng) for s in seed_list]
    return {k: clustered_interval([r[k] for r in rows], per_seed) for k in rows[0]}


def clustered_interval(shares: Sequence[float], per_seed: int) -> dict[str, float]:
    """Mean and 95 % Student-t interval of per-dough shares (reach_interval's doc); n = 1: nan."""
    from crosshand.core.stats import t_half_width

    v = np.asarray(shares, np.float64)
    n = len(v)
    hw = t_half_width(v)
    m = float(v.mean())
    return {"mean": m, "half_width": hw, "low": m - hw, "high": m + hw, "doughs": n, "draws": n * per_seed}
