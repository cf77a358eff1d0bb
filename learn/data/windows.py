"""Training windows from episodes and their collation into a ParticleBatch.

A window at frame t of an episode is
    current   X_t^(o) [No, 3], X_t^(e) [Ne, 3]
    action    dX_t^(e) [Ne, 3]  (hand displacement to the next frame)
    target    X_{t+1}^(o) [No, 3]
    history   X_t^(o) - X_{t-1}^(o), ..., k frames, newest first [No, k, 3]; measured clouds (no
              correspondences) give every point the displacement of the cloud's centroid
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from crosshand.learn.data.episodes import Episode
from crosshand.learn.model.clusters import clusters_numpy


@dataclass
class SampleOptions:
    history: int = 0
    rotate_z: bool = False        # random rotation about the vertical axis through the object centroid
    resample_points: int = 0      # >0: measured data (no correspondences) gets this many points drawn
                                  # independently at t and t+1, per sample
    n_clusters: int = 0           # >0: FPS cluster labels computed here (CPU, fpsample)


@dataclass
class Sample:
    obj_pos: np.ndarray        # [No, 3]
    hand_pos: np.ndarray       # [Ne, 3]
    hand_disp: np.ndarray      # [Ne, 3]
    obj_next: np.ndarray       # [No', 3] (No' = No with correspondences)
    has_corr: bool
    obj_hist: np.ndarray | None = None   # [No, k, 3]
    obj_cluster: np.ndarray | None = None  # [No]
    meta: dict[str, Any] = field(default_factory=dict)


class WindowSet:
    """All windows (episode, t) of a list of episodes; t >= history so the history exists."""

    def __init__(self, episodes: Sequence[Episode], history: int = 0):
        self.episodes = list(episodes)
        self.history = history
        idx = [(e, t) for e, ep in enumerate(self.episodes) for t in range(history, ep.num_frames - 1)]
        self.index = np.asarray(idx, dtype=np.int64).reshape(-1, 2)  # [W, 2]

    def __len__(self) -> int:
        return len(self.index)

    def sample(self, i: int, opts: SampleOptions, rng: np.random.Generator | None = None) -> Sample:
        e, t = (int(v) for v in self.index[i])
        ep = self.episodes[e]
        obj, nxt = ep.obj[t], ep.obj[t + 1]
        hist = None
        if opts.history:
            if ep.has_correspondence:
                frames = ep.obj[t - opts.history:t + 1]  # [k+1, No, 3]
                hist = np.transpose(np.diff(frames, axis=0)[::-1], (1, 0, 2)).copy()  # [No, k, 3] newest first
            else:  # points are resampled per frame: the centroid's displacement stands for every point
                cent = ep.obj[t - opts.history:t + 1].mean(1)  # [k+1, 3]
                hist = np.broadcast_to(np.diff(cent, axis=0)[::-1][None], (obj.shape[0], opts.history, 3)).copy()
        if not ep.has_correspondence and opts.resample_points > 0:
            if rng is None:
                raise ValueError("resampling measured particles needs a random generator")
            n = opts.resample_points
            ia = rng.choice(obj.shape[0], n, replace=obj.shape[0] < n)
            ib = rng.choice(nxt.shape[0], n, replace=nxt.shape[0] < n)
            obj, nxt = obj[ia], nxt[ib]
            if hist is not None:
                hist = hist[ia]
        hand, disp = ep.hand[t], ep.hand_disp[t]
        if opts.rotate_z:
            if rng is None:
                raise ValueError("rotation augmentation needs a random generator")
            a = rng.uniform(0.0, 2.0 * np.pi)
            c, s = np.cos(a), np.sin(a)
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=obj.dtype)
            centre = obj.mean(0)
            obj, nxt, hand = (obj - centre) @ R.T + centre, (nxt - centre) @ R.T + centre, (hand - centre) @ R.T + centre
            disp = disp @ R.T
            if hist is not None:
                hist = hist @ R.T
        cl = clusters_numpy(obj, opts.n_clusters) if opts.n_clusters > 0 else None
        meta = {"episode": ep.name, "t": t, "domain": ep.domain, "embodiment": ep.embodiment, "task": ep.task}
        return Sample(obj_pos=np.ascontiguousarray(obj, dtype=np.float32), hand_pos=np.ascontiguousarray(hand, dtype=np.float32),
                      hand_disp=np.ascontiguousarray(disp, dtype=np.float32), obj_next=np.ascontiguousarray(nxt, dtype=np.float32),
                      has_corr=ep.has_correspondence, obj_hist=None if hist is None else hist.astype(np.float32),
                      obj_cluster=cl, meta=meta)


def collate(samples: Sequence[Sample]):
    """Samples -> ParticleBatch (CPU tensors); points concatenated scene by scene."""
    import torch

    from crosshand.learn.model.batch import ParticleBatch

    if not samples:
        raise ValueError("collate needs at least one sample")

    def cat(key):
        return torch.from_numpy(np.concatenate([getattr(s, key) for s in samples]))

    def batch_vec(key):
        return torch.repeat_interleave(torch.arange(len(samples)), torch.tensor([len(getattr(s, key)) for s in samples]))

    hist = None
    if all(s.obj_hist is not None for s in samples):
        hist = cat("obj_hist")
    cl = None
    if all(s.obj_cluster is not None for s in samples):
        cl = cat("obj_cluster").long()
    return ParticleBatch(obj_pos=cat("obj_pos"), obj_batch=batch_vec("obj_pos"), hand_pos=cat("hand_pos"),
                         hand_disp=cat("hand_disp"), hand_batch=batch_vec("hand_pos"), num_graphs=len(samples),
                         obj_hist=hist, obj_cluster=cl, obj_next=cat("obj_next"), next_batch=batch_vec("obj_next"),
                         has_corr=torch.tensor([s.has_corr for s in samples]), meta=[s.meta for s in samples])
