"""Checkpoint selection on the validation episodes' open-loop rollout error: what the evaluation reports.

The one-step validation loss (validation.py) can pick checkpoints whose rollouts are worse: on push
it picked the first of five epochs while the held-out 10-step errors were lowest later
(docs/results.md, sixth round). `select_on: [<domain>_]rollout<H>_<mse|chamfer>` instead rolls the
model out H steps after every epoch, open loop under the recorded hand displacements, from the
start frames the evaluation uses (learn/evaluate/episode.py `start_frames`: the first window, the
contact onset and the middle of the episode, placed for the longest of eval.horizons) on the
validation episodes (optionally of one domain), and scores the frame H steps after each start:

    per episode   the mean over its start frames (none where the episode is too short for H steps)
    the metric    the mean over the episodes that have a value

which is the number `evaluate_episodes` reports as rollout<H>_<metric> for the model on those
episodes (tests/learn/test_learn_rollout_selection.py checks that they agree). A rollout that turns
NaN or inf on any episode makes the epoch's value inf: a checkpoint that diverges somewhere is never
the best, where dropping the episode would reward it.

Episodes are rolled out `batch_episodes` at a time, all their start frames as one batch of scenes
(one network call per step for all of them). Under DDP each rank takes every world_size-th episode
and the sums are all-reduced, so every rank gets the same value.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.evaluate.episode import set_errors, start_frames

_PATTERN = re.compile(r"^(?:(?P<domain>sim|real)_)?rollout(?P<horizon>[1-9][0-9]*)_(?P<metric>mse|chamfer)$")


@dataclass(frozen=True)
class RolloutSelection:
    """A rollout selection metric parsed from select_on (module docstring)."""

    name: str              # the select_on value, e.g. "rollout10_mse", "sim_rollout10_chamfer"
    horizon: int           # H: the frame scored is H steps after each start
    metric: str            # mse | chamfer
    domain: str | None     # only this domain's validation episodes; None: all of them

    @property
    def key(self) -> str:
        """The metrics-line key of its value."""
        return f"val_{self.name}"


def parse_rollout_selection(select_on: str) -> RolloutSelection | None:
    """The rollout metric named by select_on, or None when select_on names another kind."""
    m = _PATTERN.match(select_on)
    if m is None:
        return None
    return RolloutSelection(select_on, int(m["horizon"]), m["metric"], m["domain"])


def _scored(sel: RolloutSelection, episodes: Sequence[Episode]) -> list[Episode]:
    """The episodes the metric is computed on (its domain; MSE needs correspondences)."""
    eps = [e for e in episodes if sel.domain is None or e.domain == sel.domain]
    return [e for e in eps if e.has_correspondence] if sel.metric == "mse" else eps


def check_rollout_selection(sel: RolloutSelection, episodes: Sequence[Episode], first_frame: int,
                            longest: int) -> None:
    """ConfigError when no validation episode can give the metric a value (the selection would
    silently fall back to the training loss)."""
    eps = _scored(sel, episodes)
    if not eps:
        what = f"{sel.domain} " if sel.domain else ""
        need = " with correspondences (simulated)" if sel.metric == "mse" else ""
        raise ConfigError(f"select_on {sel.name!r}: no {what}validation episodes{need}; use a chamfer metric, "
                          f"another domain, or data.val_fraction > 0")
    if not any(_fits(e, first_frame, sel.horizon) for e in eps):
        raise ConfigError(f"select_on {sel.name!r}: no validation episode is long enough for a {sel.horizon}-step "
                          f"rollout from frame {first_frame} (the longest has {max(e.num_frames for e in eps)} frames)")


def _fits(ep: Episode, first: int, horizon: int) -> bool:
    """Whether the evaluation scores `horizon` on `ep`: it does where the latest start frame has that
    many frames after it, and the start frames (placed for the longest horizon, clamped to fit where
    the episode allows) all lie at or before frame T-1-horizon exactly when T-1-first >= horizon."""
    return ep.num_frames - 1 - first >= horizon


@torch.no_grad()
def rollout_validation(model, episodes: Sequence[Episode], sel: RolloutSelection, device: torch.device,
                       contact_distance: float, longest: int, batch_episodes: int = 8, ctx=None) -> dict:
    """{sel.key: the metric (module docstring), inf if any rollout turned non-finite, None without any
    value}. `longest`: the longest evaluation horizon (it places the start frames)."""
    from crosshand.learn.train.distributed import all_reduce_sum

    model.eval()
    first = model.cfg.history
    longest = max(longest, sel.horizon)
    opts = SampleOptions(history=model.cfg.history, n_clusters=model.cfg.n_clusters if model.cfg.hierarchical else 0)
    eps = _scored(sel, episodes)
    if ctx is not None:
        eps = eps[ctx.rank::ctx.world_size]
    total, count, bad = 0.0, 0, 0
    for k in range(0, len(eps), max(1, batch_episodes)):
        chunk = eps[k:k + max(1, batch_episodes)]
        for value in _chunk_values(model, chunk, sel, opts, first, longest, contact_distance, device):
            if value is None:
                continue
            if np.isfinite(value):
                total, count = total + value, count + 1
            else:
                bad += 1
    sums = torch.tensor([total, float(count), float(bad)], dtype=torch.float64)
    if ctx is not None:
        sums = all_reduce_sum(ctx, sums)
    total, count, bad = float(sums[0]), int(sums[1]), int(sums[2])
    value = float("inf") if bad else (total / count if count else None)
    return {sel.key: value}


def _chunk_values(model, chunk: Sequence[Episode], sel: RolloutSelection, opts: SampleOptions, first: int,
                  longest: int, contact_distance: float, device) -> list[float | None]:
    """Per episode of `chunk`: the mean over its start frames of the H-step error (None: no start fits)."""
    samples, owners, frames = [], [], []
    for j, ep in enumerate(chunk):
        if not _fits(ep, first, sel.horizon):
            continue  # as in the evaluation: no start frame has H frames after it
        ws = WindowSet([ep], history=first)
        for s in start_frames(ep, first, longest, contact_distance).values():
            samples.append(ws.sample(s - first, opts))
            owners.append(j)
            frames.append(s)
    if not samples:
        return [None] * len(chunk)
    b = collate(samples).to(device)
    # per step k, the hand displacements of every scene, in the batch's scene order
    steps = [np.concatenate([chunk[j].hand_disp[s + k] for j, s in zip(owners, frames)]) for k in range(sel.horizon)]
    traj = model.rollout(b, torch.from_numpy(np.stack(steps)).to(device, b.hand_pos.dtype))  # [H, sum No, 3]
    last = traj[-1].float().cpu()
    scene = b.obj_batch.cpu()
    per_episode: list[list[float]] = [[] for _ in chunk]
    for i, (j, s) in enumerate(zip(owners, frames)):
        ep = chunk[j]
        err = set_errors(last[scene == i].numpy(), ep.obj[s + sel.horizon], ep.has_correspondence, emd=False)
        per_episode[j].append(err[sel.metric])
    return [float(np.mean(v)) if v else None for v in per_episode]
