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

The jackknife holds the spread between episodes, not a flat loss: an effect that saturates (floor
friction once the dough sticks; measured on the demo's data the all-episode loss changes 1.9%
from mu 0.7 to 1.2) has every episode agree on a point of a plateau. So each parameter of an
accepted effect also gets a profile over its bounds (the others held at the estimate; one batched
solve) and the likelihood-ratio interval on the effective sample size: the values where
n_eff ln(L / L_min) <= chi2_{0.95, 1} (3.84). The reported interval is the union of the two.

A parameter at a bound of its range (stats.at_bound: the jackknife interval reaches the bound, or
the value lies on it to float rounding) gets the profile's verdict (bound_verdict): a plateau (the
loss flat up to the bound: a one-sided interval, the value a lower or upper bound), a loss still
falling at the bound (the bound, not the data, decided the value), or a minimum inside. The
diagnosis's identifiability gate uses the same verdict on the calibration episodes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crosshand.diagnose.evaluate import Evaluator
from crosshand.diagnose.fit import FitResult, Parts, gauss_newton, perturbed
from crosshand.diagnose.stats import at_bound


@dataclass
class Estimate:
    parts: Parts
    theta: np.ndarray              # over all episodes
    interval: tuple[np.ndarray, np.ndarray]
    se: np.ndarray                 # jackknife standard error
    leave_one_out: np.ndarray      # [n_episodes, p]
    episodes: list[int]
    loss: float
    profile: dict[str, Any] | None = None    # per profiled parameter index: grid, losses, interval
    correlation: np.ndarray | None = None    # of theta, from the Gauss-Newton information J^T J at the
                                             # estimate (the collinearity arm of identifiability)
    bias_correction: dict[str, Any] | None = None  # diagnose.bootstrap's record where theta and the
                                                   # interval were bias-corrected (None: as fitted)

    def to_json(self) -> dict[str, Any]:
        return {"theta": self.theta.tolist(), "interval": [self.interval[0].tolist(), self.interval[1].tolist()],
                "se": self.se.tolist(), "leave_one_out": self.leave_one_out.tolist(), "episodes": self.episodes,
                "loss": self.loss, "profile": self.profile,
                "correlation": None if self.correlation is None else self.correlation.tolist(),
                "method": "all episodes; jackknife over episodes (t_{0.975, n-1}) united with a profile "
                          "likelihood-ratio interval on n_eff" + (
                              "; bias-corrected by a parametric bootstrap (bias_correction)"
                              if (self.bias_correction or {}).get("theta_uncorrected") else ""),
                "bias_correction": self.bias_correction}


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


def profile_interval(grid: np.ndarray, losses: np.ndarray, n_eff: float, level: float = 0.95) -> tuple[float, float]:
    """Likelihood-ratio interval of a 1-D profile: where n_eff ln(L / L_min) <= chi2_{level, 1},
    the crossings interpolated linearly between grid points (a grid end that passes is an end)."""
    from scipy.stats import chi2

    order = np.argsort(grid)
    g, L = np.asarray(grid, float)[order], np.asarray(losses, float)[order]
    stat = n_eff * np.log(np.maximum(L, 1e-300) / max(L.min(), 1e-300)) - chi2.ppf(level, 1)
    k = int(np.argmin(stat))
    a = k
    while a > 0 and stat[a - 1] <= 0:
        a -= 1
    b = k
    while b < len(g) - 1 and stat[b + 1] <= 0:
        b += 1

    def cross(i: int, j: int) -> float:      # stat[i] <= 0 < stat[j]
        return float(g[i] + (g[j] - g[i]) * (-stat[i]) / (stat[j] - stat[i]))

    return (cross(a, a - 1) if a > 0 else float(g[0])), (cross(b, b + 1) if b < len(g) - 1 else float(g[-1]))


def _interp(grid: np.ndarray, losses: np.ndarray, v: float) -> float:
    order = np.argsort(grid)
    return float(np.interp(v, np.asarray(grid, float)[order], np.asarray(losses, float)[order]))


