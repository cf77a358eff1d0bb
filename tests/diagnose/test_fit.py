"""The fitters on a residual with a known minimum (no simulation): Gauss-Newton and CMA-ES."""
import numpy as np
import pytest

from crosshand.diagnose.fit import Parts, cma_es, gauss_newton
from crosshand.diagnose.library import Candidate, Param

TRUE = np.array([0.3, -1.2])


class _Quadratic:
    """Residual r(theta) = A (theta - TRUE) + a fixed noise vector: least squares minimum known."""

    def __init__(self):
        rng = np.random.default_rng(0)
        self.A = rng.normal(size=(200, 2))
        self.noise = 0.01 * rng.normal(size=200)
        self.runs = 0
        self.scene_frames = 0

    def vectors(self, sets, episodes):
        self.runs += 1
        return [self.A @ (np.array([s["a"], s["b"]]) - TRUE) + self.noise for s in sets]

    def minimum(self):
        return TRUE - np.linalg.lstsq(self.A, self.noise, rcond=None)[0]


def _parts():
    c = Candidate("ab", "physical", "everywhere", (Param("a", "-", -5, 5, 0.1), Param("b", "-", -5, 5, 0.1)),
                  np.zeros(2), lambda th, v: {"a": float(th[0]), "b": float(th[1])})
    return Parts([c])


def test_gauss_newton_reaches_the_least_squares_minimum():
    ev = _Quadratic()
    fit = gauss_newton(ev, [_parts()], [np.zeros(2)], [0], iterations=3)[0]
    # a linear residual: forward differences are exact up to float64 rounding, one undamped step
    # lands on the minimum; the Levenberg damping (lambda ~ 1e-2 shrinking by 3 per accepted step)
    # leaves a shrinking remainder after 3 steps, well under 1e-4
    assert np.allclose(fit.theta, ev.minimum(), atol=1e-4)
    assert fit.history[0] > fit.history[-1]
    # the covariance is s^2 (J^T J)^-1 with J = A, inflated by n / n_eff
    s2 = float(fit.r @ fit.r) / (len(fit.r) - 2)
    assert np.allclose(fit.covariance(len(fit.r)), s2 * np.linalg.inv(ev.A.T @ ev.A), rtol=1e-6)
    assert np.allclose(fit.covariance(len(fit.r) / 4), 4 * fit.covariance(len(fit.r)), rtol=1e-9)


def test_gauss_newton_respects_the_bounds():
    ev = _Quadratic()
    c = Candidate("ab", "physical", "everywhere", (Param("a", "-", 0.5, 5, 0.1), Param("b", "-", -5, 5, 0.1)),
                  np.zeros(2), lambda th, v: {"a": float(th[0]), "b": float(th[1])})
    fit = gauss_newton(ev, [Parts([c])], [np.array([1.0, 0.0])], [0], iterations=4)[0]
    assert fit.theta[0] == pytest.approx(0.5, abs=1e-9)    # the minimum lies below the bound


def test_cma_es_finds_the_minimum():
    pytest.importorskip("cma")
    ev = _Quadratic()
    fit = cma_es(ev, _parts(), np.zeros(2), [0], generations=40, popsize=12, seed=3)
    assert np.allclose(fit.theta, ev.minimum(), atol=0.02)
    assert fit.J.shape == (200, 2)
