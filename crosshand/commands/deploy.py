"""`crosshand deploy --config configs/real/<preset>.yaml [key=value ...] [--out DIR]`

Perceive -> plan -> safety -> execute -> record, K replans, on the simulator (backend: sim: the
project's env with virtual depth cameras) or on the robot (backend: hardware: xArm + Ability Hand or
XHand, RealSense cameras). Writes into --out (default runs/deploy/<preset name>): config.yaml, the run
as an h5 episode of domain real (episodes/...), renders/*.png and summary.json. Ctrl-C stops the
robot and still writes what was recorded. `safety.dry_run=true` prints the commands instead of
sending them. Overrides are dotted keys, e.g. `steps=3 planner.search.samples=16`.
See docs/deploy.md.
"""
from __future__ import annotations

import argparse
from pathlib import Path

HELP = "deploy a planner: perceive -> plan -> safety -> execute -> record (simulator or robot)"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="crosshand deploy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="deploy preset (configs/real/*.yaml)")
    p.add_argument("--out", default=None, help="run folder (default runs/deploy/<preset name>)")
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    p.add_argument("overrides", nargs="*", help="dotted key=value overrides")
    args = p.parse_args(argv)
    from crosshand.real.deploy.config import load_deploy_config

    cfg = load_deploy_config(args.config, args.overrides)
    cfg.validate()
    if args.print_config:
        from crosshand.core.config import config_to_yaml

        print(config_to_yaml(cfg), end="")
        return 0
    from crosshand.real.deploy.loop import run_deploy

    out = Path(args.out) if args.out else Path("runs") / "deploy" / Path(args.config).stem
    summary = run_deploy(cfg, out)
    c0, c1 = summary["initial_chamfer_m"], summary["final_chamfer_m"]
    if c0 is not None:
        print(f"Chamfer to the target: {c0 * 1e3:.2f} mm -> {c1 * 1e3:.2f} mm over {summary['frames']} frames "
              f"({summary['ended']}, {summary['seconds']['total_s']:.0f} s) -> {out}")
    if summary["ended"].startswith("interrupted"):
        return 130
    return 0 if summary["ended"] in ("completed", "goal reached") else 3
