"""Sampling-based search: the cross-entropy method (CEM) and MPPI, over a box and over primitive plans.

Both keep a sampling distribution, draw `samples` candidates per iteration, score them, and refit
the distribution to weighted candidates; they differ only in the weights:
    CEM    w_s = 1 / E for the E = ceil(elite_fraction S) lowest costs, 0 otherwise
    MPPI   w_s = exp(-(c_s - c_min) / lambda) / Z,  lambda = temperature * (std(c) + tiny)
           (the temperature in units of the batch's cost spread, so one value fits every cost scale)
Refit, with momentum m (new = (1 - m) fit + m old):
    mean = sum_s w_s u_s,  std = sqrt(sum_s w_s (u_s - mean)^2), floored at min_std.
Over primitive plans (`PlanSearch`) the distribution is, per plan step h, a categorical over the
primitives (p_hk = sum of the weights of the candidates choosing k, floored at prob_floor and
renormalised) and one diagonal Gaussian per (h, k) over the unit cube of k's parameters, refitted
from the candidates that chose k. Samples are clipped to the unit cube, so they never leave the
bounds (see motion.py). The best candidate seen in any iteration is returned.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from crosshand.core.errors import ConfigError

METHODS = ("cem", "mppi")


@dataclass
class CEMConfig:
    method: str = "cem"            # cem | mppi
    samples: int = 300             # candidates per iteration
    iterations: int = 10
    elite_fraction: float = 0.1    # CEM: share of candidates the refit uses
    temperature: float = 0.5       # MPPI: lambda in units of the cost spread of the batch
    init_std: float = 0.3          # initial std in the unit cube
    min_std: float = 0.02          # floor of the std (keeps exploring)
    momentum: float = 0.1          # weight of the old distribution in the refit
    prob_floor: float = 0.05       # floor of each primitive's probability (before renormalising)
    seed: int = 0

    def validate(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"planner.method {self.method!r}: choose one of {', '.join(METHODS)}")
        if self.samples < 2 or self.iterations < 1:
            raise ConfigError(f"planner: samples >= 2 and iterations >= 1 needed, got {self.samples}, {self.iterations}")
        if not 0 < self.elite_fraction <= 1 or not self.temperature > 0:
            raise ConfigError("planner: elite_fraction must lie in (0, 1] and temperature be > 0")
        if not (self.init_std > 0 and 0 <= self.min_std and 0 <= self.momentum < 1 and 0 <= self.prob_floor < 1):
            raise ConfigError("planner: init_std > 0, min_std >= 0, momentum and prob_floor in [0, 1) needed")


def sample_weights(costs: np.ndarray, cfg: CEMConfig) -> np.ndarray:
    """[S] non-negative weights summing to 1 (module doc). Non-finite costs get weight 0."""
    c = np.where(np.isfinite(costs), costs, np.inf)
    w = np.zeros(len(c))
    finite = np.isfinite(c)
    if not finite.any():
        return np.full(len(c), 1.0 / len(c))
    if cfg.method == "cem":
        n_elite = max(1, int(math.ceil(cfg.elite_fraction * len(c))))
        n_elite = min(n_elite, int(finite.sum()))
        w[np.argsort(c, kind="stable")[:n_elite]] = 1.0 / n_elite
        return w
    spread = float(np.std(c[finite])) + 1e-12
    lam = cfg.temperature * spread
    w[finite] = np.exp(-(c[finite] - c[finite].min()) / lam)
    return w / w.sum()


def _refit(u: np.ndarray, w: np.ndarray, mean: np.ndarray, std: np.ndarray, cfg: CEMConfig) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean / std of u [S, D] (weights [S], sum > 0), with momentum and the std floor."""
    W = w.sum()
    m = (w[:, None] * u).sum(0) / W
    s = np.sqrt((w[:, None] * (u - m) ** 2).sum(0) / W)
    mean = (1 - cfg.momentum) * m + cfg.momentum * mean
    std = np.maximum((1 - cfg.momentum) * s + cfg.momentum * std, cfg.min_std)
    return mean, std


@dataclass
class SearchResult:
    x: np.ndarray                 # the best candidate (box: [D]; plans: see PlanSearch)
    cost: float
    history: list[float]          # best cost after each iteration
    choice: Optional[np.ndarray] = None  # plans: [H] primitive indices
    evaluations: int = 0


