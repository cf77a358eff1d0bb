"""Training windows from episodes and their collation into a ParticleBatch.

A window at frame t of an episode is
    current   X_t^(o) [No, 3], X_t^(e) [Ne, 3]
    action    dX_t^(e) [Ne, 3]  (hand displacement to the next frame)
    target    X_{t+1}^(o) [No, 3]
    history   X_t^(o) - X_{t-1}^(o), ..., k frames, newest first [No, k, 3]; measured clouds (no
              correspondences) give every point the displacement of the cloud's centroid
    future    with unroll = K > 1 (multi-step training): the hand displacements dX_{t+1..t+K-1}^(e)
              [K-1, Ne, 3] and the object targets X_{t+2..t+K}^(o) [K-1, No, 3]; the window set
              then holds only frames t with t + K <= T - 1 (every target exists). Measured clouds
              with resample_points = n get n points drawn independently in each future frame, as
              at t and t+1 (the targets are observations, compared by a set distance)

Input noise (GNS-style, Sanchez-Gonzalez et al. 2020), training only, simulated data: the object
positions of frames t-k .. t get a random walk of k+1 independent Gaussian steps of std
noise_std / sqrt(k+1) per coordinate, so X_t^(o) is perturbed by noise_std per coordinate and
each history displacement by one step of the walk. The targets stay the true positions, so the
model learns to bring a perturbed state back to the recorded one, as it must along its own
rollouts. With keep_clean the sample also carries the state without the noise (the same rotation),
for a one-step loss on clean inputs beside the noisy one (loss.clean_one_step_weight).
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
    unroll: int = 1               # >1: the sample carries K-1 future steps (multi-step training)
    noise_std: float = 0.0        # m per coordinate: random-walk input noise on X_t^(o) (module docstring)
    keep_clean: bool = False      # also return the noise-free X_t^(o) and history (Sample.obj_pos_clean)
    reference: bool = False       # measured windows also carry a second draw of frame t's cloud, disjoint from
                                  # the input's points (Sample.obj_ref: the sampling-bias control variate of
                                  # learn/train/objective.py); needs resample_points > 0


@dataclass
class Sample:
    obj_pos: np.ndarray        # [No, 3]
    hand_pos: np.ndarray       # [Ne, 3]
    hand_disp: np.ndarray      # [Ne, 3]
    obj_next: np.ndarray       # [No', 3] (No' = No with correspondences)
    has_corr: bool
    obj_hist: np.ndarray | None = None   # [No, k, 3]
    obj_cluster: np.ndarray | None = None  # [No]
    future_hand_disp: np.ndarray | None = None  # [K-1, Ne, 3]
    future_obj: np.ndarray | None = None        # [K-1, No, 3]
    obj_pos_clean: np.ndarray | None = None     # [No, 3] keep_clean: X_t^(o) without the input noise (rotated alike)
    obj_hist_clean: np.ndarray | None = None    # [No, k, 3] keep_clean: the history without the input noise
    obj_ref: np.ndarray | None = None           # [No, 3] reference: another draw of frame t (measured; a copy of
                                                # obj_pos where there are correspondences)
    meta: dict[str, Any] = field(default_factory=dict)


class WindowSet:
    """All windows (episode, t) of a list of episodes; t >= history so the history exists, and
    t + unroll <= T - 1 so the unroll's targets exist."""

    def __init__(self, episodes: Sequence[Episode], history: int = 0, unroll: int = 1):
        if unroll < 1:
            raise ValueError(f"unroll must be >= 1, got {unroll}")
        self.episodes = list(episodes)
        self.history = history
        self.unroll = unroll
        idx = [(e, t) for e, ep in enumerate(self.episodes) for t in range(history, ep.num_frames - unroll)]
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
            ref = None
            if opts.reference:  # from the points the input did not take, as a second camera frame would give
                rest = np.setdiff1d(np.arange(obj.shape[0]), ia)
                if rest.shape[0] < n:
                    raise ValueError(f"{ep.name}: a reference draw of {n} points needs {2 * n} per frame, "
                                     f"the frame has {obj.shape[0]}")
                ref = obj[rng.choice(rest, n, replace=False)]
            obj, nxt = obj[ia], nxt[ib]
            if hist is not None:
                hist = hist[ia]
        elif opts.reference and not ep.has_correspondence:
            raise ValueError(f"{ep.name}: a reference draw of a measured frame needs resample_points > 0")
        if ep.has_correspondence or not opts.reference:
            ref = obj if opts.reference else None
        fut_disp = fut_obj = None
        if opts.unroll > 1:
            if opts.unroll > self.unroll:
                raise ValueError(f"samples of {opts.unroll} steps from a window set built for {self.unroll}")
            fut_disp = ep.hand_disp[t + 1:t + opts.unroll]
            fut_obj = ep.obj[t + 2:t + opts.unroll + 1]
            if not ep.has_correspondence and opts.resample_points > 0:  # an independent draw per future frame
                n = opts.resample_points
                fut_obj = np.stack([f[rng.choice(f.shape[0], n, replace=f.shape[0] < n)] for f in fut_obj])
        clean = (obj, hist) if opts.keep_clean else None
        if opts.noise_std > 0 and ep.has_correspondence:
            if rng is None:
                raise ValueError("input noise needs a random generator")
            k = opts.history
            steps = rng.normal(0.0, opts.noise_std / np.sqrt(k + 1), size=(k + 1,) + obj.shape)  # frames t-k .. t
            obj = obj + steps.sum(0)
            if hist is not None:  # hist[:, j] is frame t-j minus t-j-1: it gains step k-j of the walk
                hist = hist + np.transpose(steps[:0:-1], (1, 0, 2))
        hand, disp = ep.hand[t], ep.hand_disp[t]
        if opts.rotate_z:
            if rng is None:
                raise ValueError("rotation augmentation needs a random generator")
            a = rng.uniform(0.0, 2.0 * np.pi)
            c, s = np.cos(a), np.sin(a)
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=obj.dtype)
            centre = obj.mean(0)
            obj, nxt, hand = (obj - centre) @ R.T + centre, (nxt - centre) @ R.T + centre, (hand - centre) @ R.T + centre
            if ref is not None:
                ref = (ref - centre) @ R.T + centre
            disp = disp @ R.T
            if hist is not None:
                hist = hist @ R.T
            if fut_disp is not None:
                fut_disp, fut_obj = fut_disp @ R.T, (fut_obj - centre) @ R.T + centre
            if clean is not None:  # the same rigid motion as the noisy state (centre included)
                clean = ((clean[0] - centre) @ R.T + centre, None if clean[1] is None else clean[1] @ R.T)
        cl = clusters_numpy(obj, opts.n_clusters) if opts.n_clusters > 0 else None
        meta = {"episode": ep.name, "t": t, "domain": ep.domain, "embodiment": ep.embodiment, "task": ep.task}
        return Sample(obj_pos=np.ascontiguousarray(obj, dtype=np.float32), hand_pos=np.ascontiguousarray(hand, dtype=np.float32),
                      hand_disp=np.ascontiguousarray(disp, dtype=np.float32), obj_next=np.ascontiguousarray(nxt, dtype=np.float32),
                      has_corr=ep.has_correspondence, obj_hist=None if hist is None else hist.astype(np.float32),
                      obj_cluster=cl, meta=meta,
                      future_hand_disp=None if fut_disp is None else np.ascontiguousarray(fut_disp, dtype=np.float32),
                      future_obj=None if fut_obj is None else np.ascontiguousarray(fut_obj, dtype=np.float32),
                      obj_pos_clean=None if clean is None else np.ascontiguousarray(clean[0], dtype=np.float32),
                      obj_hist_clean=None if clean is None or clean[1] is None else clean[1].astype(np.float32),
                      obj_ref=None if ref is None else np.ascontiguousarray(ref, dtype=np.float32))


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
    fut_disp = fut_obj = None
    if all(s.future_obj is not None for s in samples):
        steps = {s.future_obj.shape[0] for s in samples}
        if len(steps) != 1:
            raise ValueError(f"samples of different unroll lengths in one batch: {sorted(steps)}")
        fut_disp = torch.from_numpy(np.concatenate([s.future_hand_disp for s in samples], axis=1))
        fut_obj = torch.from_numpy(np.concatenate([s.future_obj for s in samples], axis=1))
    clean_pos = clean_hist = None
    if all(s.obj_pos_clean is not None for s in samples):
        clean_pos = cat("obj_pos_clean")
        if all(s.obj_hist_clean is not None for s in samples):
            clean_hist = cat("obj_hist_clean")
    ref = cat("obj_ref") if all(s.obj_ref is not None for s in samples) else None
    return ParticleBatch(obj_pos=cat("obj_pos"), obj_batch=batch_vec("obj_pos"), hand_pos=cat("hand_pos"),
                         hand_disp=cat("hand_disp"), hand_batch=batch_vec("hand_pos"), num_graphs=len(samples),
                         obj_hist=hist, obj_cluster=cl, obj_next=cat("obj_next"), next_batch=batch_vec("obj_next"),
                         future_hand_disp=fut_disp, future_obj=fut_obj, obj_pos_clean=clean_pos,
                         obj_hist_clean=clean_hist, obj_ref=ref,
                         has_corr=torch.tensor([s.has_corr for s in samples]), meta=[s.meta for s in samples])
