"""The 95 % interval of a mean over independent units (episodes, doughs, trials), for every layer.

Half-width t_{0.975, n-1} * s / sqrt(n) (Student t with n - 1 degrees of freedom, s the sample
standard deviation): exact for normal units, and what every table and verdict of the project
reports beside a mean.
"""
from __future__ import annotations

import math
from typing import Sequence


def t_half_width(values: Sequence[float]) -> float:
    """Half-width of the 95 % Student-t interval of the mean of `values`; nan for fewer than two
    (one value says nothing of the spread)."""
    import numpy as np

    v = np.asarray(values, np.float64)
    n = len(v)
    if n < 2:
        return float("nan")
    from scipy.stats import t

    return float(t.ppf(0.975, n - 1) * v.std(ddof=1) / math.sqrt(n))
