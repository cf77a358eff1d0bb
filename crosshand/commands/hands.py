"""`crosshand hands list | show <uid> --out <png> | suggest <uid>`: the registered hands.

list     one line per hand: uid, DoF, particle count, source (generated hands are built on first use)
show     the particle hand (FK of its surface particles) at rest and at the end of each primitive,
         from the side and from above, as a PNG (matplotlib, no display needed)
suggest  primitive maps for a hand fitted from its kinematics, as YAML to paste into its file
"""
from __future__ import annotations

import argparse
import sys

HELP = "list the hands, render one as particles, or suggest primitive maps"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crosshand hands", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="uid, DoF, particle count, source of every hand")
    s = sub.add_parser("show", help="render the particle hand in a few primitive poses")
    s.add_argument("uid")
    s.add_argument("--out", required=True, help="PNG file to write")
    s.add_argument("--dpi", type=int, default=110)
    g = sub.add_parser("suggest", help="print fitted primitive maps (YAML) for a hand")
    g.add_argument("uid")
    return p


def _list() -> int:
    from crosshand.robots.registry import get_description, list_hands

    rows = []
    for uid in list_hands():
        if "<" in uid:  # a generator taking an argument, e.g. procedural/<seed>
            rows.append((uid, "varies", "varies", "generator: any integer seed"))
            continue
        try:
            d = get_description(uid)
            rows.append((uid, str(d.dof), str(d.particles.count), d.source))
        except Exception as e:  # one broken hand must not hide the others
            rows.append((uid, "?", "?", f"error: {e}"))
    w = max(len(r[0]) for r in rows)
    print(f"{'uid':<{w}}  {'dof':>6}  {'particles':>9}  source")
    for uid, dof, n, src in rows:
        print(f"{uid:<{w}}  {dof:>6}  {n:>9}  {src}")
    return 0


def show_poses(hand) -> list[tuple[str, "object", "object"]]:
    """(label, q [dof], wrist [4,4]) for the rest pose and the end of each primitive."""
    import numpy as np

    poses = [("rest", hand.rest_q, np.eye(4))]
    for name, prim in hand.primitives().items():
        if name == "PalmPress":
            p = [0.0, prim.low[1]]  # deepest press
        elif name == "Push":
            p = [prim.high[0], 0.0, prim.low[2]]  # forward, fewest fingers in contact
        else:
            p = [0.0, 1.0, 0.0]  # fully closed, no turn, no descent
        traj = prim.trajectory(np.array(p), steps=2)
        label = name if name != "Push" else f"Push ({int(prim.low[2])} finger)"
        poses.append((label, traj.q[-1], traj.wrist[-1]))
    return poses


def render_hand(uid: str, out: str, dpi: int = 110) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import torch

    from crosshand.robots.registry import get_hand

    hand = get_hand(uid)
    kin = hand.kinematics("cpu", "float32")
    poses = show_poses(hand)
    q = torch.as_tensor(np.stack([p[1] for p in poses]), dtype=torch.float32)
    W = torch.as_tensor(np.stack([p[2] for p in poses]), dtype=torch.float32)
    X = kin.particles(q, W).numpy()  # [P, Ne, 3]
    link_ids = hand.particles().link_ids
    centre = X.reshape(-1, 3).mean(0)
    half = np.abs(X.reshape(-1, 3) - centre).max() * 1.05
    fig = plt.figure(figsize=(3.2 * len(poses), 6.4))
    for c, (label, _, _) in enumerate(poses):
        for r, (elev, azim, view) in enumerate([(0, -90, "side (-y)"), (90, -90, "top (+z)")]):
            ax = fig.add_subplot(2, len(poses), 1 + c + r * len(poses), projection="3d")
            ax.scatter(X[c, :, 0], X[c, :, 1], X[c, :, 2], c=link_ids, cmap="tab20", s=3, depthshade=False)
            ax.view_init(elev=elev, azim=azim)
            for setter, k in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
                setter(centre[k] - half, centre[k] + half)
            ax.set_box_aspect((1, 1, 1))
            ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
            ax.set_title(f"{label}\n{view}" if r == 0 else view, fontsize=9)
    fig.suptitle(f"{hand.uid}: {hand.dof} DoF, {X.shape[1]} particles (colour = link; "
                 f"wrist at origin, palm down, fingers +x)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _suggest(uid: str) -> int:
    from crosshand.robots.primitive_fit import suggest_primitive_specs
    from crosshand.robots.registry import get_hand

    specs = suggest_primitive_specs(get_hand(uid))
    print("primitives:")
    for name, s in specs.items():
        print(f"  {name}:")
        print("    bounds: {" + ", ".join(f"{k}: [{v[0]:.4g}, {v[1]:.4g}]" for k, v in s.bounds.items()) + "}")
        if s.start:
            print("    start: {" + ", ".join(f"{k}: {v:.4f}" for k, v in s.start.items()) + "}")
        if s.groups:
            print("    groups:")
            for g, js in s.groups.items():
                print(f"      {g}: {{" + ", ".join(f"{k}: {v:.4f}" for k, v in js.items()) + "}")
    return 0


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.cmd == "list":
        return _list()
    if args.cmd == "show":
        print(render_hand(args.uid, args.out, args.dpi))
        return 0
    if args.cmd == "suggest":
        return _suggest(args.uid)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
