"""How long a run will take, said before it starts, and the device it really runs on.

The estimate times forward + backward of real training batches (the first of the run's order)
without an optimiser step, so the weights, the optimiser and the data order stay exactly as an
untimed run's: the first pass warms up (allocator, kernels), the next ones are timed. Validation
is estimated from the forward share (a third of a training step per batch, no backward).
"""
from __future__ import annotations

import sys
import time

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


def time_step(step, batch, repeats: int = 2) -> float:
    """Seconds per training step: step(batch) (forward + backward, no optimiser step) timed after a warm-up."""
    step(batch)
    if batch.obj_pos.is_cuda:
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(repeats):
        step(batch)
    if batch.obj_pos.is_cuda:
        torch.cuda.synchronize()
    return (time.perf_counter() - t0) / repeats


def format_duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def estimate_line(step_s: float, train_steps: int, val_batches: int, device: torch.device) -> tuple[str, float]:
    """(message, total seconds) of a run of train_steps steps and val_batches validation batches per epoch sum."""
    total = step_s * (train_steps + val_batches / 3.0)
    msg = (f"estimated training time {format_duration(total)} on {device} ({train_steps} steps at {step_s:.3g} s, "
           f"{val_batches} validation batches)")
    if total > HOUR_S:
        msg += ("; more than an hour: consider a GPU (device=cuda), fewer epochs (optim.epochs) or steps "
                "(optim.steps_per_epoch), or fewer particles")
    return msg, total