def minimize_box(f: Callable[[np.ndarray], np.ndarray], low: np.ndarray, high: np.ndarray, cfg: CEMConfig) -> SearchResult:
    """min f(x) over the box low <= x <= high; f maps [S, D] to [S]. Search in the unit cube."""
    cfg.validate()
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    rng = np.random.default_rng(cfg.seed)
    D = len(low)
    mean, std = np.full(D, 0.5), np.full(D, cfg.init_std)
    best_x, best_c, hist = None, np.inf, []
    for _ in range(cfg.iterations):
        u = np.clip(mean + std * rng.standard_normal((cfg.samples, D)), 0.0, 1.0)
        x = low + u * (high - low)
        c = np.asarray(f(x), np.float64)
        i = int(np.nanargmin(np.where(np.isfinite(c), c, np.inf)))
        if c[i] < best_c:
            best_c, best_x = float(c[i]), x[i].copy()
        mean, std = _refit(u, sample_weights(c, cfg), mean, std, cfg)
        hist.append(best_c)
    return SearchResult(x=best_x, cost=best_c, history=hist, evaluations=cfg.samples * cfg.iterations)


class PlanSearch:
    """CEM / MPPI over H-step primitive plans of an ActionSpace (module doc).

    `search(evaluate)` with evaluate(choice [S, H] int, u [S, H, P]) -> costs [S]. The distribution
    persists between calls: `shift()` moves it one plan step ahead for a warm-started replan."""

    def __init__(self, n_primitives: int, horizon: int, param_dim: int, cfg: CEMConfig,
                 active: Optional[np.ndarray] = None):
        cfg.validate()
        self.K, self.H, self.P, self.cfg = n_primitives, horizon, param_dim, cfg
        self.active = np.ones((self.K, self.P), bool) if active is None else np.asarray(active, bool)
        self.rng = np.random.default_rng(cfg.seed)
        self.reset()

    def reset(self) -> None:
        self.probs = np.full((self.H, self.K), 1.0 / self.K)
        self.mean = np.full((self.H, self.K, self.P), 0.5)
        self.std = np.full((self.H, self.K, self.P), self.cfg.init_std)

    def shift(self) -> None:
        """Drop the executed first step, start the last one afresh."""
        for a, fresh in ((self.probs, 1.0 / self.K), (self.mean, 0.5), (self.std, self.cfg.init_std)):
            a[:-1] = a[1:].copy()
            a[-1] = fresh

    def sample(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n candidates: choice [n, H], u [n, H, P] in the unit cube."""
        choice = np.stack([self.rng.choice(self.K, size=n, p=self.probs[h]) for h in range(self.H)], 1)
        h_idx = np.arange(self.H)[None]
        mean, std = self.mean[h_idx, choice], self.std[h_idx, choice]  # [n, H, P]
        u = np.clip(mean + std * self.rng.standard_normal(mean.shape), 0.0, 1.0)
        return choice, np.where(self.active[choice], u, 0.5)

    def update(self, choice: np.ndarray, u: np.ndarray, costs: np.ndarray) -> None:
        cfg = self.cfg
        w = sample_weights(np.asarray(costs, np.float64), cfg)
        for h in range(self.H):
            mass = np.array([w[choice[:, h] == k].sum() for k in range(self.K)])
            p = np.maximum(mass / max(mass.sum(), 1e-300), cfg.prob_floor)
            p = (1 - cfg.momentum) * p / p.sum() + cfg.momentum * self.probs[h]
            self.probs[h] = p / p.sum()
            for k in range(self.K):
                m = choice[:, h] == k
                if w[m].sum() > 0:
                    self.mean[h, k], self.std[h, k] = _refit(u[m, h], w[m], self.mean[h, k], self.std[h, k], cfg)

    def search(self, evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
               on_iteration: Optional[Callable[[int, float], None]] = None) -> SearchResult:
        best: Optional[tuple[float, np.ndarray, np.ndarray]] = None
        hist = []
        for it in range(self.cfg.iterations):
            choice, u = self.sample(self.cfg.samples)
            c = np.asarray(evaluate(choice, u), np.float64)
            i = int(np.argmin(np.where(np.isfinite(c), c, np.inf)))
            if best is None or c[i] < best[0]:
                best = (float(c[i]), choice[i].copy(), u[i].copy())
            self.update(choice, u, c)
            hist.append(best[0])
            if on_iteration is not None:
                on_iteration(it, best[0])
        assert best is not None
        return SearchResult(x=best[2], cost=best[0], history=hist, choice=best[1],
                            evaluations=self.cfg.samples * self.cfg.iterations)
