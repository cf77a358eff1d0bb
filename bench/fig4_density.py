"""Why a world model trained on simulated clouds runs away on camera clouds: the object-object
in-degree (how many neighbours a dough point sums messages from) of the training clouds against the
evaluation's, and the model's rollout with the in-degree cap (model.max_neighbors) lowered at
inference only, on the same held-out measured clouds.

With model.aggregation=sum (the default; configs/learn/plasticine.yaml averages since session 13) the
graph network sums its relation messages (learn/model/graph_net.py), so a node's input grows with
its neighbour count. The cpu-scale simulated episodes carry 50 dough particles (in-degree ~6 within the
15 mm radius); 300 camera points of the same dough give ~16, the cap. Lowering the cap at inference is
the causal test: the points, the model and its weights stay, only the neighbour count changes.
Scoring at several point counts (--eval-points 50 100 300) shows the other side: a model whose
relations are averaged (model.aggregation=mean) should not depend on the density it is fed.

    python bench/fig4_density.py --checkpoints runs/reproduce_cpu/fig4/trials/cot__plasticine__rsim_only__s0/checkpoints/best.pt \
        --caps 16 8 6 4          # prints the in-degree table, then one line per checkpoint and cap
    python bench/fig4_density.py --checkpoints A.pt B.pt --caps 16 --eval-points 50 100 300
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def in_degree(points: np.ndarray, radius: float, cap: int) -> np.ndarray:
    """[N] neighbours of each point within radius (itself excluded), at most cap: the model's object
    relations (learn/model/neighbors.py: the nearest cap within the radius)."""
    from scipy.spatial import cKDTree

    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be [N, 3], got {points.shape}")
    if not radius > 0 or cap < 1:
        raise ValueError(f"radius must be > 0 and cap >= 1, got {radius}, {cap}")
    counts = np.array([len(n) - 1 for n in cKDTree(points).query_ball_point(points, radius)])
    return np.minimum(counts, cap)


def episode_degrees(episodes, radius: float, cap: int, frames=(3, 10, 17)) -> np.ndarray:
    return np.concatenate([in_degree(e.obj[t].astype(np.float64), radius, cap)
                           for e in episodes for t in frames if t < e.num_frames])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim", default="runs/reproduce_cpu/data/sim/*/plasticine", help="the simulated training episodes")
    ap.add_argument("--real", default="runs/reproduce_cpu/data/real/*/plasticine", help="the measured episodes (held-out split scored)")
    ap.add_argument("--points", type=int, nargs="+", default=[50, 100, 300], help="measured points per frame")
    ap.add_argument("--checkpoints", nargs="*", default=[])
    ap.add_argument("--caps", type=int, nargs="+", default=[16, 8])
    ap.add_argument("--eval-points", type=int, nargs="+", default=[300],
                    help="points per frame of the rollouts (the sweep's eval_points: 300); several: one line each")
    ap.add_argument("--hand-points", type=int, default=64, help="the sweep's hand_points")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    import torch

    from crosshand.learn.data.episodes import expand_paths, load_episode
    from crosshand.learn.data.mixture import split_episodes
    from crosshand.learn.sweep.reduce import keep_hand_points, subsample_measured

    torch.set_num_threads(args.threads)
    sim_files, real_files = expand_paths(args.sim), expand_paths(args.real)
    if not sim_files or not real_files:
        raise SystemExit(f"fig4_density: no episodes under {args.sim if not sim_files else args.real}")
    from crosshand.learn.checkpoint import load_world_model

    models = {ck: load_world_model(ck, "cpu") for ck in args.checkpoints}
    radius, cap = 0.015, 16  # the plasticine preset's model.radius_object and max_neighbors
    if models:
        first = next(iter(models.values())).cfg
        radius, cap = first.radius_object, first.max_neighbors
    sim = [load_episode(f) for f in sim_files]
    _, held = split_episodes(keep_hand_points([load_episode(f) for f in real_files], args.hand_points), 0.2, 0)
    d = episode_degrees(sim, radius, cap)
    print(f"object-object in-degree (radius {radius * 1e3:g} mm, cap {cap}); simulated "
          f"({sim[0].obj.shape[1]} points): mean {d.mean():.2f}, at cap {np.mean(d == cap):.2f}")
    for n in args.points:
        d = episode_degrees(subsample_measured(held, n), radius, cap)
        print(f"  measured at {n:4d} points: mean {d.mean():.2f}, at cap {np.mean(d == cap):.2f}")
    sys.stdout.flush()

    from crosshand.learn.evaluate import evaluate_episodes

    keys = ("one_step_chamfer", "rollout10_chamfer", "rollout25_chamfer")
    for n in args.eval_points:
        scored = subsample_measured(held, n)
        for ck, model in models.items():
            trained_cap = model.cfg.max_neighbors
            for c in args.caps:
                model.cfg.max_neighbors = c  # read when each step's graph is built (build_graph)
                ev = evaluate_episodes(model, scored, [10, 25], "cpu", emd=False, first_frame=max(3, model.cfg.history))
                mean = {p: [1e3 * np.mean([r["values"][p][k] for r in ev["episodes"]]) for k in keys]
                        for p in ("model", "nothing_moves")}
                print(f"{ck} ({model.cfg.aggregation}) {n} points, cap {c}: 1/10/25-step Chamfer model "
                      + " / ".join(f"{v:.2f}" for v in mean["model"])
                      + " mm, nothing moves " + " / ".join(f"{v:.2f}" for v in mean["nothing_moves"]), flush=True)
            model.cfg.max_neighbors = trained_cap
    return 0


if __name__ == "__main__":
    sys.exit(main())
