"""The accepted model's parameters over every episode, and the jackknife interval over episodes
(diagnose.estimate), on linear residuals where both have closed forms; no Taichi."""
from dataclasses import dataclass

import numpy as np
import pytest

from crosshand.diagnose.estimate import episode_rows, jackknife, over_all_episodes
from crosshand.diagnose.fit import Parts
from crosshand.diagnose.library import Candidate, Param


@dataclass
class _Episode:
    values: np.ndarray          # [T, M]: the "measurement" a parameter x must match
    n_frames: int

    def points(self, t):
        return np.zeros((self.values.shape[1], 3))


class _LinearEvaluator:
    """Residual of x on episode e: values_e[t] - x at every point of frames 1.. (a linear model
    whose least-squares optimum over a set of episodes is the mean of their values)."""

    def __init__(self, episodes):
        self.replay = type("R", (), {"measurements": episodes})()

    def vectors(self, sets, episodes):
        return [np.concatenate([(self.replay.measurements[e].values[1:] - s["x"]).ravel() for e in episodes])
                for s in sets]


def _candidate():
    return Candidate("x", "physical", "everywhere", (Param("x", "-", -10.0, 10.0, 0.1),), np.array([0.0]),
                     lambda th, v: {"x": float(th[0])})


def _episodes(means, T=4, M=30, seed=5):
    rng = np.random.default_rng(seed)
    return [_Episode(mu + 0.01 * rng.normal(size=(T, M)), T) for mu in means]


def test_jackknife_over_episodes_of_a_linear_model():
    # unit design: the leave-one-out estimates are the means of the other episodes exactly (one
    # Gauss-Newton step is exact for a linear model), and the jackknife se of the mean of n
    # episode means is their s / sqrt(n)
    rng = np.random.default_rng(3)
    n, m = 6, 50
    y = [sl + 0.01 * rng.normal(size=m) for sl in 0.5 + 0.05 * rng.normal(size=n)]
    Y = np.concatenate(y)
    a = float(Y.mean())
    rows = [slice(i * m, (i + 1) * m) for i in range(n)]
    loo, se = jackknife(Y - a, -np.ones((len(Y), 1)), rows, np.array([a]), np.array([-10.0]), np.array([10.0]))
    means = np.array([yy.mean() for yy in y])
    for i in range(n):
        # float rounding of sums of 300 terms of size 0.5: far below 1e-12
        assert loo[i, 0] == pytest.approx(np.delete(means, i).mean(), abs=1e-12)
    assert se[0] == pytest.approx(means.std(ddof=1) / np.sqrt(n), rel=1e-9)
    loo_b, _ = jackknife(Y - a, -np.ones((len(Y), 1)), rows, np.array([a]), np.array([-10.0]), np.array([a]))
    assert np.all(loo_b[:, 0] <= a)                            # a bound holds them


def test_episode_rows_follow_the_residual_vector():
    eps = [_Episode(np.zeros((4, 3)), 4), _Episode(np.zeros((3, 5)), 3)]
    rows = episode_rows(_LinearEvaluator(eps), [1, 0])
    assert rows == [slice(0, 10), slice(10, 19)]               # frames after the first: 2 x 5, then 3 x 3


def test_the_estimate_over_all_episodes_and_its_interval_cover_the_spread():
    # episodes whose own optima spread (0.42 .. 0.66): the calibration episode alone says 0.42;
    # over all of them the estimate is their mean, and the jackknife interval (t_{0.975, 5} s /
    # sqrt(6)) holds it, where an interval from the residual variance (sensor noise 0.01 over 540
    # points) would be 0.001 wide
    from scipy.stats import t

    means = [0.42, 0.58, 0.50, 0.66, 0.55, 0.47]
    eps = _episodes(means)
    ev = _LinearEvaluator(eps)
    est = over_all_episodes(ev, Parts([_candidate()]), np.array([0.0]), range(len(eps)), iterations=3)
    own = np.array([e.values[1:].mean() for e in eps])
    # Levenberg-Marquardt with lambda 1e-2 shrinking by 3 per accepted step: three iterations of
    # a linear problem leave (1e-2 * 3.3e-3 * 1.1e-3)-ish of the distance: far below 1e-6
    assert est.theta[0] == pytest.approx(own.mean(), abs=1e-6)
    half = t.ppf(0.975, 5) * own.std(ddof=1) / np.sqrt(6)
    assert est.interval[1][0] - est.theta[0] == pytest.approx(half, rel=1e-5)
    assert est.interval[0][0] < 0.5 < est.interval[1][0]
    assert est.leave_one_out.shape == (6, 1) and est.episodes == list(range(6))


def test_profile_interval_closed_forms():
    from scipy.stats import chi2

    from crosshand.diagnose.estimate import profile_interval

    q = chi2.ppf(0.95, 1)
    # L = exp(c |x - 0.3| / n_eff): the statistic c |x - 0.3| - q is linear between grid points, so
    # the interpolated crossings are exact: 0.3 -+ q / c
    n_eff, c = 50.0, 40.0
    grid = np.linspace(0.0, 1.2, 13)
    L = 2.0 * np.exp(c * np.abs(grid - 0.3) / n_eff)
    a, b = profile_interval(grid, L, n_eff)
    assert a == pytest.approx(0.3 - q / c, abs=1e-12) and b == pytest.approx(0.3 + q / c, abs=1e-12)
    # a saturating loss (a plateau from 0.7 to the bound, 1.9% lower at 1.2 than at 0.7, the demo's
    # floor friction): the interval runs to the bound
    Ls = np.where(grid < 0.7, 2.0 + 10 * (0.7 - grid), 2.0 - 0.038 * (grid - 0.7) / 0.5)
    a, b = profile_interval(grid, Ls, n_eff)
    assert b == 1.2 and 0.6 < a < 0.7


def test_the_estimate_unites_the_jackknife_with_the_profile():
    means = [0.42, 0.58, 0.50, 0.66, 0.55, 0.47]
    eps = _episodes(means)
    ev = _LinearEvaluator(eps)
    jack = over_all_episodes(ev, Parts([_candidate()]), np.array([0.0]), range(6), iterations=3)
    # with a tiny n_eff the profile is wider than the jackknife: the union is the profile's
    both = over_all_episodes(ev, Parts([_candidate()]), np.array([0.0]), range(6), iterations=3, profiled=[0],
                             n_eff=2.0)
    prof = both.profile["0"]["interval"]
    assert prof[0] < jack.interval[0][0] and prof[1] > jack.interval[1][0]
    assert both.interval[0][0] == prof[0] and both.interval[1][0] == prof[1]
    assert both.theta[0] == pytest.approx(jack.theta[0], abs=1e-9)
