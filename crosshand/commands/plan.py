"""`crosshand plan --config configs/plan/<preset>.yaml [a.b=c ...]`: model-predictive control in the simulator.

Observe -> plan (CEM/MPPI over the hand's primitives, with a world-model checkpoint or the
simulator itself as dynamics) -> execute the first primitive(s) -> repeat `replans` times.
Writes config.yaml, metrics.json (Chamfer and EMD per step), step_<k>.png and run.gif into `out`.
"""
from __future__ import annotations

import argparse
import json

HELP = "plan and execute primitives towards a target shape or box pose (world model or simulator dynamics)"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="crosshand plan", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="overrides: dotted keys, e.g. hand=xhand target.letter=R dynamics=runs/m/best.pt "
                                       "planner.samples=300 action.horizon=3 replans=5 out=runs/plan/x")
    p.add_argument("--config", help="YAML preset (configs/plan/*.yaml)")
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    p.add_argument("--no-progress", action="store_true")
    args, overrides = p.parse_known_args(argv)

    from crosshand.core.config import config_to_yaml, load_config
    from crosshand.plan.closed_loop import PlanRunConfig, run

    cfg = load_config(PlanRunConfig, args.config, overrides)
    if args.print_config:
        print(config_to_yaml(cfg))
        return 0

    def show(k: int, row: dict) -> None:
        plan = ", ".join(f"{s['name']}({', '.join(f'{a}={v:.3g}' for a, v in s['params'].items())})" for s in row["plan"])
        print(f"step {row['step']}: CD {row['cd'] * 1e3:.2f}e-3 m, EMD {row['emd'] * 1e3:.2f}e-3 m, "
              f"replan {row['replan_s']:.1f} s, plan {plan}", flush=True)

    m = run(cfg, progress=not args.no_progress, on_step=show)
    print(json.dumps({"out": cfg.out, "initial": m["initial"], "final": m["final"]}))
    return 0
