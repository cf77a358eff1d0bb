"""Sampled training subsets for embodiment scaling, when every subset of the pool is too many.

The pool is the sweep's hands that are not targets plus its training-only hands (train_pool, e.g.
procedural/<seed>): a subset never holds a target, so a target's held-out episodes are scored by
models that never saw that hand, and the same subsets serve every target (with share_training one
training per subset scores all of them, as the every-subset mode's "all" model does).

Per size x: K distinct subsets drawn uniformly without replacement from the C(P, x) subsets of the
pool (all of them when C(P, x) <= K, e.g. x = P gives the one). The generator is seeded by
(subset_seed, x) alone, so the subsets of one size do not move when other sizes are added or
removed, and a re-run draws the same ones.
"""
from __future__ import annotations

import math

import numpy as np


def subset_pool(cfg) -> list[str]:
    """The hands subsets are drawn from, in a fixed order (hands first, then train_pool)."""
    targets = set(cfg.targets or cfg.hands)
    return [h for h in cfg.hands if h not in targets] + [h for h in cfg.train_pool if h not in targets]


def draw_subsets(pool: list[str], size: int, count: int, seed: int) -> list[list[str]]:
    """`count` distinct subsets of `size` hands of `pool` (fewer when fewer exist), each in pool order."""
    if not 1 <= size <= len(pool):
        raise ValueError(f"subset size {size} outside 1..{len(pool)} (pool {pool})")
    if count < 1:
        raise ValueError(f"subsets per size must be >= 1, got {count}")
    if math.comb(len(pool), size) <= count:
        import itertools

        return [list(s) for s in itertools.combinations(pool, size)]
    rng = np.random.default_rng([seed, size])
    seen: list[tuple[int, ...]] = []
    while len(seen) < count:  # rejection of repeats: C(P, x) > count, so a new subset always exists
        pick = tuple(sorted(int(i) for i in rng.choice(len(pool), size, replace=False)))
        if pick not in seen:
            seen.append(pick)
    return [[pool[i] for i in pick] for pick in seen]
