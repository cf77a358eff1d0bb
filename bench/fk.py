"""Batched FK + hand particles per second: crosshand.robots.kinematics against calling pytorch-kinematics'
public API plus a naive per-link transform loop, measured in the same run on the same inputs.

    python bench/fk.py                           # CPU, 1 / 1k / 100k configurations, Shadow (no forearm)
    python bench/fk.py --device cuda             # on a GPU
    python bench/fk.py --hand ability --sizes 1,1000

Baseline per call: expand mimic joints, `chain.forward_kinematics(q_full)` (a dict of Transform3d,
one per frame), then for every link with particles `T_wrist @ T_root @ T_link` and
`Transform3d.transform_points` on that link's points, concatenated. Ours: one
`forward_kinematics_tensor` pass, wrist composed per link, one gather + matmul for all particles.
One line per size: `configs/s`, `particles/s`, `ratio=<baseline time / ours>` (end to end, and for
the particle step alone given the link poses) and the device name; each side
is timed in alternation (best of --repeats) because shared machines are noisy. The two outputs are
compared (max abs difference printed) so the speed-up is not bought with a wrong answer.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_device import device_name  # noqa: E402  (bench/ is on sys.path just above)


def make_baseline(kin):
    """pytorch-kinematics' public dict API + a per-link Python loop (what one writes first)."""
    import torch

    hand, chain = kin.hand, kin.chain
    pts, ids = kin.particle_arrays()
    per_link = [(hand.link_names[l], pts[ids == l]) for l in range(len(hand.link_names)) if bool((ids == l).any())]
    order = torch.cat([torch.nonzero(ids == l).flatten() for l in range(len(hand.link_names)) if bool((ids == l).any())])
    inverse = torch.empty_like(order)
    inverse[order] = torch.arange(len(order), device=order.device)
    base_offset = kin.T_wrist_root

    def fk(q, W):
        return chain.forward_kinematics(q @ kin.E.T + kin.c), W @ base_offset  # dict name -> Transform3d [B]

    def transform(frames, base):
        import pytorch_kinematics.transforms as tf

        outs = []
        for name, p in per_link:
            T = tf.Transform3d(matrix=base @ frames[name].get_matrix())
            outs.append(T.transform_points(p).reshape(base.shape[0], -1, 3))  # [B, n_l, 3]
        return torch.cat(outs, dim=1)[:, inverse]  # back to the particle order of ours

    def run(q, W):
        return transform(*fk(q, W))

    run.fk, run.transform = fk, transform
    return run


def time_best(fn, sync, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        sync()
        t = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hand", default="shadow_no_forearm")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--sizes", default="1,1000,100000", help="comma-separated batch sizes")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from crosshand.robots.registry import get_hand

    hand = get_hand(args.hand)
    kin = hand.kinematics(args.device, args.dtype)
    ne = kin.particle_arrays()[0].shape[0]
    baseline = make_baseline(kin)
    sync = (lambda: torch.cuda.synchronize()) if args.device.startswith("cuda") else (lambda: None)
    name = device_name(args.device)
    print(f"# bench/fk.py hand={hand.uid} dof={hand.dof} links={len(hand.link_names)} particles={ne} "
          f"dtype={args.dtype} device={name} torch={torch.__version__}")
    rng = np.random.default_rng(0)
    for B in (int(s) for s in args.sizes.split(",")):
        q = torch.as_tensor(hand.sample_q(B, seed=1), dtype=kin.dtype, device=kin.device)
        W = torch.eye(4, dtype=kin.dtype, device=kin.device).repeat(B, 1, 1)
        W[:, :3, 3] = torch.as_tensor(rng.normal(size=(B, 3)) * 0.1, dtype=kin.dtype, device=kin.device)
        with torch.no_grad():
            ours_out, base_out = kin.particles(q, W), baseline(q, W)  # warm-up + correctness
            diff = float((ours_out - base_out).abs().max())
            del ours_out, base_out
            # small batches are microseconds to milliseconds: many more rounds to beat the noise
            reps = args.repeats * (20 if B <= 10 else 5 if B <= 10_000 else 1)
            T_lb, frames = kin.link_poses_lb(q, W), baseline.fk(q, W)  # inputs of the particle step alone
            t_ours = t_base = t_ours_p = t_base_p = float("inf")
            for _ in range(reps):  # alternate the sides
                t_ours = min(t_ours, time_best(lambda: kin.particles(q, W), sync, 1))
                t_base = min(t_base, time_best(lambda: baseline(q, W), sync, 1))
                t_ours_p = min(t_ours_p, time_best(lambda: kin.particles_from_link_poses(T_lb), sync, 1))
                t_base_p = min(t_base_p, time_best(lambda: baseline.transform(*frames), sync, 1))
            del T_lb, frames
        print(f"B={B:<7d} ours {B / t_ours:11.1f} configs/s {B * ne / t_ours:10.3g} particles/s | "
              f"baseline {B / t_base:11.1f} configs/s | ratio={t_base / t_ours:.2f} "
              f"(particle step alone: ratio={t_base_p / t_ours_p:.2f}, ours {1e3 * t_ours_p:.3g} ms) "
              f"max|diff|={diff:.2e} m device={name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
