"""The training loop of the world model: mixture batches, AMP, validation, early stopping, resume.

    train(cfg)                                   one process
    train(cfg, ctx=init_from_env(cfg.device))    one of N data-parallel processes under torchrun
    train(cfg, episodes_by_source=[[...], ...])  episodes in memory instead of cfg.data's paths

`train` reads as the loop it is; what happens around it lives beside it: the run folder and the
rule that a re-run is a resume only of the same run (run_dir.py), restoring a resumed run
(`_restore`), validation and the checkpoint-selection metric (validation.py; a rollout error:
rollout_selection.py), the time estimate
(estimate.py), starting a new run from a checkpoint's weights (warm_start.py, `init_from`), and
the final plot / evaluation / summary (finish.py).

Resume: with resume=True and checkpoints/last.pt present, the model, optimiser, scheduler, epoch
counter and early-stopping state are restored and training continues with the next epoch; metrics
lines of epochs after the checkpoint are dropped (written before a kill cut the epoch's checkpoint
short). The epoch order is a pure function of (seed, epoch), so a resumed run sees the same batches
as an uninterrupted one.

Data-parallel (learn/train/distributed.py): every epoch's order is sharded across ranks, the model
wrapped in DDP (find_unused_parameters only when a probe step leaves parameters without
gradients), validation sums and counts all-reduced, rank 0's early-stopping decision broadcast,
and only rank 0 writes files. The effective batch and learning rate are in every metrics line,
summary.json, the checkpoints ("parallel") and a comment at the end of config.yaml. A run may
resume under a different number of processes (the epoch order does not depend on it).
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

from crosshand.core.atomic import is_stale_temp
from crosshand.core.config import config_to_dict, save_config
from crosshand.core.errors import ConfigError, CrosshandError
from crosshand.learn.checkpoint import load_weights, read_checkpoint, resolve_device, save_checkpoint
from crosshand.learn.data.mixture import Mixture, noise_scale
from crosshand.learn.data.stats import compute_stats
from crosshand.learn.data.windows import collate
from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.distributed import (DistContext, all_reduce_sum, broadcast_from_main, ddp_wrapper,
                                               effective_hyperparameters, min_max, unused_parameters)
from crosshand.learn.train.estimate import (PassTimes, device_note, estimate_line, say, scale_by_frames,
                                            time_call, time_step)
from crosshand.learn.train.lr_schedule import factor_at, make_scheduler, per_step
from crosshand.learn.train.objective import in_one_step_phase, one_step_phase_steps, unrolled_loss
from crosshand.learn.train.plots import plot_loss_curves, read_metrics
from crosshand.learn.train.rollout_selection import (RolloutSelection, check_rollout_selection,
                                                     parse_rollout_selection, rollout_validation)
from crosshand.learn.train.run_dir import RunPaths, check_same_run
from crosshand.learn.train.validation import selection_key, validate
from crosshand.learn.train.warm_start import describe as describe_warm_start
from crosshand.learn.train.warm_start import read_initial_weights


class TrainingDiverged(CrosshandError, FloatingPointError):
    """The training loss became NaN or inf on finite, in-range data: the optimisation diverged."""


class TrainingInterrupted(CrosshandError, KeyboardInterrupt):
    """Ctrl-C: the run stops; re-running the same command resumes from the last checkpoint."""


@dataclass
class TrainResult:
    run_dir: Path
    best_checkpoint: Path
    last_checkpoint: Path
    epochs_run: int
    best_val_loss: float          # the best value of the selection metric (`selection`)
    stopped_early: bool
    resumed_from_epoch: int | None
    selection: str = "val_loss"
    eval: dict | None = None
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Run:
    """Everything the loop needs, built by `_setup` before anything is written."""

    cfg: TrainConfig
    ctx: DistContext
    paths: RunPaths
    mixture: Mixture
    model: ParticleWorldModel
    net: torch.nn.Module
    opt: torch.optim.Optimizer
    sched: Any
    parallel: dict
    dataset_info: dict
    selection: str
    steps: int
    val_rows: list
    start_epoch: int = 0
    best: float = math.inf
    bad_epochs: int = 0
    resumed_from: int | None = None
    warm_start: dict | None = None   # the checkpoint a new run started from (warm_start.py)
    rollout_selection: RolloutSelection | None = None  # select_on a rollout error (rollout_selection.py)


def train(cfg: TrainConfig, episodes_by_source: Sequence[Sequence] | None = None,
          ctx: DistContext | None = None, hand_points: int = 0) -> TrainResult:
    """Train (or resume) the run in cfg.run_dir; returns where its checkpoints are and how it went.
    hand_points: how many hand particles per episode the caller kept in episodes_by_source
    (learn/sweep/reduce.keep_hand_points; 0: all), recorded in every checkpoint's dataset so a planner
    feeds the model the same count (plan/dynamics.checkpoint_hand_points)."""
    from crosshand.learn.train.finish import finish

    cfg.validate()
    ctx = ctx or DistContext(device=resolve_device(cfg.device))
    run = _setup(cfg, ctx, episodes_by_source, hand_points)
    stopped_early, epoch = False, run.start_epoch - 1
    with _progress(run) as bar:
        try:
            for epoch in range(run.start_epoch, cfg.optim.epochs):
                t0 = time.perf_counter()
                train_loss, grad_norm, graphs = _train_epoch(run, epoch, bar)
                train_s = time.perf_counter() - t0
                if not per_step(cfg.optim.lr_schedule):
                    run.sched.step()
                val = validate(run.model, run.mixture, run.val_rows, ctx.device, cfg.loss, cfg.optim.batch_size,
                               _amp_context(ctx.device, cfg.amp), _loader, ctx)
                val.update(_rollout_validation(run))
                improved, stop = _early_stopping(run, val, train_loss)
                if ctx.is_main:
                    _record(run, epoch, {"train_loss": train_loss, **val, "grad_norm": grad_norm,
                                         "graphs_per_s": graphs * ctx.world_size / max(train_s, 1e-9),
                                         "epoch_s": time.perf_counter() - t0}, improved, stop)
                if stop:
                    stopped_early = True
                    break
        except KeyboardInterrupt:
            raise TrainingInterrupted(f"interrupted in epoch {epoch}: {run.paths.last} holds epoch {epoch - 1}; "
                                      f"run the same command again to resume") from None
    return finish(run, stopped_early)


def _train_epoch(run: _Run, epoch: int, bar) -> tuple[float, float, int]:
    """One epoch of optimiser steps; (mean loss over all ranks' scenes, mean gradient norm, scenes)."""
    cfg, ctx, model = run.cfg, run.ctx, run.model
    bs = cfg.optim.batch_size
    run.net.train()
    rows = run.mixture.sampler.epoch(epoch, ctx.rank, ctx.world_size)
    need = run.steps * bs
    if len(rows) < need:  # a fixed step count: cycle the epoch order
        rows = np.concatenate([rows] * (-(-need // max(1, len(rows)))))
    losses, norms, graphs = [], [], 0
    first_step, total_steps = epoch * run.steps, cfg.optim.epochs * run.steps
    samples = _ScheduledSamples(run, rows[:need], first_step, total_steps, bs)
    for k, b in enumerate(_loader(samples, range(need), bs, cfg.data.num_workers)):
        b = b.to(ctx.device, non_blocking=True)
        # the curriculum's first part trains the one-step loss alone
        one_step_only = in_one_step_phase(first_step + k, total_steps, cfg.loss.unroll_after)
        loss = _loss(run.net, model, b, cfg, ctx.device, one_step_only)
        if not torch.isfinite(loss):
            raise TrainingDiverged(f"epoch {epoch} step {k}: the training loss is {loss.item()} on finite data: "
                                   f"the optimisation diverged; lower optim.lr (now {cfg.optim.lr:g}) or "
                                   f"optim.grad_clip (now {cfg.optim.grad_clip:g})")
        run.opt.zero_grad(set_to_none=True)
        loss.backward()  # under DDP: the gradients are now averaged over the ranks
        # the norm of the (all-reduced) gradient before clipping: N processes with batch b show the
        # same norms as one process with batch N x b
        clip = cfg.optim.grad_clip if cfg.optim.grad_clip > 0 else math.inf
        norms.append(torch.nn.utils.clip_grad_norm_(model.parameters(), clip).detach())
        run.opt.step()
        if per_step(cfg.optim.lr_schedule):  # cosine / linear: the rate follows the step's place in the run
            run.sched.step()
        losses.append(loss.item())
        graphs += b.num_graphs
        if bar is not None:
            bar.update(bar.task_ids[0], advance=1, description=f"epoch {epoch} loss {losses[-1]:.3g}")
    # every rank's batches have bs scenes: the mean of the rank means is the mean over all scenes
    mean = all_reduce_sum(ctx, torch.tensor([float(np.mean(losses))], dtype=torch.float64))[0]
    return float(mean) / ctx.world_size, float(torch.stack(norms).float().mean()), graphs


def _loss(net, model: ParticleWorldModel, b, cfg: TrainConfig, device: torch.device,
          one_step_only: bool = False) -> torch.Tensor:
    with _amp_context(device, cfg.amp):
        return unrolled_loss(net, b, model.obj_disp_scale, cfg.loss.no_correspondence, cfg.loss.sinkhorn_eps,
                             cfg.loss.first_step_weight, one_step_only, cfg.loss.clean_one_step_weight)


class _ScheduledSamples:
    """Sample j of an epoch's rows belongs to optimiser step first_step + j // batch_size: its
    noise follows that step's place in the run. Holds the mixture and the schedule only (not the
    model or optimiser), so DataLoader workers get nothing else."""

    def __init__(self, run: _Run, rows, first_step: int, total_steps: int, batch_size: int):
        self.mixture, self.rows, self.first, self.total, self.bs = run.mixture, rows, first_step, total_steps, batch_size
        self.anneal_end = run.cfg.data.noise_anneal_end
        self.keep_clean = run.cfg.loss.clean_one_step_weight > 0

    def __call__(self, j: int):
        """Window j at its step's progress (optimiser steps done / steps of the run): the input noise
        scaled by the annealing schedule (mixture.noise_scale), the clean state kept when the loss
        has a clean one-step term."""
        progress = (self.first + j // self.bs) / self.total
        return self.mixture.train_sample(self.rows[j], noise_scale(progress, self.anneal_end), keep_clean=self.keep_clean)


def _rollout_validation(run: _Run) -> dict:
    """The validation episodes' rollout error that select_on names ({} when it names another metric)."""
    sel, cfg = run.rollout_selection, run.cfg
    if sel is None:
        return {}
    # float32 as the evaluation runs it (no autocast): the value is the one the evaluation would report
    return rollout_validation(run.model, run.mixture.val_episodes(), sel, run.ctx.device, cfg.eval.contact_distance,
                              max(cfg.eval.horizons), ctx=run.ctx)


def _early_stopping(run: _Run, val: dict, train_loss: float) -> tuple[bool, bool]:
    """(improved, stop) on the selection metric; rank 0's word is final (the ranks agree already)."""
    cfg = run.cfg
    value = val.get(run.selection)
    value = train_loss if value is None else value
    improved = value < run.best * (1.0 - cfg.min_delta)
    if improved:
        run.best, run.bad_epochs = value, 0
    else:
        run.bad_epochs += 1
    stop = cfg.early_stopping_patience > 0 and run.bad_epochs >= cfg.early_stopping_patience
    stop, improved, run.best, bad = broadcast_from_main(run.ctx, [stop, improved, run.best, run.bad_epochs])
    run.bad_epochs = int(bad)
    return bool(improved), bool(stop)


def _record(run: _Run, epoch: int, metrics: dict, improved: bool, stop: bool) -> None:
    """The epoch's metrics line, best.pt when it improved, last.pt always (rank 0)."""
    cfg_dict = config_to_dict(run.cfg)
    row = {"epoch": epoch, **metrics, "selection": run.selection, "lr": run.opt.param_groups[0]["lr"],
           "best": improved, "world_size": run.ctx.world_size,
           "effective_batch_size": run.parallel["effective_batch_size"]}
    with run.paths.metrics.open("a") as f:
        f.write(json.dumps(row) + "\n")
    if improved:
        save_checkpoint(run.paths.best, run.model, cfg_dict, run.dataset_info, parallel=run.parallel)
    if run.cfg.keep_epoch_checkpoints:
        save_checkpoint(run.paths.epoch(epoch), run.model, cfg_dict, run.dataset_info, parallel=run.parallel)
    state = {"epoch": epoch, "optimizer": run.opt.state_dict(), "scheduler": run.sched.state_dict(),
             "best_val_loss": run.best, "bad_epochs": run.bad_epochs, "stopped": stop, "parallel": run.parallel,
             "selection": run.selection, "warm_start": run.warm_start}
    save_checkpoint(run.paths.last, run.model, cfg_dict, run.dataset_info, training_state=state, parallel=run.parallel)


# ---- before the loop ---------------------------------------------------------------------------

def _setup(cfg: TrainConfig, ctx: DistContext, episodes_by_source, hand_points: int = 0) -> _Run:
    """Data, model, optimiser and resume state; refuses a foreign run folder before touching it."""
    main = ctx.is_main
    paths = RunPaths(Path(cfg.run_dir))
    if cfg.cpu_threads > 0:
        torch.set_num_threads(cfg.cpu_threads)
    torch.manual_seed(cfg.seed + ctx.rank)
    if main and (note := device_note(cfg.device, ctx.device)):
        say(note)
    if ctx.distributed and cfg.loss.unroll > 1:
        raise ConfigError("loss.unroll > 1 runs on one process only (data-parallel training of the unrolled "
                          "loss is not built): set loss.unroll=1 or train without torchrun")
    mixture = Mixture(cfg.data, n_clusters=cfg.model.n_clusters if cfg.model.hierarchical else 0, seed=cfg.seed,
                      episodes_by_source=episodes_by_source, unroll=cfg.loss.unroll, reference=cfg.loss.sampling_debias)
    dataset_info = {"schema_versions": sorted({e.schema_version for e in mixture.train_episodes()}),
                    "sources": mixture.summary(), "cotrain_ratio": cfg.data.cotrain_ratio,
                    "epoch_size": mixture.epoch_size, "fingerprint": mixture.fingerprint(),
                    "train_episode_names": [e.name for e in mixture.train_episodes()],
                    "val_episode_names": [e.name for e in mixture.val_episodes()],
                    "hand_points": int(hand_points)}
    payload = read_checkpoint(paths.last) if (cfg.resume and paths.last.is_file()) else None
    if cfg.resume:
        check_same_run(paths, config_to_dict(cfg), dataset_info["fingerprint"], payload,
                       cfg.optim.batch_size * ctx.world_size)
    if payload is not None and WorldModelConfig(**payload["model_config"]) != cfg.model:
        raise ConfigError(f"{paths.last}: the run to resume has a different model config; use a new run_dir "
                          f"or resume=false")
    # a warm start applies to a new run only: a resumed one has its own weights in last.pt
    init = read_initial_weights(cfg.init_from, cfg.model) if (payload is None and cfg.init_from) else None

    model = ParticleWorldModel(cfg.model)
    start = payload if payload is not None else init
    model.set_stats(start["stats"] if start is not None else compute_stats(mixture, cfg.data.stats_windows))
    if start is not None:
        load_weights(model, start["state_dict"], str(paths.last) if payload is not None else cfg.init_from)
    model.to(ctx.device)
    parallel = effective_hyperparameters(cfg.optim.batch_size, cfg.optim.lr, ctx.world_size, cfg.optim.scale_lr)
    parallel["backend"] = ctx.backend or "none"
    net: torch.nn.Module = model
    if ctx.distributed:
        unused = _probe_unused(model, mixture, ctx.device, cfg)
        parallel["find_unused_parameters"] = bool(all_reduce_sum(ctx, torch.tensor([float(len(unused))]))[0] > 0)
        net = ddp_wrapper(ctx, parallel["find_unused_parameters"])(model)
    opt = torch.optim.AdamW(model.parameters(), lr=parallel["effective_lr"], weight_decay=cfg.optim.weight_decay)
    steps = cfg.optim.steps_per_epoch or max(1, -(-mixture.epoch_size // (cfg.optim.batch_size * ctx.world_size)))
    sched = make_scheduler(opt, cfg.optim.lr_schedule, cfg.optim.lr_decay, cfg.optim.lr_floor, cfg.optim.epochs * steps)
    run = _Run(cfg=cfg, ctx=ctx, paths=paths, mixture=mixture, model=model, net=net, opt=opt, sched=sched,
               parallel=parallel, dataset_info=dataset_info, selection=selection_key(cfg.select_on, mixture),
               steps=steps, val_rows=mixture.val_rows()[ctx.rank::ctx.world_size])
    run.rollout_selection = parse_rollout_selection(cfg.select_on)
    if run.rollout_selection is not None:
        check_rollout_selection(run.rollout_selection, mixture.val_episodes(), cfg.model.history,
                                max(cfg.eval.horizons))
    if payload is not None:
        _restore(run, payload)
    if init is not None:
        run.warm_start = describe_warm_start(cfg.init_from, init)
    lo, hi = min_max(ctx, float(run.start_epoch))
    if lo != hi:
        raise RuntimeError(f"ranks disagree on the epoch to resume from ({lo:g} .. {hi:g}): was {paths.last} "
                           f"rewritten while the processes started?")
    if main:
        _announce(run)
        _prepare_folder(run, resumed=payload is not None)
    return run


def _restore(run: _Run, payload: dict) -> None:
    """Optimiser, scheduler, epoch and early-stopping state of a resumed run."""
    cfg, ts = run.cfg, payload["training_state"]
    run.opt.load_state_dict(ts["optimizer"])
    run.sched.load_state_dict(ts["scheduler"])
    run.start_epoch, run.best, run.bad_epochs = ts["epoch"] + 1, ts["best_val_loss"], ts["bad_epochs"]
    run.resumed_from = ts["epoch"]
    run.warm_start = ts.get("warm_start")
    before = ts.get("parallel", {})
    lr = run.parallel["effective_lr"]
    if per_step(cfg.optim.lr_schedule):
        # the curve of this config's run length (optim.epochs may have grown since the checkpoint): the
        # step count is restored, the rate the optimiser state carries would be the old curve's
        for g, base in zip(run.opt.param_groups, run.sched.base_lrs):
            g["lr"] = base * factor_at(cfg.optim.lr_schedule, cfg.optim.lr_decay, cfg.optim.lr_floor,
                                       run.start_epoch, run.steps, cfg.optim.epochs * run.steps)
    if before.get("effective_lr", lr) != lr:
        # resumed with another world size under scale_lr: the decayed schedule of the new effective lr
        for g in run.opt.param_groups:
            g["lr"] = lr * factor_at(cfg.optim.lr_schedule, cfg.optim.lr_decay, cfg.optim.lr_floor, run.start_epoch,
                                     run.steps, cfg.optim.epochs * run.steps)
        run.sched.base_lrs = [lr] * len(run.opt.param_groups)
    if before.get("world_size", run.ctx.world_size) != run.ctx.world_size:
        run.parallel["resumed_from_world_size"] = before["world_size"]
    if ts.get("stopped", False):
        run.start_epoch = cfg.optim.epochs  # finished (early stop) before the kill: nothing left to do


def _announce(run: _Run) -> None:
    """The time estimate (and a warning past an hour) before the first epoch: every kind of work the
    run will do, measured on its own data (estimate.py)."""
    cfg = run.cfg
    epochs_left = max(0, cfg.optim.epochs - run.start_epoch)
    if not epochs_left or not cfg.progress:
        return
    dev = run.ctx.device
    rows = run.mixture.sampler.epoch(run.start_epoch, run.ctx.rank, run.ctx.world_size)[:cfg.optim.batch_size]

    first = _ScheduledSamples(run, rows, 0, 1, len(rows))  # one batch at the run's first step (progress 0)

    def load():
        return collate([first(j) for j in range(len(rows))]).to(dev)

    b = load()

    def step(batch, one_step_only=False):  # the unwrapped model: a DDP backward on rank 0 alone would wait
        run.model.train()
        _loss(run.model, run.model, batch, cfg, dev, one_step_only).backward()
        run.opt.zero_grad(set_to_none=True)  # timed only: the weights and optimiser state are untouched

    _import_what_the_end_needs(cfg)
    step_s = time_step(step, b)
    # the curriculum's one-step part (loss.unroll_after) runs one forward + backward instead of K:
    # its steps are timed and counted apart, or a curriculum run is estimated as if unrolled throughout
    total_steps = cfg.optim.epochs * run.steps
    one_steps = one_step_phase_steps(run.start_epoch * run.steps, total_steps, cfg.loss.unroll_after)
    one_step_s = time_step(lambda batch: step(batch, True), b) if one_steps and cfg.loss.unroll > 1 else None
    load_s = time_call(load, warmup=False, device=dev)
    val_rows = run.val_rows
    val_batch_s = 0.0
    if val_rows:
        val_batch_s = time_call(lambda: validate(run.model, run.mixture, val_rows[:cfg.optim.batch_size], dev, cfg.loss,
                                                 cfg.optim.batch_size, _amp_context(dev, cfg.amp), _loader),
                                repeats=1, warmup=False, device=dev)
    times = PassTimes(step_s=step_s, load_s=load_s, val_batch_s=val_batch_s, eval_s=_final_eval_seconds(run),
                      epoch_s=_checkpoint_seconds(run) + _rollout_selection_seconds(run), one_step_s=one_step_s)
    val_batches = -(-len(val_rows) // cfg.optim.batch_size)
    msg, _ = estimate_line(times, epochs_left * run.steps, epochs_left * val_batches, dev, epochs_left,
                           one_step_steps=one_steps if one_step_s is not None else 0)
    say(msg)


def _import_what_the_end_needs(cfg: TrainConfig) -> None:
    """matplotlib (the loss plot) and scipy (the evaluation's intervals and exact EMD) are imported
    at the end of a run, seconds of one-time work on a small run: imported now, before the
    estimate's timing (which would otherwise scale the import by the number of episodes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401

    if cfg.final_eval:
        from crosshand.core.stats import t_half_width
        from crosshand.learn.losses import emd_exact

        t_half_width([0.0, 1.0])
        emd_exact(np.zeros((2, 3)), np.ones((2, 3)))


def _rollout_selection_seconds(run: _Run) -> float:
    """The per-epoch rollout validation of a rollout select_on: timed on the first validation
    episode (initial weights; the work does not depend on them) times the episodes of this rank: an
    upper bound, since the run rolls several episodes out in one batch."""
    sel, eps = run.rollout_selection, run.mixture.val_episodes()
    if sel is None or not eps:
        return 0.0
    dev = run.ctx.device
    s = time_call(lambda: rollout_validation(run.model, eps[:1], sel, dev, run.cfg.eval.contact_distance,
                                             max(run.cfg.eval.horizons)), repeats=1, warmup=False, device=dev)
    return s * -(-len(eps) // run.ctx.world_size)


def _checkpoint_seconds(run: _Run) -> float:
    """The writes after each epoch: last.pt with the optimiser state, best.pt and, with
    keep_epoch_checkpoints, the epoch's own checkpoint (timed into a temporary folder)."""
    import tempfile

    cfg_dict = config_to_dict(run.cfg)
    with tempfile.TemporaryDirectory() as tmp:
        def write():
            save_checkpoint(Path(tmp) / "last.pt", run.model, cfg_dict, run.dataset_info,
                            training_state={"optimizer": run.opt.state_dict()}, parallel=run.parallel)
            save_checkpoint(Path(tmp) / "best.pt", run.model, cfg_dict, run.dataset_info, parallel=run.parallel)
            if run.cfg.keep_epoch_checkpoints:
                save_checkpoint(Path(tmp) / "epoch.pt", run.model, cfg_dict, run.dataset_info, parallel=run.parallel)

        return time_call(write, repeats=1, warmup=False)


def _final_eval_seconds(run: _Run) -> float:
    """The final evaluation's time: the first evaluated episode timed with the initial weights (the
    work does not depend on them while the predictions stay finite), scaled by the frames of all
    of them; 0 when the run has none."""
    cfg = run.cfg
    eps = run.mixture.val_episodes() if (cfg.final_eval and run.ctx.is_main) else []
    eps = eps[:cfg.eval.max_episodes] if cfg.eval.max_episodes else eps
    if not eps:
        return 0.0
    from crosshand.learn.evaluate.episode import episode_errors

    run.model.eval()
    s = time_call(lambda: episode_errors(run.model, eps[0], cfg.eval.horizons, run.ctx.device, cfg.eval.emd,
                                         cfg.eval.contact_distance), repeats=1, warmup=False, device=run.ctx.device)
    return scale_by_frames(s, eps[0].num_frames, sum(e.num_frames for e in eps)) + _plot_seconds(run)


def _plot_seconds(run: _Run) -> float:
    """The loss plot of the run's end, drawn from two made-up epochs into a temporary folder."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        rows = [{"epoch": e, "train_loss": 1.0, "val_loss": 1.0, "ref_loss": 2.0, "val_sim_mse_m2": 1e-6,
                 "ref_sim_mse_m2": 2e-6} for e in range(2)]
        (Path(tmp) / "m.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        return time_call(lambda: plot_loss_curves(Path(tmp) / "m.jsonl", Path(tmp) / "p.png"), repeats=1,
                         warmup=False)


def _prepare_folder(run: _Run, resumed: bool) -> None:
    """The first writes of a run that is sure to start: stale temp files, old outputs, config.yaml."""
    paths, cfg, parallel = run.paths, run.cfg, run.parallel
    paths.root.mkdir(parents=True, exist_ok=True)
    for d in (paths.root, paths.checkpoints):
        for tmp in d.glob(".*.tmp") if d.is_dir() else ():
            if is_stale_temp(tmp):  # left by a writer that was killed mid-write
                tmp.unlink(missing_ok=True)
    if resumed:  # drop metrics of epochs the checkpoint does not contain
        kept = [r for r in read_metrics(paths.metrics) if r.get("epoch", -1) < run.start_epoch]
        paths.metrics.write_text("".join(json.dumps(r) + "\n" for r in kept))
    else:
        paths.clear()
    save_config(cfg, paths.config)
    with paths.config.open("a") as f:  # comments: the file still loads as a TrainConfig
        f.write(f"# this run: {run.ctx.world_size} process(es), backend {parallel['backend']}; effective batch "
                f"{parallel['effective_batch_size']} ({cfg.optim.batch_size} per process x {run.ctx.world_size}); "
                f"effective lr {parallel['effective_lr']:g} (linear scaling {'on' if cfg.optim.scale_lr else 'off'})\n")


class _progress:
    """A rich progress bar over the run's remaining steps on rank 0 (None elsewhere or when off)."""

    def __init__(self, run: _Run):
        self.run, self.bar = run, None

    def __enter__(self):
        run = self.run
        if run.ctx.is_main and run.cfg.progress and run.start_epoch < run.cfg.optim.epochs:
            from crosshand.core.progress import progress_bar

            self.bar = progress_bar()
            self.bar.start()
            self.bar.add_task("train", total=(run.cfg.optim.epochs - run.start_epoch) * run.steps)
        return self.bar

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False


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


def _amp_context(device: torch.device, enabled: bool):
    if device.type == "cuda" and enabled:
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return torch.autocast("cpu", enabled=False)


def _probe_unused(model: ParticleWorldModel, mixture: Mixture, device: torch.device, cfg: TrainConfig) -> list[str]:
    """Parameters that a training step on one scene leaves without gradient (decides DDP's
    find_unused_parameters; see distributed.unused_parameters)."""
    b = collate([mixture.train_sample(mixture.sampler.epoch(0)[0], keep_clean=cfg.loss.clean_one_step_weight > 0)]).to(device)
    return unused_parameters(model, lambda m: _loss(m, model, b, cfg, device))
