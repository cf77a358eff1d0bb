"""`crosshand train --config configs/learn/<preset>.yaml [a.b=c ...]`: train a particle world model.

Data-parallel over N processes (GPUs of one host with NCCL, CPU processes with gloo), same
config and overrides:

    torchrun --nproc-per-node N -m crosshand.cli train --config ...
    crosshand train --nproc N --config ...     # replaces itself with that torchrun command

Effective batch = optim.batch_size x N; effective lr = optim.lr (x N with optim.scale_lr=true).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

HELP = "train the particle world model (YAML preset + dotted overrides; resumes a killed run; --nproc N: DDP)"


def torchrun_command(nproc: int, argv: list[str]) -> list[str]:
    """The torchrun command line that runs `crosshand train argv` in nproc processes on this host."""
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={nproc}",
            "-m", "crosshand.cli", "train", *argv]


def _without_nproc(argv: list[str]) -> list[str]:
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--nproc":
            skip = True
        elif not a.startswith("--nproc="):
            out.append(a)
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="crosshand train", description=HELP,
                                     epilog="overrides: dotted keys, e.g. optim.epochs=5 device=cpu "
                                            "data.sources='[{path: runs/data/push, domain: sim}]'. "
                                            "Multi-process: torchrun --nproc-per-node N -m crosshand.cli train ... "
                                            "(or --nproc N)")
    parser.add_argument("--config", help="YAML preset (configs/learn/*.yaml)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    parser.add_argument("--nproc", type=int, default=0,
                        help="data-parallel processes on this host (runs torchrun; one per GPU on CUDA)")
    args, overrides = parser.parse_known_args(argv)

    from crosshand.core.config import config_to_yaml, load_config
    from crosshand.core.errors import ConfigError
    from crosshand.learn.train.config import TrainConfig

    cfg = load_config(TrainConfig, args.config, overrides)
    if args.print_config:
        print(config_to_yaml(cfg), end="")
        return 0
    from crosshand.learn.train.distributed import init_from_env, launched_by_torchrun, set_nccl_env, shutdown

    if args.nproc < 0:
        raise ConfigError(f"--nproc must be >= 1, got {args.nproc}")
    if args.nproc > 1 and not launched_by_torchrun():
        set_nccl_env()  # inherited by torchrun and its workers
        cmd = torchrun_command(args.nproc, _without_nproc(argv))
        sys.stdout.flush()
        os.execv(sys.executable, cmd)  # this process becomes torchrun: a kill reaches the launcher itself
    from crosshand.learn.train.trainer import train

    ctx = init_from_env(cfg.device)
    try:
        result = train(cfg, ctx=ctx)
    except KeyboardInterrupt as e:  # Ctrl-C: one line; the run resumes from its last checkpoint
        print(f"crosshand train: {e or 'interrupted; run the same command again to resume'}", file=sys.stderr)
        return 130
    finally:
        shutdown(ctx)
    if not ctx.is_main:
        return 0
    print(json.dumps({"run_dir": str(result.run_dir), "best_checkpoint": str(result.best_checkpoint),
                      "best_val_loss": result.best_val_loss, "epochs_run": result.epochs_run,
                      "stopped_early": result.stopped_early, "resumed_from_epoch": result.resumed_from_epoch,
                      **{k: result.summary.get("parallel", {}).get(k) for k in
                         ("world_size", "effective_batch_size", "effective_lr")}}))
    if result.eval:
        from crosshand.learn.evaluate import format_markdown

        print(format_markdown(result.eval))
    return 0
