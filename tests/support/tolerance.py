"""The suite's tolerance policy, in one place.

Bitwise equality is for file round trips (write -> read gives the same bytes/arrays) and for
pure-numpy code run twice with the same seed. Every other comparison of two code paths (batched vs
one by one, chunked vs whole, CPU vs CUDA, a restored state vs the original) reorders or fuses
floating-point operations, so it gets a tolerance derived from float rounding:

    atol = n_ops * eps(dtype) * magnitude

with `magnitude` the size of the values compared (or of the terms summed), and `n_ops` the length
of the longest chain of roundings that differs between the paths (a sum of k terms in another order:
k; a transform chain of depth d: d). Each test states its n_ops and magnitude next to the call.
Where the paths differ by more than rounding (an iterative solver restarted from a restored state),
the test states that reason and the bound it measured, and also checks that a genuinely wrong
result (no restore, another action) lies far outside the bound, so the test can still fail.
"""
from __future__ import annotations

import numpy as np


def rounding_atol(dtype, magnitude: float, n_ops: int) -> float:
    """Worst-case absolute error of `n_ops` chained roundings of values of size `magnitude`."""
    return float(n_ops * np.finfo(dtype).eps * magnitude)
