"""Normalisation statistics, computed once from training windows and stored in the checkpoint.

hand_disp_rms    sqrt(mean over hand particles and axes of dX^(e)^2)            [m]
object_disp_rms  sqrt(mean over object particles and axes of (X_{t+1} - X_t)^2)  [m], from
                 correspondence data; measured-only mixtures use the centroid displacement
                 (per-point displacement is undefined without correspondences)

Both are isotropic scalars, so rotation augmentation about z leaves them unchanged.
"""
from __future__ import annotations

import numpy as np

from crosshand.core.errors import ConfigError


def compute_stats(mixture, n_windows: int = 2000) -> dict:
    rows = mixture.sampler.epoch(0)[:max(1, n_windows)]
    h2, o2, c2 = [], [], []
    n_corr = 0
    for s, i, _ in rows:
        ws = mixture.train_sets[int(s)]
        e, t = ws.index[int(i)]
        ep = ws.episodes[int(e)]
        h2.append(np.mean(ep.hand_disp[t].astype(np.float64) ** 2))
        if ep.has_correspondence:
            o2.append(np.mean((ep.obj[t + 1].astype(np.float64) - ep.obj[t]) ** 2))
            n_corr += 1
        c2.append(np.mean((ep.obj[t + 1].mean(0).astype(np.float64) - ep.obj[t].mean(0)) ** 2))
    if not h2:
        raise ConfigError("no training windows to compute normalisation statistics from")
    hand = float(np.sqrt(np.mean(h2)))
    obj = float(np.sqrt(np.mean(o2))) if o2 else float(np.sqrt(np.mean(c2)))
    if not hand > 0:
        raise ConfigError("the hand never moves in the training windows (hand displacement RMS is 0)")
    # an object that never moves would make the target scale 0; fall back to a fraction of the hand's
    obj = obj if obj > 1e-3 * hand else 1e-3 * hand
    return {"hand_disp_rms": hand, "object_disp_rms": obj, "windows": int(len(h2)), "correspondence_windows": n_corr}
