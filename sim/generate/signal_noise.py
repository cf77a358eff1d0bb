"""Signal-to-noise of measured-domain episodes: how far the object moves against how far two
observations of the same, unmoved object lie apart.

A model trained or evaluated on measured clouds is scored by a Chamfer distance to the observed
cloud, whose floor, even for a perfect prediction, is what two independent observations of one
state differ by (resampling to `count` points, depth noise, outliers, dropout). A co-training
effect is only visible where the object moves by several such floors. Per episode:

  noise  N = chamfer(observation of frame 0, an independent re-observation of frame 0)   [m]
  motion M = mean over the object's particles of |x_T - x_0| (true positions, with correspondence)
  step   m = mean over frames of the mean particle displacement between consecutive frames
  SNR = M / N (episode), m / N (one step)

chamfer(a, b) = mean_a min_b |a - b| + mean_b min_a |a - b| over the measured (not padding)
points: the same sum of the two mean nearest distances as the learner's Chamfer metric.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    return float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


@dataclass
class SignalNoise:
    motion: float       # M [m]
    step_motion: float  # m [m]
    noise: float        # N [m]

    @staticmethod
    def of_episode(dense: np.ndarray, seen: np.ndarray, seen_real: np.ndarray, again: np.ndarray,
                   again_real: np.ndarray) -> "SignalNoise":
        """dense [T, N, 3] true object points (correspondence); seen/again [count, 3] two
        observations of frame 0 with their `real` masks."""
        d = np.asarray(dense, np.float64)
        motion = float(np.linalg.norm(d[-1] - d[0], axis=-1).mean())
        step = float(np.linalg.norm(np.diff(d, axis=0), axis=-1).mean()) if len(d) > 1 else 0.0
        return SignalNoise(motion, step, chamfer(seen[seen_real], again[again_real]))


def summarise(values: list[SignalNoise]) -> dict[str, float]:
    """Means over episodes [m] and the ratios of the means."""
    if not values:
        return {}
    M = float(np.mean([v.motion for v in values]))
    m = float(np.mean([v.step_motion for v in values]))
    N = float(np.nanmean([v.noise for v in values]))
    return {"episodes": len(values), "motion": M, "step_motion": m, "noise": N,
            "snr": M / N if N > 0 else float("inf"), "snr_step": m / N if N > 0 else float("inf")}
