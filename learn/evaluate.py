"""Evaluation of a world model on episodes: one-step and rollout errors with 95% CIs over episodes.

Metrics (learn/losses.py conventions): MSE [m^2] where correspondences exist, Chamfer [m] and
exact EMD [m] always. One-step: every window of an episode, averaged per episode. Rollout: from the
first window, H steps open loop under the recorded hand displacements; the error of the final
predicted frame. The "nothing moves" baseline (predict X_{t+1} = X_t) is reported alongside.

Aggregation: per (embodiment, domain) group and overall, the mean over episodes of the per-episode
values with a 95% confidence interval, t_{0.975, n-1} * std / sqrt(n) (0 for a single episode).
"""
from __future__ import annotations

import math
from collections import defaultdict
from typing import Sequence

import numpy as np
import torch

from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.losses import chamfer, emd_exact, pad_by_batch
from crosshand.learn.model.particle_model import ParticleWorldModel

METRICS = ("mse", "chamfer", "emd")


def mean_ci95(values: Sequence[float]) -> tuple[float, float, int]:
    """(mean, half-width of the 95% CI, n) of finite values; NaN mean when none."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    n = len(v)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(v[0]), 0.0, 1
    from scipy.stats import t

    return float(v.mean()), float(t.ppf(0.975, n - 1) * v.std(ddof=1) / math.sqrt(n)), n


def _set_errors(pred: np.ndarray, target: np.ndarray, corr: bool, emd: bool) -> dict[str, float]:
    out = {"mse": float(((pred - target) ** 2).sum(1).mean()) if corr else float("nan"),
           "chamfer": float(chamfer(torch.from_numpy(pred)[None].double(), torch.from_numpy(target)[None].double())[0])}
    out["emd"] = emd_exact(pred, target) if emd else float("nan")
    return out


@torch.no_grad()
def episode_errors(model: ParticleWorldModel, ep: Episode, horizon: int, device: torch.device | str = "cpu",
                   emd: bool = True, batch_size: int = 64) -> dict[str, float]:
    """Per-episode one-step (mean over windows) and rollout errors, model and baseline."""
    hist = model.cfg.history
    ws = WindowSet([ep], history=hist)
    opts = SampleOptions(history=hist, n_clusters=model.cfg.n_clusters if model.cfg.hierarchical else 0)
    one, base = defaultdict(list), defaultdict(list)
    for start in range(0, len(ws), batch_size):
        samples = [ws.sample(i, opts) for i in range(start, min(len(ws), start + batch_size))]
        b = collate(samples).to(device)
        pred = model.step(b).float().cpu()
        for k, s in enumerate(samples):
            p = pred[(b.obj_batch == k).cpu()].numpy()
            for m, v in _set_errors(p, s.obj_next, ep.has_correspondence, emd).items():
                one[m].append(v)
            for m, v in _set_errors(s.obj_pos, s.obj_next, ep.has_correspondence, emd).items():
                base[m].append(v)
    out = {f"one_step_{m}": float(np.mean(one[m])) for m in METRICS}
    out.update({f"baseline_one_step_{m}": float(np.mean(base[m])) for m in METRICS})
    t0 = hist
    H = min(horizon, ep.num_frames - 1 - t0)
    if H >= 1:
        s0 = ws.sample(0, opts)
        b0 = collate([s0]).to(device)
        disps = torch.from_numpy(ep.hand_disp[t0:t0 + H]).to(device).to(b0.hand_pos.dtype)
        traj = model.rollout(b0, disps)
        final = traj[-1].float().cpu().numpy()
        target = ep.obj[t0 + H]
        for m, v in _set_errors(final, target, ep.has_correspondence, emd).items():
            out[f"rollout_{m}"] = v
        for m, v in _set_errors(ep.obj[t0], target, ep.has_correspondence, emd).items():
            out[f"baseline_rollout_{m}"] = v
        out["rollout_horizon"] = H
    return out


def evaluate_episodes(model: ParticleWorldModel, episodes: Sequence[Episode], horizon: int = 5,
                      device: torch.device | str = "cpu", emd: bool = True) -> dict:
    """{"groups": {"<embodiment>/<domain>": {metric: {mean, ci95, n}}}, "all": {...}, "episodes": [...]}."""
    model = model.to(device).eval()
    rows = []
    for ep in episodes:
        r = episode_errors(model, ep, horizon, device, emd)
        r.update({"episode": ep.name, "embodiment": ep.embodiment, "domain": ep.domain, "task": ep.task})
        rows.append(r)
    groups = defaultdict(list)
    for r in rows:
        groups[f"{r['embodiment']}/{r['domain']}"].append(r)
    keys = sorted({k for r in rows for k in r if k.startswith(("one_step_", "rollout_", "baseline_")) and k != "rollout_horizon"})

    def summarise(rs):
        return {k: dict(zip(("mean", "ci95", "n"), mean_ci95([r.get(k) for r in rs]))) for k in keys}

    return {"groups": {g: summarise(rs) for g, rs in sorted(groups.items())}, "all": summarise(rows),
            "episodes": rows, "horizon": horizon}


def format_markdown(result: dict) -> str:
    cols = [k for k in ("one_step_mse", "one_step_chamfer", "one_step_emd", "rollout_mse", "rollout_chamfer",
                        "rollout_emd", "baseline_one_step_mse") if k in result["all"]]
    lines = ["| group | episodes | " + " | ".join(cols) + " |", "|---" * (len(cols) + 2) + "|"]
    for name, g in list(result["groups"].items()) + [("all", result["all"])]:
        n = max((v["n"] for v in g.values()), default=0)
        cells = [f"{g[c]['mean']:.3e} ± {g[c]['ci95']:.1e}" if c in g and np.isfinite(g[c]["mean"]) else "n/a" for c in cols]
        lines.append(f"| {name} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\nMSE in m², Chamfer and EMD in m; ± is the 95% CI over episodes.\n"
