"""Aggregation over episodes: mean with a 95% confidence interval, counting non-finite values.

A per-episode value is one of three kinds:
  finite      enters the mean and the interval;
  non-finite  NaN or inf: the predictor diverged on that episode. Counted (``nonfinite``), never
              dropped silently, and the row that has any fails (a model that blows up on the hard
              episodes must not score better than one that does not);
  None        the metric does not apply (MSE of measured clouds without correspondences, a
              rollout horizon longer than the episode): neither counted nor failed.

Interval: t_{0.975, n-1} * std / sqrt(n) over the finite values (0 for a single value).
"""
from __future__ import annotations

from typing import Sequence

from crosshand.core.stats import t_half_width


def mean_ci95(values: Sequence[float | None]) -> tuple[float, float, int]:
    """(mean, half-width of the 95% CI, n) of the finite values; NaN mean when there are none."""
    import numpy as np

    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    n = len(v)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(v[0]), 0.0, 1
    return float(v.mean()), t_half_width(v), n


def summarise(values: Sequence[float | None]) -> dict:
    """{mean, ci95, n (finite), nonfinite, applicable} of per-episode values (module docstring)."""
    applicable = [x for x in values if x is not None]
    mean, ci, n = mean_ci95(applicable)
    return {"mean": mean, "ci95": ci, "n": n, "nonfinite": len(applicable) - n, "applicable": len(applicable)}