def bound_verdict(grid: np.ndarray, losses: np.ndarray, value: float, lo: float, hi: float, n_eff: float,
                  share: float = 0.125, level: float = 0.95) -> dict[str, Any]:
    """What a fit at `value`, at a bound of [lo, hi] (the nearer one: the bound below), means,
    from the profile loss over the parameter's range.

    * "past bound": the loss still falls significantly over the last `share` of the range before
      the bound, n_eff ln(L(bound - w) / L(bound)) > chi2_{level,1} (w = share x (hi - lo)): the data
      want a value beyond it, so the bound, not the data, decides the fit (an effect that wants more
      than its plausible range is most likely absorbing another misfit). For a loss convex beyond
      the bound, L(bound) - L(bound - w) also bounds what extending the range by w could gain, so
      a fall that is not significant over the last stretch is not one past it either.
    * "interior minimum": the profile's minimum lies inside and the bound is outside its
      likelihood-ratio interval (n_eff ln(L(bound) / L_min) > chi2): the fit is not at the optimum.
    * "plateau": neither: the loss is flat up to the bound, the data determine a one-sided interval
      (profile_interval's, from the value where the loss has risen by chi2 to the bound) and the
      value is a lower bound (at hi) or an upper bound (at lo): a saturating effect such as floor
      friction once the dough sticks (the demo: 28.9 -> 11.3 from mu 0 to 0.7, 11.1 at 1.2).
    """
    from scipy.stats import chi2

    g, L = np.asarray(grid, float), np.asarray(losses, float)
    upper = hi - value <= value - lo
    bound = hi if upper else lo
    inside = bound - share * (hi - lo) if upper else bound + share * (hi - lo)
    l_bound, l_inside = _interp(g, L, bound), _interp(g, L, inside)
    l_min = float(min(L.min(), l_bound))
    threshold = float(chi2.ppf(level, 1))
    slope_lr = float(n_eff * np.log(max(l_inside, 1e-300) / max(l_bound, 1e-300)))
    bound_lr = float(n_eff * np.log(max(l_bound, 1e-300) / max(l_min, 1e-300)))
    a, b = profile_interval(g, L, n_eff, level)
    if slope_lr > threshold:
        verdict = "past bound"
    elif bound_lr > threshold:
        verdict = "interior minimum"
    else:
        verdict = "plateau"
    return {"verdict": verdict, "bound": float(bound), "side": "upper" if upper else "lower",
            "slope_likelihood_ratio": slope_lr, "bound_likelihood_ratio": bound_lr, "threshold": threshold,
            "stretch": [float(min(inside, bound)), float(max(inside, bound))], "interval": [a, b],
            "one_sided": (("lower bound" if upper else "upper bound") if verdict == "plateau" else None)}


def profile_losses(ev: Evaluator, parts: Parts, theta: np.ndarray, indices: Sequence[int], episodes: Sequence[int],
                   points: int = 9) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per parameter index j in `indices`: (grid, mean squared residual) with theta_j at `points`
    values across its bounds and at theta_j itself, every other parameter held at theta; one
    batched solve for all (the profile of the loss, not re-optimised over the others)."""
    lo, hi = parts.bounds()
    theta = np.asarray(theta, float)
    grids = {j: np.unique(np.concatenate([np.linspace(lo[j], hi[j], points), [theta[j]]])) for j in indices}
    sets, where = [], []
    for j, g in grids.items():
        for v in g:
            th = theta.copy()
            th[j] = v
            sets.append(parts.overrides(th))
            where.append(j)
    losses = [float(np.mean(v ** 2)) for v in ev.vectors(sets, episodes)] if sets else []
    return {j: (g, np.array([x for x, w in zip(losses, where) if w == j])) for j, g in grids.items()}


def over_all_episodes(ev: Evaluator, parts: Parts, start: np.ndarray, episodes: Sequence[int],
                      iterations: int = 4, profiled: Sequence[int] = (), n_eff: float | None = None,
                      points: int = 9) -> Estimate:
    """Refit `parts` from `start` on every episode, then the jackknife interval at the optimum
    (one more batched solve for the Jacobian there) and, for the parameter indices `profiled`
    (with n_eff, the effective sample size of all episodes), the profile interval: `points`
    values across each one's bounds, one batched solve for all."""
    from scipy.stats import t

    episodes = list(episodes)
    fit: FitResult = gauss_newton(ev, [parts], [np.asarray(start, float)], episodes, iterations)[0]
    sets, hs = perturbed(parts, fit.theta)
    vecs = ev.vectors([parts.overrides(th) for th in sets], episodes)
    r = vecs[0]
    J = np.stack([(vecs[1 + j] - r) / hs[j] for j in range(len(hs))], axis=1)
    lo, hi = parts.bounds()
    loo, se = jackknife(r, J, episode_rows(ev, episodes), fit.theta, lo, hi)
    n = len(episodes)
    q = float(t.ppf(0.975, n - 1)) if n > 1 else float("inf")
    lo_i, hi_i = fit.theta - q * se, fit.theta + q * se
    prof = None
    if profiled and n_eff:
        prof = {}
        for j, (g, L) in profile_losses(ev, parts, fit.theta, profiled, episodes, points).items():
            a, b = profile_interval(g, L, n_eff)
            prof[str(j)] = {"grid": g.tolist(), "losses": L.tolist(), "interval": [a, b], "n_eff": float(n_eff)}
            if at_bound(fit.theta[j], lo[j], hi[j], q * se[j])[()]:
                # at a bound (its jackknife interval reaches it, or on it to rounding: stats.at_bound):
                # a plateau makes the interval one-sided (the value is a lower or upper bound); a loss
                # still falling there is reported as such (the bound decided it)
                prof[str(j)]["bound"] = bound_verdict(g, L, float(fit.theta[j]), lo[j], hi[j], n_eff)
            lo_i[j], hi_i[j] = min(lo_i[j], a), max(hi_i[j], b)
    return Estimate(parts, fit.theta.copy(), (lo_i, hi_i), se, loo, episodes, float(np.mean(r ** 2)), prof,
                    information_correlation(J))


def information_correlation(J: np.ndarray) -> np.ndarray:
    """Correlation matrix of the Gauss-Newton covariance (J^T J)^-1 (its scale, the residual
    variance and n / n_eff, cancels); a parameter the residual does not see gets 0."""
    cov = np.linalg.pinv(J.T @ J, rcond=1e-10)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    outer = np.outer(sd, sd)
    return np.where(outer > 0, cov / np.where(outer > 0, outer, 1.0), 0.0)
