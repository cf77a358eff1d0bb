"""The reduced size of CPU sweeps: fewer hand particles per episode.

Most of a graph world model's nodes are hand particles; on a CPU a sweep of dozens of trainings is
affordable only with fewer of them. Each episode keeps n of its hand particles, chosen by farthest
point sampling on its first frame, and the same particles in every frame (positions and
displacements alike), so the hand's motion is unchanged, only sampled more coarsely. The object
particles are all kept. Training and evaluation must see the same reduction.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from crosshand.learn.data.episodes import Episode


def hand_point_indices(first_frame: np.ndarray, n: int) -> np.ndarray:
    """The n hand particles kept of a motion, as sorted indices into its [Ne, 3] first frame (farthest
    point sampling there; the same particles in every frame). One rule for training episodes
    (keep_hand_points) and for planning with a model trained on them (plan/dynamics.py hand_points)."""
    from crosshand.learn.model.clusters import fps_numpy

    return np.sort(fps_numpy(first_frame, n))


def keep_hand_points(episodes: Sequence[Episode], n: int) -> list[Episode]:
    """Each episode with n of its hand particles (all of them where it has n or fewer); n = 0: unchanged."""
    if n < 0:
        raise ValueError(f"hand points must be >= 0, got {n}")
    if n == 0:
        return list(episodes)
    out = []
    for e in episodes:
        if e.hand.shape[1] <= n:
            out.append(e)
            continue
        keep = hand_point_indices(e.hand[0], n)
        out.append(dataclasses.replace(e, hand=e.hand[:, keep], hand_disp=e.hand_disp[:, keep]))
    return out


def subsample_measured(episodes: Sequence[Episode], n: int, seed: int = 0) -> list[Episode]:
    """Each measured episode (no correspondences) with n of its points per frame, drawn independently per
    frame as a camera would give them, from a generator seeded by (seed, episode name): the same points
    on every call, whatever the trial. Simulated episodes, and clouds of n or fewer points, are unchanged;
    n = 0: unchanged. Fewer points raise the Chamfer floor of two draws of one frame (the noise the
    generator's signal/noise line reports at its own count), so compare only evaluations at one n."""
    if n < 0:
        raise ValueError(f"evaluation points must be >= 0, got {n}")
    import zlib

    out = []
    for e in episodes:
        if n == 0 or e.has_correspondence or e.obj.shape[1] <= n:
            out.append(e)
            continue
        rng = np.random.default_rng([seed, zlib.crc32(e.name.rsplit("/", 1)[-1].encode())])
        idx = np.stack([rng.choice(e.obj.shape[1], n, replace=False) for _ in range(e.obj.shape[0])])
        out.append(dataclasses.replace(e, obj=np.take_along_axis(e.obj, idx[:, :, None], axis=1)))
    return out
