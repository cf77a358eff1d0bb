"""Errors of the model and the baselines on one episode: one-step windows and rollouts.

One-step: every window t = k .. T-2 of the episode (k = the model's history length, so every
predictor is scored on the same windows), the error of the predicted X_{t+1}, averaged over the
windows. Rollout: open loop under the recorded hand displacements from several start frames,
    first          the first window (the hand is usually still approaching),
    contact_onset  the first step that brings the hand into contact (baselines.contact_onset),
    middle         half-way between the first and the last start that fits the longest horizon,
clamped so the longest horizon fits where the episode allows; the error of the frame h steps
after the start, for each h in `horizons`, averaged over the start frames (values per start frame
are kept in the result). Metrics (learn/losses.py): MSE [m^2] where correspondences exist,
Chamfer [m] and exact EMD [m] always. A prediction with a NaN or inf coordinate scores NaN on
every metric (stats.py counts it).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.evaluate.baselines import BASELINES, CONTACT_DISTANCE, baseline_rollout, contact_onset, velocity
from crosshand.learn.evaluate.baselines import applies, follow_displacement, pushed_out_displacement, RIGID_TASKS
from crosshand.learn.losses import chamfer, emd_exact
from crosshand.learn.model.particle_model import ParticleWorldModel

SET_METRICS = ("mse", "chamfer", "emd")


def metric_names(horizons: Sequence[int]) -> list[str]:
    return [f"one_step_{m}" for m in SET_METRICS] + [f"rollout{h}_{m}" for h in horizons for m in SET_METRICS]


def set_errors(pred: np.ndarray, target: np.ndarray, corr: bool, emd: bool) -> dict[str, float | None]:
    """MSE (None without correspondences), Chamfer and EMD (None when emd is off) of one predicted set."""
    if not np.all(np.isfinite(pred)):
        nan = float("nan")
        return {"mse": nan if corr else None, "chamfer": nan, "emd": nan if emd else None}
    p, t = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    return {"mse": float(((p - t) ** 2).sum(1).mean()) if corr else None,
            "chamfer": float(chamfer(torch.from_numpy(p)[None], torch.from_numpy(t)[None])[0]),
            "emd": emd_exact(p, t) if emd else None}


def _mean(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def start_frames(ep: Episode, first: int, longest: int, contact_distance: float) -> dict[str, int]:
    """Rollout start frames by label (module docstring); a frame named twice is kept once."""
    last = max(first, ep.num_frames - 1 - longest)
    onset = contact_onset(ep, contact_distance, first)
    named = {"first": first, "contact_onset": None if onset is None else min(max(onset, first), last),
             "middle": (first + last) // 2}
    out, seen = {}, set()
    for label, t in named.items():
        if t is not None and t not in seen:
            out[label] = t
            seen.add(t)
    return out


@torch.no_grad()
def _model_one_step(model: ParticleWorldModel, ws: WindowSet, opts: SampleOptions, device, batch_size: int) -> list:
    preds = []
    for start in range(0, len(ws), batch_size):
        samples = [ws.sample(i, opts) for i in range(start, min(len(ws), start + batch_size))]
        b = collate(samples).to(device)
        pred = model.step(b).float().cpu()
        batch = b.obj_batch.cpu()
        preds += [pred[batch == k].numpy() for k in range(len(samples))]
    return preds


@torch.no_grad()
def _model_rollouts(model: ParticleWorldModel, ep: Episode, ws: WindowSet, opts: SampleOptions, starts: list[int],
                    length: int, device) -> np.ndarray:
    """[S, length, No, 3]: the model's rollouts from every start frame, as one batch of S scenes."""
    b = collate([ws.sample(s - ws.history, opts) for s in starts]).to(device)
    disps = np.stack([np.concatenate([ep.hand_disp[s + k] for s in starts]) for k in range(length)])
    traj = model.rollout(b, torch.from_numpy(disps).to(device, b.hand_pos.dtype)).float().cpu()  # [L, S*No, 3]
    No = ep.obj.shape[1]
    return traj.reshape(length, len(starts), No, 3).permute(1, 0, 2, 3).numpy()


def episode_errors(model: ParticleWorldModel, ep: Episode, horizons: Sequence[int] = (5, 10),
                   device: torch.device | str = "cpu", emd: bool = True, contact_distance: float = CONTACT_DISTANCE,
                   batch_size: int = 64, first_frame: int = 0) -> dict:
    """{"values": {predictor: {metric: value}}, "starts": {label: frame}, "rollout_length": L} of one episode.

    Windows and rollouts start at max(model history, first_frame): models with different history
    lengths are compared on the same frames by passing the largest history as first_frame.
    """
    hist = max(model.cfg.history, int(first_frame))
    corr = ep.has_correspondence
    ws = WindowSet([ep], history=hist)  # windows t >= hist; samples carry the model's own history length
    opts = SampleOptions(history=model.cfg.history, n_clusters=model.cfg.n_clusters if model.cfg.hierarchical else 0)
    names = ("model",) + BASELINES
    scored = ("model",) + tuple(p for p in BASELINES if applies(p, ep))  # the others: None ("n/a")
    per_window = {p: {m: [] for m in SET_METRICS} for p in names}
    rigid = ep.task in RIGID_TASKS
    model_pred = _model_one_step(model, ws, opts, device, batch_size) if len(ws) else []
    for k, t in enumerate(range(hist, ep.num_frames - 1)):
        x, target = ep.obj[t].astype(np.float64), ep.obj[t + 1]
        h, u = ep.hand[t].astype(np.float64), ep.hand_disp[t].astype(np.float64)
        preds = {"model": model_pred[k], "nothing_moves": x, "constant_velocity": x + velocity(ep, t),
                 "follows_hand": x + follow_displacement(x, h, u, contact_distance, rigid)}
        if "pushed_out" in scored:
            preds["pushed_out"] = x + pushed_out_displacement(x, h, u, contact_distance)
        for p in names:
            errs = set_errors(preds[p], target, corr, emd) if p in scored else dict.fromkeys(SET_METRICS)
            for m, v in errs.items():
                per_window[p][m].append(v)
    values = {p: {f"one_step_{m}": _mean(per_window[p][m]) for m in SET_METRICS} for p in names}

    horizons = sorted(set(int(h) for h in horizons))
    starts = start_frames(ep, hist, max(horizons), contact_distance)
    frames = list(starts.values())
    length = min(max(horizons), ep.num_frames - 1 - max(frames)) if frames else 0
    by_start: dict[str, dict] = {p: {} for p in names}
    if length >= 1:
        rollouts = {"model": _model_rollouts(model, ep, ws, opts, frames, length, device)}
        for p in scored[1:]:
            rollouts[p] = np.stack([baseline_rollout(p, ep, s, length, contact_distance) for s in frames])
        for p in names:
            for h in horizons:
                errs = [set_errors(rollouts[p][j, h - 1], ep.obj[s + h], corr, emd) if h <= length and p in scored
                        else None for j, s in enumerate(frames)]
                for m in SET_METRICS:
                    vals = [None if e is None else e[m] for e in errs]
                    values[p][f"rollout{h}_{m}"] = _mean(vals)
                    by_start[p][f"rollout{h}_{m}"] = dict(zip(starts, vals))
    else:
        for p in names:
            values[p].update({f"rollout{h}_{m}": None for h in horizons for m in SET_METRICS})
    return {"values": values, "starts": starts, "rollout_length": length, "by_start": by_start}
