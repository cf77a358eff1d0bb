"""How long a run will take, said before it starts, and the device it really runs on.

A run is four kinds of work, each measured on the run's own data before the first epoch and
multiplied by how often the run does it:

    total = (step + load) x unrolled steps + (one-step step + load) x one-step steps
            + validation batch x validation batches + epoch x epochs + final evaluation

* step: forward + backward of a real training batch (the first of the run's order) without an
  optimiser step, so the weights, the optimiser and the data order stay exactly as an untimed
  run's; the first pass warms up (allocator, kernels), the next ones are timed. A curriculum run
  (loss.unroll_after) trains its first part on the one-step loss alone: one forward + backward
  instead of K, timed the same way on the same batch and counted for exactly the steps the loop
  runs one-step (objective.one_step_phase_steps), the unrolled step for the others;
* load: building that batch from its windows (sampling, augmentation, noise, collation), which
  the training loop does for every step;
* validation batch: one batch of the validation pass as `validate` runs it (forward, the losses of
  the model and of the "nothing moves" reference), once per epoch over all validation windows;
* epoch: the checkpoints written after every epoch (last.pt, and best.pt when it improved:
  counted every epoch, an upper bound), and with a rollout select_on the rollout validation
  (rollout_selection.py: one episode timed, times the validation episodes, an upper bound);
* final evaluation: the evaluation of the best checkpoint on the validation episodes (one-step
  windows, rollouts and exact EMD of the model and the three baselines), timed on the first
  episode and scaled by the frames of all of them; and the loss plot.

What the end of a run imports (matplotlib for the plot, scipy for the intervals) is imported
before the timing, so that one-time cost is paid before the estimate rather than left out of it.
Counting steps alone undercounted small runs 3-7x (where a step is cheap, the validation windows,
the evaluation's Hungarian EMD of every window and those imports dominate).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import torch

HOUR_S = 3600.0


def say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def device_note(requested: str, device: torch.device) -> str | None:
    """A line when `device: auto` falls back to the CPU (a run that silently takes 40x longer)."""
    if requested == "auto" and device.type == "cpu":
        return ("device: auto found no CUDA GPU, training on the CPU "
                f"({torch.get_num_threads()} threads); set device=cuda on a GPU machine")
    return None


def _sync(device: torch.device | None) -> None:
    if device is not None and device.type == "cuda":
        torch.cuda.synchronize(device)


def time_call(fn, repeats: int = 2, warmup: bool = True, device: torch.device | None = None) -> float:
    """Seconds per call of fn(): after one untimed warm-up call (unless warmup=False), the mean of
    `repeats` calls, with the CUDA queue drained around them."""
    if warmup:
        fn()
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    _sync(device)
    return (time.perf_counter() - t0) / repeats


def time_step(step, batch, repeats: int = 2) -> float:
    """Seconds per training step: step(batch) (forward + backward, no optimiser step) timed after a warm-up."""
    return time_call(lambda: step(batch), repeats, device=batch.obj_pos.device)


@dataclass(frozen=True)
class PassTimes:
    """Measured seconds of each kind of work (module docstring)."""

    step_s: float           # forward + backward of one training batch
    load_s: float           # building one training batch from its windows
    val_batch_s: float      # one validation batch
    eval_s: float = 0.0     # the whole final evaluation and the loss plot (0: none)
    epoch_s: float = 0.0    # the work after each epoch: checkpoint writes (and a rollout selection's rollouts)
    one_step_s: float | None = None  # forward + backward of the one-step loss alone (the curriculum's first
                                     # part); None: the run has no such steps


def estimate_seconds(t: PassTimes, train_steps: int, val_batches: int, epochs: int = 0,
                     one_step_steps: int = 0) -> float:
    """Total seconds of train_steps optimiser steps (one_step_steps of them on the one-step loss alone,
    at t.one_step_s), val_batches validation batches (both summed over the epochs), the writes after
    each of `epochs` epochs and the final evaluation."""
    if one_step_steps and t.one_step_s is None:
        raise ValueError("one_step_steps > 0 needs PassTimes.one_step_s (the one-step step was not timed)")
    if not 0 <= one_step_steps <= train_steps:
        raise ValueError(f"one_step_steps must be in [0, train_steps={train_steps}], got {one_step_steps}")
    steps_s = (t.step_s + t.load_s) * (train_steps - one_step_steps)
    if one_step_steps:
        steps_s += (t.one_step_s + t.load_s) * one_step_steps
    return steps_s + t.val_batch_s * val_batches + t.epoch_s * epochs + t.eval_s


def scale_by_frames(measured_s: float, measured_frames: int, all_frames: int) -> float:
    """The evaluation time of episodes with all_frames frames in all, from one of measured_frames
    frames that took measured_s (the evaluation's work is per window and per rollout start)."""
    return measured_s * all_frames / max(1, measured_frames)


def format_duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def estimate_line(t: PassTimes, train_steps: int, val_batches: int, device: torch.device,
                  epochs: int = 0, one_step_steps: int = 0) -> tuple[str, float]:
    """(message, total seconds) of a run (estimate_seconds), with the share of each kind of work."""
    total = estimate_seconds(t, train_steps, val_batches, epochs, one_step_steps)
    steps = (f"{train_steps} steps at {t.step_s + t.load_s:.3g} s ({t.load_s:.2g} s of it loading)"
             if not one_step_steps else
             f"{train_steps - one_step_steps} unrolled steps at {t.step_s + t.load_s:.3g} s and {one_step_steps} "
             f"one-step steps (curriculum) at {t.one_step_s + t.load_s:.3g} s ({t.load_s:.2g} s of each loading)")
    msg = (f"estimated training time {format_duration(total)} on {device}: {steps}, {val_batches} validation "
           f"batches at "
           f"{t.val_batch_s:.3g} s, checkpoints (and rollout selection) {t.epoch_s:.2g} s per epoch"
           + (f", final evaluation {format_duration(t.eval_s)}" if t.eval_s else ""))
    if total > HOUR_S:
        msg += ("; more than an hour: consider a GPU (device=cuda), fewer epochs (optim.epochs) or steps "
                "(optim.steps_per_epoch), or fewer particles")
    return msg, total
