"""Where a candidate's fit starts (attribute.line_search_starts): on a residual that saturates, as
floor friction does once the dough sticks, the start is on the plateau's near edge, not the
steep part a Gauss-Newton step from the off value follows, nor the bound; no Taichi."""
import numpy as np
import pytest

from crosshand.diagnose.attribute import LINE_SEARCH, line_search_starts
from crosshand.diagnose.fit import FitResult, Parts
from crosshand.diagnose.library import Candidate, Param

X0 = 0.1     # the saturation scale: the residual is 1 - exp(-x / X0) away from the measurement


class _SaturatingEvaluator:
    """Residual of a parameter set: target - (1 - exp(-x / X0)) at 40 points, target = 1 (the
    plateau: any x >> X0 fits, as any mu above sticking does)."""

    def __init__(self):
        self.calls = 0

    def vectors(self, sets, episodes):
        self.calls += 1
        return [np.full(40, 1.0 - (1.0 - np.exp(-s.get("x", 0.0) / X0))) for s in sets]


def _base():
    return Candidate("base", "base", "everywhere", (Param("b", "-", -1.0, 1.0, 0.1),), np.array([0.0]),
                     lambda th, v: {"b": float(th[0])})


def _cand(hi=1.2):
    return Candidate("x", "physical", "everywhere", (Param("x", "-", 0.0, hi, 0.05),), np.array([0.0]),
                     lambda th, v: {"x": float(th[0])})


def _fit0():
    r = np.ones(40)
    return FitResult(Parts([_base()]), np.array([0.0]), 1.0, r, np.zeros((40, 1)), 40)


def test_a_saturating_effect_starts_on_its_plateau():
    ev = _SaturatingEvaluator()
    d = 0.05          # the screen's linearised step: a tangent on the steep start
    starts, notes = line_search_starts(ev, _fit0(), Parts([_base()]), [_cand()], {"x": np.array([d])}, [0])
    assert ev.calls == 1                                         # every point of the line: one batched solve
    line = [t[0] for t in notes[0]["line"]]
    assert line == pytest.approx([m * d for m in LINE_SEARCH if m * d <= 1.2])
    # losses along the line: exp(-2 x / X0); the best is the far end 0.4 (3e-4); within 2% of the
    # improvement of it are 0.4 and 0.2 (0.018): the nearer one
    assert starts[0][0] == 0.0 and starts[0][1] == pytest.approx(0.2)
    # a Gauss-Newton step from off would stop at the tangent's 0.05 (loss 0.37), 20x worse
    assert np.exp(-2 * 0.05 / X0) > 20 * np.exp(-2 * 0.2 / X0)


def test_the_line_is_clipped_to_the_bounds_and_off_stays_when_nothing_helps():
    ev = _SaturatingEvaluator()
    starts, notes = line_search_starts(ev, _fit0(), Parts([_base()]), [_cand(hi=0.3)], {"x": np.array([0.1])}, [0])
    assert max(t[0] for t in notes[0]["line"]) == pytest.approx(0.3)       # 0.4 .. 0.8 clipped: one point
    assert len(notes[0]["line"]) == 5                                       # 0.025 .. 0.2, then 0.3 once
    # no step from the screen: the fit starts at the off value
    starts, notes = line_search_starts(ev, _fit0(), Parts([_base()]), [_cand()], {"x": np.array([0.0])}, [0])
    assert starts[0][1] == 0.0 and notes[0]["line"] == []


class _TradingEvaluator:
    """An effect that trades with the base parameter (hardening with the yield stress): block A's
    prediction is b + 3 x (measured 0), block B's is x (measured 1); 20 points each. The current
    fit b = 0 leaves loss 0.5; the joint optimum is x = 1, b = -3 (loss 0)."""

    def vectors(self, sets, episodes):
        return [np.r_[np.full(20, -(s["b"] + 3 * s.get("x", 0.0))), np.full(20, 1.0 - s.get("x", 0.0))] for s in sets]


def test_the_line_moves_the_base_along_with_an_effect_that_trades_with_it():
    ev = _TradingEvaluator()
    r0 = ev.vectors([{"b": 0.0}], [0])[0]
    fit0 = FitResult(Parts([_base_wide()]), np.array([0.0]), float(np.mean(r0 ** 2)), r0, -np.r_[np.ones(20), np.zeros(20)][:, None], 40)
    cand = _cand(hi=10.0)
    # the screen's step: x by 1 and b by -3 (the bounded least-squares fit with the base column)
    starts, notes = line_search_starts(ev, fit0, fit0.parts, [cand], {"x": np.array([1.0])}, [0],
                                       base_steps={"x": np.array([-3.0])})
    # along it the loss is (1 - s)^2 / 2: exactly 0 at s = 1, where the fit starts, the base moved too
    assert starts[0] == pytest.approx([-3.0, 1.0], abs=1e-12) and notes[0]["best_loss"] == 0.0
    assert notes[0]["line_current"][2] == pytest.approx([-3.0])
    # with the base held the loss along the same line is (9 s^2 + (1 - s)^2) / 2, above the current
    # 0.5 at every s of LINE_SEARCH: the fit would start at off and the screen see no gain
    held, hnotes = line_search_starts(ev, fit0, fit0.parts, [cand], {"x": np.array([1.0])}, [0])
    assert held[0] == pytest.approx([0.0, 0.0]) and hnotes[0]["best_loss"] == 0.5
    assert min(hnotes[0]["losses"]) == pytest.approx((9 * 0.25 ** 2 + 0.75 ** 2) / 2, rel=1e-12)


def _base_wide():
    return Candidate("base", "base", "everywhere", (Param("b", "-", -10.0, 10.0, 0.1),), np.array([0.0]),
                     lambda th, v: {"b": float(th[0])})
