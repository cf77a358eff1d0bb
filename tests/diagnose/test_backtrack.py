"""A fit whose first Gauss-Newton step overshoots (fit.backtrack_refused, the bootstrap's refits):
on r(x) = w cbrt(x - a) the Gauss-Newton step from u = x - a is -3u (r / r' = 3u), so it lands at
-2u, where |r| is 2^(1/3) times larger; gauss_newton's retry with 4x a damping of ~1% of J^T J's
scale is the same step, so two iterations refuse both and return the start (session 14's three
refused refits had this signature). No simulation."""
import numpy as np
import pytest

from crosshand.diagnose.bootstrap import refused_refits
from crosshand.diagnose.fit import (BACKTRACK_FRACTIONS, Parts, backtrack_refused, gauss_newton,
                                    refused_every_step)
from crosshand.diagnose.library import Candidate, Param

A = 0.7                                  # the minimum
W = np.linspace(0.5, 1.5, 40)            # the residual's weights per point
H = 1e-4                                 # the forward-difference step (small against u = 0.1)


class _CubeRoot:
    def __init__(self):
        self.calls = 0

    def _r(self, s):
        return W * np.cbrt(s["x"] - A)

    def vectors(self, sets, episodes):
        self.calls += 1
        return [self._r(s) for s in sets]

    def vectors_pairs(self, pairs):
        self.calls += 1
        return [self._r(s) for s, _ in pairs]


def _parts():
    return Parts([Candidate("x", "physical", "everywhere", (Param("x", "-", -5.0, 5.0, H),), np.zeros(1),
                            lambda th, v: {"x": float(th[0])})])


def _loss(x):
    return float(np.mean((W * np.cbrt(x - A)) ** 2))


def test_the_full_step_overshoots_and_gauss_newton_alone_returns_its_start():
    start = np.array([A + 0.1])
    fit = gauss_newton(_CubeRoot(), [_parts()], [start], [0], iterations=2)[0]
    assert refused_every_step(fit) and np.array_equal(fit.theta, start)
    # the first step: u -> about -2u (the secant over H = 1e-3 u is the derivative to 0.1%)
    assert fit.trials[1][0] - A == pytest.approx(-2 * 0.1, rel=2e-2)
    assert refused_refits([fit.history]) != []


def test_a_shorter_step_along_the_refused_one_is_taken():
    ev = _CubeRoot()
    start = np.array([A + 0.1])
    fit = gauss_newton(ev, [_parts()], [start], [0], iterations=2)[0]
    calls = ev.calls
    (bt,), (rec,) = backtrack_refused(ev, [fit], [0])
    assert ev.calls == calls + 1                       # every try in one batched solve
    d = fit.trials[1] - start
    # from u: 1/2 of the step -> about -0.5u, 1/4 -> +0.25u (the best: |u| smallest), 1/8 -> 0.63u;
    # lambda 1 halves the step (-0.5u), lambda 10 shortens it to 3/11 (0.73u)
    assert rec["taken"] == "0.25 of the first step"
    assert bt.theta[0] == start[0] + 0.25 * d[0]       # the same float operations: exact
    assert bt.loss == pytest.approx(_loss(bt.theta[0]), rel=1e-12) and bt.loss < 0.5 * fit.loss
    assert bt.history == fit.history + [bt.loss] and not refused_every_step(bt)
    assert refused_refits([bt.history]) == []          # the bootstrap keeps it
    assert len(rec["losses"]) == len(BACKTRACK_FRACTIONS) + 2 and min(rec["losses"]) == bt.loss


def test_a_fit_that_moved_is_left_alone_and_one_at_its_optimum_stays_there():
    ev = _CubeRoot()
    moved = gauss_newton(ev, [_parts()], [np.array([A + 0.1])], [0], iterations=2,
                         lam0=20.0)[0]               # heavily damped: short steps that lower the loss
    assert not refused_every_step(moved)
    at_min = gauss_newton(ev, [_parts()], [np.array([A])], [0], iterations=2)[0]   # r = 0: nothing is lower
    assert refused_every_step(at_min)
    calls = ev.calls
    out, recs = backtrack_refused(ev, [moved, at_min], [], episode_sets=[[0], [1]])
    assert ev.calls == calls + 1 and out[0] is moved and out[1] is at_min
    assert [r["fit"] for r in recs] == [1] and recs[0]["taken"] is None
    with pytest.raises(ValueError, match="2 episode sets for 1 fits"):
        backtrack_refused(ev, [moved], [], episode_sets=[[0], [1]])
    # nothing refused: no solve at all
    assert backtrack_refused(ev, [moved], [0]) == ([moved], []) and ev.calls == calls + 1
