"""The training loop of the world model: mixture batches, AMP, validation, early stopping, resume.

Run directory layout:
    config.yaml              the resolved config
    metrics.jsonl            one JSON line per epoch (train/val loss, SI metrics, timing)
    loss_curves.png
    checkpoints/last.pt      every epoch, with the training state (resume point)
    checkpoints/best.pt      best validation loss so far (model only)
    eval.json, eval.md       final evaluation of best.pt on the validation episodes
    summary.json             written last: the run finished

Resume: with resume=True and checkpoints/last.pt present, the model, optimiser, scaler, epoch
counter and early-stopping state are restored and training continues with the next epoch; metrics
lines of epochs after the checkpoint are dropped (they were written before a kill cut the epoch's
checkpoint short). The epoch order is a pure function of (seed, epoch), so a resumed run sees the
same batches as an uninterrupted one.

Data-parallel (issue 6, learn/train/distributed.py): under torchrun, ``train(cfg, ctx=init_from_env())``
shards every epoch's order across ranks, wraps the model in DDP (find_unused_parameters only when a
probe step leaves parameters without gradients), all-reduces the validation sums and counts,
broadcasts rank 0's early-stopping decision, and only rank 0 writes files. The effective batch
(per-process batch x world size) and learning rate are in every metrics line, summary.json, the
checkpoints ("parallel") and a comment at the end of config.yaml. A run may resume under a
different number of processes (the epoch order does not depend on it); the change is recorded.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from crosshand.core.atomic import write_bytes_atomic
from crosshand.core.config import config_to_dict, save_config
from crosshand.core.errors import ConfigError
from crosshand.learn.checkpoint import read_checkpoint, resolve_device, save_checkpoint, strip_wrapper_prefix, unwrap
from crosshand.learn.data.mixture import Mixture
from crosshand.learn.data.stats import compute_stats
from crosshand.learn.data.windows import collate
from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.distributed import (DistContext, all_reduce_sum, broadcast_from_main, ddp_wrapper,
                                     effective_hyperparameters, min_max, unused_parameters)
from crosshand.learn.train.objective import scene_losses
from crosshand.learn.train.plots import plot_loss_curves, read_metrics


class _Rows(torch.utils.data.Dataset):
    def __init__(self, fn: Callable, rows: Sequence):
        self.fn, self.rows = fn, rows

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int):
        return self.fn(self.rows[i])


def _loader(fn: Callable, rows: Sequence, batch_size: int, workers: int) -> torch.utils.data.DataLoader:
    return torch.utils.data.DataLoader(_Rows(fn, rows), batch_size=batch_size, shuffle=False, collate_fn=collate,
                                       num_workers=workers, persistent_workers=False)


@dataclass
class TrainResult:
    run_dir: Path
    best_checkpoint: Path
    last_checkpoint: Path
    epochs_run: int
    best_val_loss: float
    stopped_early: bool
    resumed_from_epoch: int | None
    eval: dict | None = None
    summary: dict[str, Any] = field(default_factory=dict)


def _amp_context(device: torch.device, enabled: bool):
    if device.type == "cuda" and enabled:
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return torch.autocast("cpu", enabled=False)


def _context(rank: int, world_size: int, device: torch.device | None, cfg: TrainConfig) -> DistContext:
    """A DistContext for callers that pass rank/world_size themselves (their process group, if any)."""
    device = device or resolve_device(cfg.device)
    if world_size == 1:
        return DistContext(device=device)
    import torch.distributed as dist

    if not dist.is_initialized():
        raise RuntimeError(f"train(rank={rank}, world_size={world_size}) needs an initialised process group "
                           f"(crosshand.learn.train.distributed.init_from_env under torchrun)")
    return DistContext(rank=rank, world_size=world_size, local_rank=device.index or 0,
                       backend=dist.get_backend(), device=device)


def train(cfg: TrainConfig, rank: int = 0, world_size: int = 1, episodes_by_source=None,
          wrap_model: Callable[[torch.nn.Module], torch.nn.Module] | None = None,
          device: torch.device | None = None, ctx: DistContext | None = None) -> TrainResult:
    """Train (or resume) the run in cfg.run_dir. With ctx (or rank/world_size and an initialised
    process group) this is one of world_size data-parallel processes; without wrap_model the
    model is wrapped in DDP whenever world_size > 1."""
    cfg.validate()
    ctx = ctx or _context(rank, world_size, device, cfg)
    rank, world_size, device = ctx.rank, ctx.world_size, ctx.device
    main = rank == 0
    run_dir = Path(cfg.run_dir)
    ckpt_dir = run_dir / "checkpoints"
    last_path, best_path = ckpt_dir / "last.pt", ckpt_dir / "best.pt"
    metrics_path = run_dir / "metrics.jsonl"
    if cfg.cpu_threads > 0:
        torch.set_num_threads(cfg.cpu_threads)
    torch.manual_seed(cfg.seed + rank)
    cfg_dict = config_to_dict(cfg)
    parallel = effective_hyperparameters(cfg.optim.batch_size, cfg.optim.lr, world_size, cfg.optim.scale_lr)
    parallel["backend"] = ctx.backend or "none"
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, run_dir / "config.yaml")
        with (run_dir / "config.yaml").open("a") as f:  # comments: the file still loads as a TrainConfig
            f.write(f"# this run: {world_size} process(es), backend {parallel['backend']}; effective batch "
                    f"{parallel['effective_batch_size']} ({cfg.optim.batch_size} per process x {world_size}); "
                    f"effective lr {parallel['effective_lr']:g} (linear scaling "
                    f"{'on' if cfg.optim.scale_lr else 'off'})\n")

    mixture = Mixture(cfg.data, n_clusters=cfg.model.n_clusters if cfg.model.hierarchical else 0, seed=cfg.seed,
                      episodes_by_source=episodes_by_source)
    dataset_info = {"schema_versions": sorted({e.schema_version for e in mixture.train_episodes()}),
                    "sources": mixture.summary(), "cotrain_ratio": cfg.data.cotrain_ratio,
                    "epoch_size": mixture.epoch_size,
                    "train_episode_names": [e.name for e in mixture.train_episodes()],
                    "val_episode_names": [e.name for e in mixture.val_episodes()]}

    start_epoch, best, bad_epochs, resumed_from = 0, math.inf, 0, None
    payload = read_checkpoint(last_path) if (cfg.resume and last_path.is_file()) else None
    if payload is not None:
        if WorldModelConfig(**payload["model_config"]) != cfg.model:
            raise ConfigError(f"{last_path}: the run to resume has a different model config; use a new run_dir "
                              f"or resume=false")
        stats = payload["stats"]
    else:
        stats = compute_stats(mixture, cfg.data.stats_windows)
    model = ParticleWorldModel(cfg.model)
    model.set_stats(stats)
    if payload is not None:
        model.load_state_dict(strip_wrapper_prefix(payload["state_dict"]))
    model.to(device)
    if wrap_model is None and ctx.distributed:
        unused = _probe_unused(model, mixture, device, cfg)
        find_unused = bool(all_reduce_sum(ctx, torch.tensor([float(len(unused))]))[0] > 0)
        parallel["find_unused_parameters"] = find_unused
        wrap_model = ddp_wrapper(ctx, find_unused)
    net: torch.nn.Module = wrap_model(model) if wrap_model else model
    opt = torch.optim.AdamW(model.parameters(), lr=parallel["effective_lr"], weight_decay=cfg.optim.weight_decay)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.optim.lr_decay)
    if payload is not None:
        ts = payload["training_state"]
        opt.load_state_dict(ts["optimizer"])
        sched.load_state_dict(ts["scheduler"])
        start_epoch, best, bad_epochs = ts["epoch"] + 1, ts["best_val_loss"], ts["bad_epochs"]
        resumed_from = ts["epoch"]
        before = ts.get("parallel", {})
        if before.get("effective_lr", parallel["effective_lr"]) != parallel["effective_lr"]:
            # resumed with another world size under scale_lr: the decayed schedule of the new effective lr
            for g in opt.param_groups:
                g["lr"] = parallel["effective_lr"] * cfg.optim.lr_decay ** start_epoch
            sched.base_lrs = [parallel["effective_lr"]] * len(opt.param_groups)
        if before.get("world_size", world_size) != world_size:
            parallel["resumed_from_world_size"] = before["world_size"]
        if main:  # drop metrics of epochs the checkpoint does not contain
            kept = [r for r in read_metrics(metrics_path) if r.get("epoch", -1) <= ts["epoch"]]
            metrics_path.write_text("".join(json.dumps(r) + "\n" for r in kept))
        if ts.get("stopped", False):
            start_epoch = cfg.optim.epochs  # finished (early stop) before the kill: nothing left to do
    elif main and metrics_path.exists():
        metrics_path.unlink()
    lo, hi = min_max(ctx, float(start_epoch))
    if lo != hi:
        raise RuntimeError(f"ranks disagree on the epoch to resume from ({lo:g} .. {hi:g}): was {last_path} "
                           f"rewritten while the processes started?")

    bs = cfg.optim.batch_size
    steps = cfg.optim.steps_per_epoch or max(1, -(-mixture.epoch_size // (bs * world_size)))
    val_rows = mixture.val_rows()[rank::world_size]
    stopped_early = False
    progress = None
    if main and cfg.progress:
        from crosshand.core.progress import progress_bar

        progress = progress_bar()
        progress.start()
        task = progress.add_task("train", total=(cfg.optim.epochs - start_epoch) * steps)
    try:
        for epoch in range(start_epoch, cfg.optim.epochs):
            t0 = time.perf_counter()
            net.train()
            rows = mixture.sampler.epoch(epoch, rank, world_size)
            need = steps * bs
            if len(rows) < need:  # a fixed step count: cycle the epoch order
                rows = np.concatenate([rows] * (-(-need // max(1, len(rows)))))
            rows = rows[:need]
            losses, graphs, grad_norms = [], 0, []
            for b in _loader(mixture.train_sample, rows, bs, cfg.data.num_workers):
                b = b.to(device, non_blocking=True)
                with _amp_context(device, cfg.amp):
                    pred = net(b)
                loss_g, _ = scene_losses(pred, b, model.obj_disp_scale, cfg.loss.no_correspondence, cfg.loss.sinkhorn_eps)
                loss = loss_g.mean()
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"epoch {epoch}: training loss is {loss.item()} (try a smaller optim.lr)")
                opt.zero_grad(set_to_none=True)
                loss.backward()  # under DDP: the gradients are now averaged over the ranks
                # the norm of the (all-reduced) gradient before clipping, a metric: N processes with
                # batch b must show the same norms as one process with batch N x b
                grad_norms.append(torch.nn.utils.clip_grad_norm_(
                    model.parameters(), cfg.optim.grad_clip if cfg.optim.grad_clip > 0 else math.inf).detach())
                opt.step()
                losses.append(loss.item())
                graphs += b.num_graphs
                if progress is not None:
                    progress.update(task, advance=1, description=f"epoch {epoch} loss {losses[-1]:.3g}")
            train_time = time.perf_counter() - t0
            sched.step()
            # every rank's batches have bs scenes: the mean of the rank means is the mean over all scenes
            train_loss = float(all_reduce_sum(ctx, torch.tensor([float(np.mean(losses))], dtype=torch.float64))[0]) / world_size
            val = validate(model, mixture, val_rows, device, cfg, bs, ctx)
            val_loss = val["val_loss"] if val["val_windows"] else train_loss
            improved = val_loss < best * (1.0 - cfg.min_delta)
            if improved:
                best, bad_epochs = val_loss, 0
            else:
                bad_epochs += 1
            stop = cfg.early_stopping_patience > 0 and bad_epochs >= cfg.early_stopping_patience
            # the metrics are all-reduced, so the ranks agree already; rank 0's word makes it certain
            stop, improved, best, bad_epochs = broadcast_from_main(ctx, [stop, improved, best, bad_epochs])
            stop, improved, bad_epochs = bool(stop), bool(improved), int(bad_epochs)
            if main:
                row = {"epoch": epoch, "train_loss": train_loss, **val, "lr": opt.param_groups[0]["lr"],
                       "grad_norm": float(torch.stack(grad_norms).float().mean()),
                       "graphs_per_s": graphs * world_size / max(train_time, 1e-9), "epoch_s": time.perf_counter() - t0,
                       "best": bool(improved), "world_size": world_size,
                       "effective_batch_size": parallel["effective_batch_size"]}
                with metrics_path.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                if improved:
                    save_checkpoint(best_path, model, cfg_dict, dataset_info, parallel=parallel)
                state = {"epoch": epoch, "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                         "best_val_loss": best, "bad_epochs": bad_epochs, "stopped": stop, "parallel": parallel}
                save_checkpoint(last_path, model, cfg_dict, dataset_info, training_state=state, parallel=parallel)
            if stop:
                stopped_early = True
                break
    finally:
        if progress is not None:
            progress.stop()

    result = TrainResult(run_dir=run_dir, best_checkpoint=best_path, last_checkpoint=last_path,
                         epochs_run=len(read_metrics(metrics_path)) if main else 0, best_val_loss=float(best),
                         stopped_early=stopped_early, resumed_from_epoch=resumed_from)
    if main:
        plot_loss_curves(metrics_path, run_dir / "loss_curves.png")
        if cfg.final_eval and mixture.val_episodes() and best_path.is_file():
            from crosshand.learn.checkpoint import load_world_model
            from crosshand.learn.evaluate import evaluate_episodes, format_markdown

            eps = mixture.val_episodes()
            if cfg.eval.max_episodes:
                eps = eps[:cfg.eval.max_episodes]
            result.eval = evaluate_episodes(load_world_model(best_path, device), eps, cfg.eval.horizons, device,
                                            emd=cfg.eval.emd, contact_distance=cfg.eval.contact_distance,
                                            progress=cfg.progress)
            write_bytes_atomic(run_dir / "eval.json", json.dumps(result.eval, indent=1).encode())
            write_bytes_atomic(run_dir / "eval.md", format_markdown(result.eval, "Validation episodes").encode())
        result.summary = {"best_val_loss": result.best_val_loss, "epochs_run": result.epochs_run,
                          "stopped_early": stopped_early, "resumed_from_epoch": resumed_from,
                          "best_checkpoint": str(best_path), "sources": mixture.summary(), "stats": model.stats(),
                          "device": str(device), "parallel": parallel}
        write_bytes_atomic(run_dir / "summary.json", json.dumps(result.summary, indent=1).encode())
    return result


def _probe_unused(model: ParticleWorldModel, mixture: Mixture, device: torch.device, cfg: TrainConfig) -> list[str]:
    """Parameters that a training step on one scene leaves without gradient (decides DDP's
    find_unused_parameters; see distributed.unused_parameters)."""
    b = collate([mixture.train_sample(mixture.sampler.epoch(0)[0])]).to(device)

    def loss(m):
        with _amp_context(device, cfg.amp):
            pred = m(b)
        return scene_losses(pred, b, model.obj_disp_scale, cfg.loss.no_correspondence, cfg.loss.sinkhorn_eps)[0].mean()

    return unused_parameters(model, loss)


_VAL_METRICS = ("loss", "mse_m2", "chamfer_m")


@torch.no_grad()
def validate(model: ParticleWorldModel, mixture: Mixture, rows, device: torch.device, cfg: TrainConfig,
             batch_size: int, ctx: DistContext | None = None) -> dict:
    """One-step validation: loss (normalised), MSE [m^2] and Chamfer [m], overall and per domain.

    Each rank sums its windows' finite values and counts them per (domain, metric), one float64
    vector; the all_reduce of that vector gives every rank the means over all ranks' windows,
    the same numbers one process computes on the whole validation set. A metric with no finite
    value (MSE of measured data without correspondences) is None.
    """
    from crosshand.learn.data.mixture import DOMAINS

    model.eval()
    D, M = len(DOMAINS), len(_VAL_METRICS)
    sums = torch.zeros(D, M, dtype=torch.float64)
    counts = torch.zeros(D, M, dtype=torch.float64)
    windows = torch.zeros(D, dtype=torch.float64)
    for b in _loader(mixture.val_sample, rows, batch_size, 0):
        b = b.to(device)
        with _amp_context(device, cfg.amp):
            pred = model(b)
        loss, m = scene_losses(pred, b, model.obj_disp_scale, cfg.loss.no_correspondence, cfg.loss.sinkhorn_eps)
        vals = torch.stack([loss.detach().float(), m["mse_m2"].float(), m["chamfer_m"].float()], 1).double().cpu()  # [B, M]
        dom = torch.tensor([DOMAINS.index(x["domain"]) for x in b.meta])  # [B]
        finite = torch.isfinite(vals)
        sums.index_add_(0, dom, torch.where(finite, vals, torch.zeros_like(vals)))
        counts.index_add_(0, dom, finite.double())
        windows.index_add_(0, dom, torch.ones(len(dom), dtype=torch.float64))
    flat = torch.cat([sums.flatten(), counts.flatten(), windows])
    if ctx is not None:
        flat = all_reduce_sum(ctx, flat)
    sums, counts, windows = flat[:D * M].view(D, M), flat[D * M:2 * D * M].view(D, M), flat[2 * D * M:]

    def mean(s: torch.Tensor, c: torch.Tensor):
        return float(s / c) if float(c) > 0 else None

    tot_s, tot_c = sums.sum(0), counts.sum(0)
    out = {"val_windows": int(windows.sum()), "val_loss": mean(tot_s[0], tot_c[0]),
           "val_mse_m2": mean(tot_s[1], tot_c[1]), "val_chamfer_m": mean(tot_s[2], tot_c[2])}
    for d, name in enumerate(DOMAINS):
        if windows[d] > 0:
            out[f"val_{name}_mse_m2"] = mean(sums[d, 1], counts[d, 1])
            out[f"val_{name}_chamfer_m"] = mean(sums[d, 2], counts[d, 2])
    return out
