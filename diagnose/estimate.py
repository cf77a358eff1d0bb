"""The accepted model's parameters over every episode, with an interval from their spread.

The decision needs a calibration split (the held-out gain must be earned on episodes the fit did
not see), but once it is made the split has done its work: the parameters of the accepted model
(base + accepted effects) are refitted on all episodes, calibration and held-out together.
Measured on the benchmark's floor friction: the calibration split holds one push-slide, and that
one episode's optimum is not the truth (mu 0.525 or, iterated further, 0.669 for 0.558); the
presses do not see the floor at all.

The interval is a jackknife over episodes (leave one out, Quenouille-Tukey): the Gauss-Newton
interval from the residual variance assumes that the episodes agree up to the sensor noise, which
they do not (each has its own fill error, its own contact), and did not hold the truth. With
theta_(-e) the estimate without episode e (one Gauss-Newton step from the all-episode optimum on
the other episodes' rows: the linearised refit), se^2 = (n - 1) / n sum_e (theta_(-e) - mean)^2,
and the interval is theta +- t_{0.975, n-1} se.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crosshand.diagnose.evaluate import Evaluator
from crosshand.diagnose.fit import FitResult, Parts, _perturbed, gauss_newton


@dataclass
class Estimate:
    parts: Parts
    theta: np.ndarray              # over all episodes
    interval: tuple[np.ndarray, np.ndarray]
    se: np.ndarray                 # jackknife standard error
    leave_one_out: np.ndarray      # [n_episodes, p]
    episodes: list[int]
    loss: float

    def to_json(self) -> dict[str, Any]:
        return {"theta": self.theta.tolist(), "interval": [self.interval[0].tolist(), self.interval[1].tolist()],
                "se": self.se.tolist(), "leave_one_out": self.leave_one_out.tolist(), "episodes": self.episodes,
                "loss": self.loss, "method": "all episodes; jackknife over episodes (t_{0.975, n-1})"}


def episode_rows(ev: Evaluator, episodes: Sequence[int]) -> list[slice]:
    """The rows of each episode in a residual vector of `episodes` (Evaluator.vector's order:
    every measured point of every frame after the first)."""
    out, a = [], 0
    for e in episodes:
        m = ev.replay.measurements[e]
        n = int(sum(len(m.points(t)) for t in range(1, m.n_frames)))
        out.append(slice(a, a + n))
        a += n
    return out


def jackknife(r: np.ndarray, J: np.ndarray, rows: Sequence[slice], theta: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(leave-one-out estimates [n, p], jackknife se [p]) from the residual r and Jacobian J at the
    all-episode optimum: theta_(-e) = theta + argmin |r_(-e) + J_(-e) d|^2, clipped to the bounds.
    A direction no remaining episode sees (a column of zeros) stays where it was."""
    n = len(rows)
    keep_all = np.ones(len(r), bool)
    loo = []
    for s in rows:
        keep = keep_all.copy()
        keep[s] = False
        d, *_ = np.linalg.lstsq(J[keep], -r[keep], rcond=1e-10)
        loo.append(np.clip(theta + d, lo, hi))
    loo = np.array(loo)
    se = np.sqrt((n - 1) / n * np.sum((loo - loo.mean(axis=0)) ** 2, axis=0)) if n > 1 else np.full(len(theta), np.inf)
    return loo, se


def over_all_episodes(ev: Evaluator, parts: Parts, start: np.ndarray, episodes: Sequence[int],
                      iterations: int = 2) -> Estimate:
    """Refit `parts` from `start` on every episode, then the jackknife interval at the optimum
    (one more batched solve for the Jacobian there)."""
    from scipy.stats import t

    episodes = list(episodes)
    fit: FitResult = gauss_newton(ev, [parts], [np.asarray(start, float)], episodes, iterations)[0]
    sets, hs = _perturbed(parts, fit.theta)
    vecs = ev.vectors([parts.overrides(th) for th in sets], episodes)
    r = vecs[0]
    J = np.stack([(vecs[1 + j] - r) / hs[j] for j in range(len(hs))], axis=1)
    lo, hi = parts.bounds()
    loo, se = jackknife(r, J, episode_rows(ev, episodes), fit.theta, lo, hi)
    n = len(episodes)
    q = float(t.ppf(0.975, n - 1)) if n > 1 else float("inf")
    return Estimate(parts, fit.theta.copy(), (fit.theta - q * se, fit.theta + q * se), se, loo, episodes,
                    float(np.mean(r ** 2)))
