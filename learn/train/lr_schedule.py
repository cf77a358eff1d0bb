"""The learning-rate schedule of a run (optim.lr_schedule).

exponential (the default): lr x lr_decay^epoch, stepped once per epoch. Its decay is set for a
number of epochs: the presets' 0.98 was chosen for 100 epochs and leaves the rate at 0.92 of the
start after 5, so a short run of many steps per epoch trains at an almost constant rate.

cosine / linear: a factor of the optimiser step's place in the whole run (epochs x steps per
epoch), stepped after every optimiser step, from 1 at the first step to optim.lr_floor after the
last: the same shape whatever the epoch count. cosine: floor + (1 - floor) (1 + cos(pi p)) / 2,
linear: floor + (1 - floor) (1 - p), p = steps done / total steps.
"""
from __future__ import annotations

import math

import torch

from crosshand.core.errors import ConfigError

LR_SCHEDULES = ("exponential", "cosine", "linear")


def check_schedule(schedule: str, floor: float, lr_decay: float) -> None:
    """ConfigError for an unknown schedule, a floor outside [0, 1], or a per-epoch decay given with a
    per-step schedule (it would be ignored: say so instead)."""
    if schedule not in LR_SCHEDULES:
        raise ConfigError(f"optim.lr_schedule {schedule!r}; known: {', '.join(LR_SCHEDULES)}")
    if not 0.0 <= floor <= 1.0:
        raise ConfigError(f"optim.lr_floor is a fraction of optim.lr in [0, 1], got {floor}")
    if schedule != "exponential" and lr_decay != 1.0:
        raise ConfigError(f"optim.lr_decay={lr_decay:g} is the exponential schedule's per-epoch factor; "
                          f"optim.lr_schedule={schedule} decays over the run's steps: set optim.lr_decay=1")
    if schedule == "exponential" and floor != 0.0:
        raise ConfigError("optim.lr_floor applies to the cosine and linear schedules only")


def lr_factor(schedule: str, step: int, total_steps: int, floor: float) -> float:
    """The factor of the base rate after `step` optimiser steps of `total_steps` (per-step schedules);
    steps past the end keep the floor."""
    p = min(1.0, max(0.0, step / max(1, total_steps)))
    if schedule == "cosine":
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * p))
    if schedule == "linear":
        return floor + (1.0 - floor) * (1.0 - p)
    raise ValueError(f"{schedule!r} is not a per-step schedule")


def per_step(schedule: str) -> bool:
    """Whether the scheduler steps after every optimiser step (else once per epoch)."""
    return schedule != "exponential"


def make_scheduler(opt: torch.optim.Optimizer, schedule: str, lr_decay: float, floor: float, total_steps: int):
    """The torch scheduler of the schedule: ExponentialLR (per epoch) or a LambdaLR of lr_factor (per
    step; its step count is in its state_dict, so a resumed run continues the curve)."""
    if not per_step(schedule):
        return torch.optim.lr_scheduler.ExponentialLR(opt, gamma=lr_decay)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda k: lr_factor(schedule, k, total_steps, floor))


def factor_at(schedule: str, lr_decay: float, floor: float, epoch: int, steps_per_epoch: int, total_steps: int) -> float:
    """The schedule's factor at the start of `epoch` (a resumed run under another effective rate)."""
    if not per_step(schedule):
        return lr_decay ** epoch
    return lr_factor(schedule, epoch * steps_per_epoch, total_steps, floor)
