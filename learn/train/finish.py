"""The end of a run (rank 0): loss curves, the final evaluation of best.pt, summary.json (written last)."""
from __future__ import annotations

import json

from crosshand.core.atomic import write_bytes_atomic
from crosshand.learn.train.plots import plot_loss_curves, read_metrics


def finish(run, stopped_early: bool):
    from crosshand.learn.train.trainer import TrainResult

    paths, cfg, ctx = run.paths, run.cfg, run.ctx
    result = TrainResult(run_dir=paths.root, best_checkpoint=paths.best, last_checkpoint=paths.last,
                         epochs_run=len(read_metrics(paths.metrics)) if ctx.is_main else 0,
                         best_val_loss=float(run.best), stopped_early=stopped_early,
                         resumed_from_epoch=run.resumed_from, selection=run.selection)
    if not ctx.is_main:
        return result
    plot_loss_curves(paths.metrics, paths.plot)
    if cfg.final_eval and run.mixture.val_episodes() and paths.best.is_file():
        from crosshand.learn.checkpoint import load_world_model
        from crosshand.learn.evaluate import evaluate_episodes, format_markdown

        eps = run.mixture.val_episodes()
        if cfg.eval.max_episodes:
            eps = eps[:cfg.eval.max_episodes]
        result.eval = evaluate_episodes(load_world_model(paths.best, ctx.device), eps, cfg.eval.horizons, ctx.device,
                                        emd=cfg.eval.emd, contact_distance=cfg.eval.contact_distance,
                                        progress=cfg.progress)
        write_bytes_atomic(paths.root / "eval.json", json.dumps(result.eval, indent=1).encode())
        write_bytes_atomic(paths.root / "eval.md", format_markdown(result.eval, "Validation episodes").encode())
    result.summary = {"best_val_loss": result.best_val_loss, "selection": run.selection,
                      "epochs_run": result.epochs_run, "stopped_early": stopped_early,
                      "resumed_from_epoch": run.resumed_from, "best_checkpoint": str(paths.best),
                      "sources": run.mixture.summary(), "stats": run.model.stats(), "device": str(ctx.device),
                      "parallel": run.parallel}
    if run.warm_start is not None:  # the checkpoint this run started from (kept across resumes)
        result.summary["init_from"] = run.warm_start
    write_bytes_atomic(paths.summary, json.dumps(result.summary, indent=1).encode())
    return result
