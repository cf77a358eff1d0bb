"""The accepted model refitted over all episodes and re-gated there (diagnose.final_refit): an
effect accepted on the calibration split whose all-episode interval holds its off value is dropped,
as the benchmark's hand adhesion 10x dataset needed (hardening 112 Pa [-54, 277] kept beside the
right effect); on linear residuals with closed-form optima; no Taichi."""
from dataclasses import dataclass

import numpy as np
import pytest

from crosshand.diagnose import final_refit as F
from crosshand.diagnose.estimate import Estimate
from crosshand.diagnose.fit import Parts
from crosshand.diagnose.library import Candidate, Param
from crosshand.diagnose.stats import GateConfig

M = 20          # points per block per frame; three blocks: the base's, x's and y's
T = 4           # frames per episode (the first is not in the residual)
# per-episode means of the measurement in x's block: x is absent (mean 0.005, a spread of 0.028
# between episodes); y's block: y = 0.3 present in every episode
X_MEANS = [0.03, -0.02, 0.01, 0.04, -0.03, 0.0]
Y_MEANS = [0.31, 0.29, 0.30, 0.32, 0.28, 0.30]


@dataclass
class _Episode:
    values: np.ndarray      # [T, 3 M]
    n_frames: int = T

    def points(self, t):
        return np.zeros((3 * M, 3))


class _BlockEvaluator:
    """Residual of (b, x, y) on episode e: values_e - (b on block 0, x on block 1, y on block 2),
    frames 1..: a linear model whose all-episode optimum is each block's mean over episodes."""

    def __init__(self, episodes):
        self.replay = type("R", (), {"measurements": episodes})()

    def vectors(self, sets, episodes):
        out = []
        for s in sets:
            model = np.r_[np.full(M, s["b"]), np.full(M, s.get("x", 0.0)), np.full(M, s.get("y", 0.0))]
            out.append(np.concatenate([(self.replay.measurements[e].values[1:] - model).ravel() for e in episodes]))
        return out


def _cand(name, lo=0.0, hi=10.0):
    return Candidate(name, "physical", "everywhere", (Param(name, "-", lo, hi, 0.01),), np.array([0.0]),
                     lambda th, v, _n=name: {_n: float(th[0])})


def _episodes(seed=4):
    rng = np.random.default_rng(seed)
    eps = []
    for mx, my in zip(X_MEANS, Y_MEANS):
        v = np.r_[np.full(M, 0.5), np.full(M, mx), np.full(M, my)][None, :] + 0.002 * rng.normal(size=(T, 3 * M))
        eps.append(_Episode(v))
    return eps


def test_an_effect_whose_all_episode_interval_holds_its_off_value_is_dropped():
    ev = _BlockEvaluator(_episodes())
    base = _cand("b", -1.0, 1.0)
    parts = Parts([base, _cand("y"), _cand("x")])          # x accepted last, as hardening was
    theta = np.array([0.5, 0.3, 0.2])                       # the calibration fit put x at 0.2
    calls = []

    def drop(k, record):
        calls.append((k, record["candidate"]))
        return F.without(parts, theta, k)

    est, kept, dropped = F.settle(ev, parts, theta, range(6), 3, n_eff=1e4, gates=GateConfig(), drop=drop)
    assert calls == [(1, "x")] and [d["candidate"] for d in dropped] == ["x"]
    rec = dropped[0]
    # the all-episode x is the mean of its block, 0.005; the jackknife interval over 6 episodes,
    # t_{0.975,5} = 2.57 times s / sqrt(6) = 0.0115, holds 0
    assert rec["theta"][0] == pytest.approx(np.mean(X_MEANS), abs=2e-3)
    assert rec["interval"][0][0] <= 0.0 <= rec["interval"][1][0]
    assert "holds the off value" in rec["failed"][0] and rec["kept"] == ["y"]
    # what remains is refitted without x: y at its block's mean, its interval excluding 0
    assert [c.name for c in kept.cands] == ["b", "y"]
    assert est.theta[1] == pytest.approx(np.mean(Y_MEANS), abs=2e-3) and est.interval[0][1] > 0.0
    assert "x (accepted on the calibration episodes; over all episodes the interval" in F.dropped_note(dropped)


def test_nothing_is_dropped_when_every_effect_stays_identifiable():
    ev = _BlockEvaluator(_episodes())
    parts = Parts([_cand("b", -1.0, 1.0), _cand("y")])

    def drop(k, record):
        raise AssertionError("nothing should be dropped")

    est, kept, dropped = F.settle(ev, parts, np.array([0.4, 0.1]), range(6), 3, n_eff=1e4, gates=GateConfig(),
                                  drop=drop)
    assert dropped == [] and kept is parts and est.theta[1] == pytest.approx(np.mean(Y_MEANS), abs=2e-3)


def _estimate(theta, lo, hi, corr):
    theta = np.asarray(theta, float)
    return Estimate(None, theta, (np.asarray(lo, float), np.asarray(hi, float)), np.zeros(len(theta)),
                    np.zeros((1, len(theta))), [0], 1.0, None, np.asarray(corr, float))


def test_collinearity_over_all_episodes_fails_and_a_far_bound_does_not():
    parts = Parts([_cand("b", -1.0, 1.0), _cand("mu", 0.0, 1.2)])
    gates = GateConfig()
    # at the far end of its range (the loss may still fall there: the data want more of the effect),
    # its interval excluding 0: identifiable; the bound is a note in the answer, not a drop
    ok = F.all_episode_identifiability(_estimate([0.3, 1.2], [0.2, 1.19], [0.4, 1.2], [[1, 0.2], [0.2, 1]]),
                                       parts, gates)[0]
    assert ok["identifiable"] and ok["failed"] == []
    bad = F.all_episode_identifiability(_estimate([0.3, 0.6], [0.2, 0.5], [0.4, 0.7], [[1, -0.97], [-0.97, 1]]),
                                        parts, gates)[0]
    assert not bad["identifiable"] and bad["pair"] == ["mu", "b"]
    assert bad["max_base_correlation"] == pytest.approx(0.97) and "collinear" in bad["failed"][0]


def test_a_loss_falling_toward_the_off_value_is_not_noted_as_a_value_beyond_the_range():
    from crosshand.diagnose.attribute import _one_sided_note

    c = _cand("plasticine.hardening", 0.0, 5e5)
    toward_off = {"interval": [[2e3], [3e3]], "one_sided": [None],
                  "bound_verdicts_all_episodes": [{"verdict": "past bound", "bound": 0.0}]}
    assert _one_sided_note(toward_off, c) == ""
    far = {"interval": [[4.9e5], [5e5]], "one_sided": [None],
           "bound_verdicts_all_episodes": [{"verdict": "past bound", "bound": 5e5}]}
    assert "= 500000, the end of its range" in _one_sided_note(far, c)
