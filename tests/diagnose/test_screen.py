"""The sensitivity screen (attribute.screen_sets, _linear_screen): secants at several probe sizes,
so that an effect whose residual changes direction with its strength (a weak floor friction slows
a slide; a strong one makes the dough stick) is ranked by the secant that describes it; no Taichi.

Residuals on three orthogonal blocks of 20 points, u, w, q. The hidden effect x (a friction, range
[0, 1.2], probe 0.3) moves the prediction along u up to x = 0.05, then along w: g(x) = min(x, 0.05)
/ 0.05 u + max(x - 0.05, 0) / 0.25 w. The measurement is the model plus g(0.02) = 0.4 u. A
competitor y (probe 0.5) moves it along z = u + 0.3 w; the base parameter along q."""
import numpy as np
import pytest

from crosshand.diagnose.attribute import _linear_screen, screen_sets
from crosshand.diagnose.fit import FitResult, Parts
from crosshand.diagnose.library import Candidate, Param

U = np.r_[np.ones(20), np.zeros(40)]
W = np.r_[np.zeros(20), np.ones(20), np.zeros(20)]
Q = np.r_[np.zeros(40), np.ones(20)]
Z = U + 0.3 * W
MEASURED = 0.4 * U


def _g(x):
    return min(x, 0.05) / 0.05 * U + max(x - 0.05, 0.0) / 0.25 * W


def _residual(s):
    return MEASURED - _g(s.get("x", 0.0)) - s.get("y", 0.0) * Z - s.get("b", 0.0) * Q


def _cands():
    x = Candidate("friction", "physical", "near floor", (Param("x", "-", 0.0, 1.2, 0.05, probe=0.3),), np.array([0.0]),
                  lambda th, v: {"x": float(th[0])})
    y = Candidate("other", "physical", "everywhere", (Param("y", "-", 0.0, 1.0, 0.05, probe=0.5),), np.array([0.0]),
                  lambda th, v: {"y": float(th[0])})
    return [x, y]


def _screen(scales):
    base = Candidate("base", "base", "everywhere", (Param("b", "-", -1.0, 1.0, 0.1),), np.array([0.0]),
                     lambda th, v: {"b": float(th[0])})
    r0 = _residual({})
    fit0 = FitResult(Parts([base]), np.array([0.0]), float(np.mean(r0 ** 2)), r0, -Q[:, None], len(r0))
    cands = _cands()
    sets, cols, steps = screen_sets(cands, {"b": 0.0}, scales)
    assert len(sets) == len(steps) == 2 * len(scales)
    J = np.stack([_residual(s) - r0 for s in sets], axis=1) / steps
    return _linear_screen(fit0, J, cols, {c.name: c for c in cands}, fit0.theta, fit0.parts)


def test_the_probe_sizes_of_the_screen():
    sets, cols, steps = screen_sets(_cands(), {"b": 0.5}, (1 / 16, 0.25, 1.0))
    assert steps == pytest.approx([0.3 / 16, 0.075, 0.3, 0.5 / 16, 0.125, 0.5], rel=1e-15)
    assert cols[("friction", 0.25)] == [1] and cols[("other", 1.0)] == [5]
    assert all(s["b"] == 0.5 for s in sets) and sets[2]["x"] == 0.3 and "y" not in sets[2]


def test_a_weak_effect_is_ranked_by_its_small_secant():
    predicted, steps, share = _screen((1 / 16, 0.25, 1.0))
    # the 1/16 probe (0.01875) lies on the linear start: the fit is exact, d = 0.02 (float rounding of
    # sums of 60 terms of size 1: far below 1e-12)
    assert share["friction"] == 1 / 16
    assert predicted["friction"] == pytest.approx(0.0, abs=1e-20)
    assert steps["friction"][0] == pytest.approx(0.02, abs=1e-12)
    # the competitor: 0.4 u projected on z = u + 0.3 w leaves (0.4 - c) u - 0.3 c w, c = 0.4 / 1.09
    c = 0.4 / 1.09
    other = ((0.4 - c) ** 2 + (0.3 * c) ** 2) * 20 / 60        # the mean over the 60 points
    assert predicted["other"] == pytest.approx(other, rel=1e-9)
    assert min(predicted, key=predicted.get) == "friction"


def test_one_secant_sized_for_a_strong_effect_ranks_the_wrong_candidate():
    # the single probe 0.3 sees u + w: 0.4 u projected on it leaves 0.2 u - 0.2 w, loss 1.6 / 60,
    # worse than the competitor's 0.0044: the screen this replaces shortlisted the wrong effect
    predicted, _, share = _screen((1.0,))
    assert predicted["friction"] == pytest.approx(1.6 / 60, rel=1e-9)
    assert min(predicted, key=predicted.get) == "other"
