"""`crosshand sweep --config configs/sweeps/<preset>.yaml`: embodiment-scaling or co-training sweeps."""
from __future__ import annotations

import argparse
import sys

HELP = "run a world-model sweep (embodiment scaling / co-training ratio) through Ray; re-runs skip finished trials"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="crosshand sweep", description=HELP,
                                epilog="overrides: dotted keys of the sweep config, e.g. hands='[ability, xhand]'. "
                                       "GPUs: resources.gpus=1 (one trial per GPU; 0.5 packs two) with "
                                       "base_overrides='[device=auto]'; a cluster: --ray-address HOST:PORT")
    p.add_argument("--config", help="YAML preset (configs/sweeps/*.yaml)")
    p.add_argument("--ray-address", help="Ray cluster address (default: a local Ray instance)")
    p.add_argument("--backend", choices=["ray", "local"], help="local: serial, in-process (no Ray)")
    p.add_argument("--num-cpus", type=int, help="size of the local Ray instance")
    p.add_argument("--num-gpus", type=int, help="GPUs of the local Ray instance (default: all Ray detects)")
    p.add_argument("--dry-run", action="store_true", help="list the trials and exit")
    p.add_argument("--aggregate-only", action="store_true", help="only rebuild tables and plots from results/")
    args, overrides = p.parse_known_args(argv)

    from crosshand.core.config import save_config
    from crosshand.learn.sweep.aggregate import aggregate
    from crosshand.learn.sweep.runner import result_path, run_trials
    from crosshand.learn.sweep.trials import (absolutize_paths, check_same_sweep, check_trial_devices, enumerate_trials,
                                              load_sweep_config,
                                    run_trial, sweep_dict)

    cfg = load_sweep_config(args.config, overrides)
    if args.backend:
        cfg.backend = args.backend
    if args.ray_address:
        cfg.ray_address, cfg.backend = args.ray_address, "ray"
    if args.num_cpus:
        cfg.num_cpus = args.num_cpus
    if args.num_gpus is not None:
        cfg.num_gpus = args.num_gpus
    cfg = absolutize_paths(cfg)
    trials = enumerate_trials(cfg)
    if args.dry_run:
        for t in trials:
            print(("done  " if result_path(cfg.out_dir, t["id"]).is_file() else "todo  ") + t["id"])
        print(f"{len(trials)} trials")
        return 0
    check_trial_devices(cfg, trials)
    check_same_sweep(cfg)
    save_config(cfg, f"{cfg.out_dir}/sweep.yaml")
    report = None
    if not args.aggregate_only:
        print(f"sweep {cfg.kind}: {len(trials)} trials, backend={cfg.backend}", flush=True)
        try:
            report = run_trials(trials, run_trial, sweep_dict(cfg), cfg.out_dir, backend=cfg.backend,
                                ray_address=cfg.ray_address, num_cpus=cfg.num_cpus, cpus_per_trial=cfg.resources.cpus,
                                gpus_per_trial=cfg.resources.gpus, num_gpus=cfg.num_gpus,
                                on_done=lambda tid, status: print(f"{status:6s} {tid}", flush=True))
        except KeyboardInterrupt:
            print(f"crosshand sweep: interrupted; finished trials are kept in {cfg.out_dir}/results, a re-run "
                  f"skips them and resumes the others", file=sys.stderr)
            return 130
        print(report.line())
        for tid, err in report.failed.items():
            print(f"FAILED {tid}: {err}  (details: {cfg.out_dir}/failed/{tid}.json)")
    agg = aggregate(cfg.out_dir, cfg.kind, cfg.plotted_metric())
    print("tables: " + ", ".join(agg["tables"]))
    if agg["plots"]:
        print("plots: " + ", ".join(agg["plots"]))
    return 1 if report and report.failed else 0
