"""A mixture of episode sources with configured sampling proportions, split by episode.

Each source is a path (file, directory or glob) with a domain tag ("sim" or "real") and a weight.
Sampling proportions:

* without a co-training ratio: source s is drawn with probability w_s / sum(w);
* with co-training ratio r (the paper's x-axis: the amount of simulated data relative to a fixed
  amount of real data): all real sources together get 1 / (1 + r), all sim sources r / (1 + r),
  split inside each domain by weight. r = 0 trains on real data only. An epoch then holds
  (1 + r) times the number of real training windows, so each epoch sees the real data once and
  r times that amount of simulated data.

Draws per source in epoch e: round(p_s * n * (e + 1)) - round(p_s * n * e) with n = epoch_size, so
after any number of epochs every source has had its configured share to within one sample (an
epoch's total may differ from n by less than the number of sources). Windows are
taken from a per-source permutation (without replacement until the source is exhausted), and the
epoch is shuffled. The epoch order is a pure function of (seed, epoch), so DDP ranks can each take
their shard of the same order (``MixtureSampler.epoch(..., rank, world_size)``).

Validation split by episode: an episode is held out when a hash of (split_seed, file name) falls
below val_fraction, so a given episode is in the same split whatever other files a source holds
(needed for sweeps, which evaluate every trial on the same held-out target episodes).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.learn.data.episodes import Episode, expand_paths, load_episode
from crosshand.learn.data.windows import SampleOptions, WindowSet

DOMAINS = ("sim", "real")


@dataclass
class SourceConfig:
    path: str = ""                  # file, directory (all *.h5 below) or glob
    domain: str = "sim"             # sim | real; must match the files' own domain attribute
    weight: float = 1.0             # relative sampling weight inside its domain (or overall without a ratio)
    name: str = ""                  # label in metrics; defaults to the path
    embodiments: list[str] = field(default_factory=list)  # keep only these hands (empty: all)
    tasks: list[str] = field(default_factory=list)        # keep only these tasks (empty: all)
    max_episodes: int = 0           # >0: the first n episodes (by file name) left after the filters

    @property
    def label(self) -> str:
        return self.name or self.path


@dataclass
class DataConfig:
    sources: list[SourceConfig] = field(default_factory=list)
    cotrain_ratio: float | None = None  # sim:real amount; None: plain weights
    val_fraction: float = 0.2
    split_seed: int = 0
    history: int = 0
    rotate_z: bool = True
    resample_points: int = 0        # measured data: points drawn per sample at t and t+1 (0: all)
    epoch_size: int = 0             # windows per epoch; 0: automatic (see module docstring)
    stats_windows: int = 2000       # windows used to compute normalisation statistics
    num_workers: int = 0            # DataLoader worker processes
    noise_std: float = 0.0          # m: random-walk input noise on the object (training windows, simulated
                                    # data; learn/data/windows.py)
    noise_anneal_end: float = 0.0   # > 0: the noise std falls linearly from noise_std at the run's first
                                    # optimiser step to 0 at this fraction of the run, and stays 0 after
                                    # (noise_scale below); 0: constant noise

    def validate(self) -> None:
        if not self.sources:
            raise ConfigError("data.sources is empty: give at least one {path, domain, weight}")
        for i, s in enumerate(self.sources):
            if not s.path:
                raise ConfigError(f"data.sources[{i}].path is empty")
            if s.domain not in DOMAINS:
                raise ConfigError(f"data.sources[{i}].domain {s.domain!r}; known: {', '.join(DOMAINS)}")
            if not s.weight > 0:
                raise ConfigError(f"data.sources[{i}].weight must be > 0, got {s.weight}")
        if self.cotrain_ratio is not None and self.cotrain_ratio < 0:
            raise ConfigError(f"data.cotrain_ratio must be >= 0, got {self.cotrain_ratio}")
        if not self.noise_std >= 0:
            raise ConfigError(f"data.noise_std must be >= 0 m, got {self.noise_std}")
        if not 0.0 <= self.noise_anneal_end <= 1.0:
            raise ConfigError(f"data.noise_anneal_end is a fraction of the run in [0, 1], got {self.noise_anneal_end}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"data.val_fraction must be in [0, 1), got {self.val_fraction}")


def noise_scale(progress: float, anneal_end: float) -> float:
    """The factor on data.noise_std at `progress` (optimiser steps done / steps of the run, in
    [0, 1]): 1 throughout without annealing (anneal_end = 0), else 1 - progress / anneal_end down to
    0 at anneal_end and 0 after it. Why: the noise trains the model to pull a perturbed state back
    (what its rollouts need), but a model trained only on perturbed inputs is less exact on clean
    ones; annealing ends the run on the clean one-step data."""
    if anneal_end <= 0.0:
        return 1.0
    return max(0.0, 1.0 - progress / anneal_end)


def is_validation_episode(name: str, val_fraction: float, split_seed: int) -> bool:
    h = hashlib.sha256(f"{split_seed}:{Path(name).name}".encode()).digest()
    return int.from_bytes(h[:8], "little") / 2.0**64 < val_fraction


def split_episodes(episodes: Sequence[Episode], val_fraction: float, split_seed: int) -> tuple[list[Episode], list[Episode]]:
    train, val = [], []
    for ep in episodes:
        (val if is_validation_episode(ep.name, val_fraction, split_seed) else train).append(ep)
    if val_fraction > 0 and not val and len(train) >= 2:
        # a source too small for the hash rule to pick any: hold out the episode with the smallest hash
        key = [hashlib.sha256(f"{split_seed}:{Path(e.name).name}".encode()).digest() for e in train]
        val.append(train.pop(int(np.argmin([int.from_bytes(k[:8], "little") for k in key]))))
    return train, val


def source_probabilities(domains: Sequence[str], weights: Sequence[float], cotrain_ratio: float | None) -> np.ndarray:
    """Sampling probability of each source [S]; see the module docstring."""
    w = np.asarray(weights, dtype=np.float64)
    d = np.asarray(domains)
    if cotrain_ratio is None:
        return w / w.sum()
    r = float(cotrain_ratio)
    sim, real = d == "sim", d == "real"
    if not real.any():
        raise ConfigError("data.cotrain_ratio is set but no source has domain 'real'")
    if r > 0 and not sim.any():
        raise ConfigError(f"data.cotrain_ratio={r} asks for simulated data but no source has domain 'sim'")
    p = np.zeros_like(w)
    p[real] = w[real] / w[real].sum() / (1.0 + r)
    if r > 0:
        p[sim] = w[sim] / w[sim].sum() * r / (1.0 + r)
    return p


class MixtureSampler:
    """Epoch orders of (source, window, sample_seed) triples honouring the source probabilities."""

    def __init__(self, source_sizes: Sequence[int], probs: np.ndarray, epoch_size: int, seed: int = 0):
        self.sizes = [int(s) for s in source_sizes]
        self.probs = np.asarray(probs, dtype=np.float64)
        self.epoch_size = int(epoch_size)
        self.seed = int(seed)
        for s, (n, p) in enumerate(zip(self.sizes, self.probs)):
            if p > 0 and n == 0:
                raise ConfigError(f"source {s} has sampling probability {p:.3f} but no training windows")

    def epoch(self, epoch: int, rank: int = 0, world_size: int = 1) -> np.ndarray:
        """[n, 3] int64 rows (source, window, seed); rank r of world_size takes rows r::world_size,
        all shards of equal length (the remainder is dropped) so DDP ranks step in lockstep."""
        rng = np.random.default_rng([self.seed, epoch])
        n = self.epoch_size
        counts = (np.floor(self.probs * n * (epoch + 1) + 0.5) - np.floor(self.probs * n * epoch + 0.5)).astype(np.int64)
        rows = []
        for s, (n_draw, size) in enumerate(zip(counts, self.sizes)):
            if n_draw == 0:
                continue
            reps = -(-n_draw // size)
            idx = np.concatenate([rng.permutation(size) for _ in range(reps)])[:n_draw]
            rows.append(np.stack([np.full(n_draw, s), idx], 1))
        order = np.concatenate(rows) if rows else np.zeros((0, 2), dtype=np.int64)
        order = order[rng.permutation(len(order))]
        seeds = rng.integers(0, 2**62, size=len(order))
        order = np.concatenate([order, seeds[:, None]], 1).astype(np.int64)
        per_rank = len(order) // world_size
        return order[rank::world_size][:per_rank]


class Mixture:
    """Loaded sources, their train/val windows and the sampler."""

    def __init__(self, cfg: DataConfig, n_clusters: int = 0, seed: int = 0,
                 episodes_by_source: Sequence[Sequence[Episode]] | None = None, unroll: int = 1,
                 reference: bool = False):
        """unroll: training windows of that many steps (multi-step loss); validation stays one-step.
        reference: training windows of measured clouds carry a second draw of frame t (SampleOptions)."""
        cfg.validate()
        self.cfg = cfg
        self.reference = reference
        self.sources = list(cfg.sources)
        if episodes_by_source is None:
            episodes_by_source = [load_source(s, i) for i, s in enumerate(self.sources)]
        self.train_sets: list[WindowSet] = []
        self.val_sets: list[WindowSet] = []
        for src, eps in zip(self.sources, episodes_by_source):
            for ep in eps:
                if ep.domain != src.domain:
                    raise ConfigError(f"source {src.label!r} is tagged domain={src.domain!r} but {ep.name} says "
                                      f"domain={ep.domain!r}")
            tr, va = split_episodes(eps, cfg.val_fraction, cfg.split_seed)
            self.train_sets.append(WindowSet(tr, cfg.history, unroll))
            self.val_sets.append(WindowSet(va, cfg.history))
        self._check_episodes()
        self.probs = source_probabilities([s.domain for s in self.sources], [s.weight for s in self.sources],
                                          cfg.cotrain_ratio)
        sizes = [len(w) for w in self.train_sets]
        self.epoch_size = cfg.epoch_size or self._auto_epoch_size(sizes)
        self.sampler = MixtureSampler(sizes, self.probs, self.epoch_size, seed)
        self.train_opts = SampleOptions(history=cfg.history, rotate_z=cfg.rotate_z,
                                        resample_points=cfg.resample_points, n_clusters=n_clusters, unroll=unroll,
                                        noise_std=cfg.noise_std, reference=reference)
        self.eval_opts = SampleOptions(history=cfg.history, rotate_z=False, resample_points=cfg.resample_points,
                                       n_clusters=n_clusters)

    def _check_episodes(self) -> None:
        """Resampling more measured points than an episode has is refused; mixed time steps are warned about."""
        eps = self.train_episodes() + self.val_episodes()
        n = self.cfg.resample_points
        if self.reference and any(not e.has_correspondence for e in eps):
            few = [(e.name, e.obj.shape[1]) for e in eps if not e.has_correspondence and e.obj.shape[1] < 2 * n]
            if n <= 0 or few:
                raise ConfigError(f"loss.sampling_debias draws a second set of data.resample_points={n} points from "
                                  f"each measured frame, disjoint from the input's: it needs resample_points > 0 and "
                                  f"at least twice as many points per frame"
                                  + (f" ({few[0][0]} has {few[0][1]})" if few else ""))
        if n > 0:
            short = [(e.name, e.obj.shape[1]) for e in eps if not e.has_correspondence and e.obj.shape[1] < n]
            if short:
                name, count = min(short, key=lambda x: x[1])
                raise ConfigError(f"data.resample_points={n} but {len(short)} measured episode(s) have fewer points "
                                  f"per frame (e.g. {name}: {count}); points would repeat: set "
                                  f"data.resample_points <= {count} (or 0: all points)")
        dts = sorted({round(e.dt, 9) for e in eps if e.dt > 0})
        if len(dts) > 1:
            import warnings

            warnings.warn(f"training episodes have different time steps dt = {', '.join(f'{d:g}' for d in dts)} s: "
                          f"the model predicts one step of displacement, so steps of different length are "
                          f"different tasks (generate the data with one dt, or train one model per dt)", stacklevel=3)

    def fingerprint(self) -> str:
        """A digest of which episodes (file name, shapes, first and last frame) are in which split."""
        h = hashlib.sha256()
        for split, sets in (("train", self.train_sets), ("val", self.val_sets)):
            for s, ws in enumerate(sets):
                for ep in ws.episodes:
                    h.update(f"{split}:{s}:{Path(ep.name).name}:{ep.obj.shape}:{ep.hand.shape}".encode())
                    h.update(np.ascontiguousarray(ep.obj[[0, -1]]).tobytes())
                    h.update(np.ascontiguousarray(ep.hand[[0, -1]]).tobytes())
        return h.hexdigest()

    def _auto_epoch_size(self, sizes: list[int]) -> int:
        if self.cfg.cotrain_ratio is None:
            return max(1, sum(sizes))
        real = sum(n for n, s in zip(sizes, self.sources) if s.domain == "real")
        return max(1, int(round(real * (1.0 + self.cfg.cotrain_ratio))))

    def train_sample(self, row: Sequence[int], noise_scale: float = 1.0, keep_clean: bool = False):
        """The training window of `row` (source, index, seed); noise_scale multiplies data.noise_std
        (the annealing schedule, `noise_scale` below); keep_clean also returns the window's noise-free
        positions (Sample.obj_pos_clean, for loss.clean_one_step_weight)."""
        s, i, seed = (int(v) for v in row)
        opts = self.train_opts
        if noise_scale != 1.0 or keep_clean:
            opts = replace(opts, noise_std=opts.noise_std * noise_scale, keep_clean=keep_clean)
        return self.train_sets[s].sample(i, opts, np.random.default_rng(seed))

    def val_rows(self) -> list[tuple[int, int]]:
        return [(s, i) for s, ws in enumerate(self.val_sets) for i in range(len(ws))]

    def val_sample(self, row: Sequence[int]):
        s, i = int(row[0]), int(row[1])
        # fixed seed per window: resampled measured points are the same in every validation pass
        return self.val_sets[s].sample(i, self.eval_opts, np.random.default_rng([s, i]))

    def train_episodes(self) -> list[Episode]:
        return [e for ws in self.train_sets for e in ws.episodes]

    def val_episodes(self) -> list[Episode]:
        return [e for ws in self.val_sets for e in ws.episodes]

    def summary(self) -> list[dict]:
        return [{"source": s.label, "domain": s.domain, "probability": float(p),
                 "train_episodes": len(tr.episodes), "train_windows": len(tr), "val_episodes": len(va.episodes)}
                for s, p, tr, va in zip(self.sources, self.probs, self.train_sets, self.val_sets)]


def load_source(src: SourceConfig, index: int = 0) -> list[Episode]:
    files = expand_paths(src.path)
    if not files:
        raise ConfigError(f"data.sources[{index}].path {src.path!r} matches no episode files")
    eps = [load_episode(f) for f in files]
    if src.embodiments:
        eps = [e for e in eps if e.embodiment in src.embodiments]
    if src.tasks:
        eps = [e for e in eps if e.task in src.tasks]
    if src.max_episodes > 0:
        eps = eps[:src.max_episodes]
    if not eps:
        raise ConfigError(f"data.sources[{index}] ({src.path!r}): no episode left after the embodiment/task filters "
                          f"{src.embodiments or 'any'} / {src.tasks or 'any'}")
    return eps
