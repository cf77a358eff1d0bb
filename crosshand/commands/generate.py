"""`crosshand generate --config configs/data/<preset>.yaml [a.b=c ...]`: random interaction datasets."""
from __future__ import annotations

import argparse

HELP = "generate random interaction episodes per hand and task (Ray-parallel, resumable)"

EXIT_FAILURES = 3  # some episodes failed (the others were written; re-running retries the failed ones)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="crosshand generate", description=HELP,
        epilog="overrides: dotted keys, e.g. episodes=10 hands='[ability]' batch=2 "
               "envs.plasticine.mpm.dx=0.01 domain.observe.count=500. A killed run resumes when re-run "
               f"with the same config; a dataset root written by another config is refused (naming the differing keys). "
               "A preset's env_factory is Python code that every worker imports and runs: read presets from "
               f"elsewhere before running them. Exit status {EXIT_FAILURES}: some episodes failed (listed in the summary).")
    parser.add_argument("--config", help="YAML preset (configs/data/*.yaml)")
    parser.add_argument("--ray-address", help="join this Ray cluster (e.g. auto, ray://head:10001) "
                                              "instead of starting a local one")
    parser.add_argument("--workers", type=int, help="worker processes (default: all CPU cores)")
    parser.add_argument("--backend", choices=["ray", "local"], help="local: in-process and serial (debugging)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    parser.add_argument("--plan", action="store_true", help="print how many episodes are complete / owed and exit")
    args, overrides = parser.parse_known_args(argv)
    for flag, key in ((args.ray_address, "ray_address"), (args.workers, "workers"), (args.backend, "backend")):
        if flag is not None:
            overrides.append(f"{key}={flag}")

    from crosshand.core.config import config_to_yaml, load_config
    from crosshand.sim.generate.config import GenerateConfig

    cfg = load_config(GenerateConfig, args.config, overrides)
    if args.print_config:
        print(config_to_yaml(cfg), end="")
        return 0
    from rich.console import Console

    console = Console(stderr=True)
    if args.plan:
        from crosshand.sim.generate.runner import plan

        cfg.validate()
        units, done, _ = plan(cfg, remove_stale=False)  # --plan changes nothing
        owed = sum(len(u.indices) for u in units)
        print(f"{done} complete, {owed} owed in {len(units)} work units of up to {cfg.batch} episodes")
        return 0
    from crosshand.sim.generate.runner import run

    summary = run(cfg, console=console)
    summary.render(Console())
    return EXIT_FAILURES if summary.failures else 0
