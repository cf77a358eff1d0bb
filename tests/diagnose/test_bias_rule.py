"""Where the bootstrap's bias correction is applied (bootstrap.corrected: only where the refits'
mean shift exceeds min_z of its standard errors, s* / sqrt(B)) and what happens to a refit that
refused every step (dropped, B reduced); synthetic estimators with known bias, fakes of the
replay and the fit; no Taichi."""
import numpy as np
import pytest
from scipy.stats import t

from crosshand.diagnose import bootstrap as bs
from crosshand.diagnose.estimate import Estimate
from crosshand.diagnose.fit import FitResult, Parts
from crosshand.diagnose.library import Candidate, Param

LO, HI = np.array([-100.0]), np.array([100.0])


def _shifted(bias, noise):
    """An estimator whose refits land at theta + bias + N(0, noise)."""
    def simulate(theta, B, rng):
        return theta[None, :] + bias + rng.normal(0.0, noise, (B, len(theta)))

    def refit(datasets, start):
        return np.asarray(datasets)

    return simulate, refit


def test_a_large_known_bias_is_corrected_and_zero_bias_with_noisy_refits_is_not():
    th = np.array([3.0])
    old = (th - 0.5, th + 0.5)
    sim, fit = _shifted(1.0, 0.1)                  # b = 1 against s* / sqrt(4) = 0.05: z ~ 20
    boot = bs.parametric_bootstrap(th, sim, fit, 4, np.random.default_rng(0))
    res = bs.corrected(th, boot, LO, HI, old)
    assert res["applied"][0] and res["theta"][0] == pytest.approx(th[0] - (boot.mean() - th[0]), abs=1e-12)
    assert abs(res["theta"][0] - 2.0) < 0.3        # 6 s.e. of the mean of four
    # no bias, noisy refits: the refits' mean shift is 0.40 with s* = 0.86, 0.93 standard errors
    # of a mean of four (a rule that always subtracts it moves the value by 0.40)
    boot0 = th + np.array([[0.9], [-0.5], [1.4], [-0.2]])
    r0 = bs.corrected(th, boot0, LO, HI, old)
    assert not r0["applied"][0] and r0["theta"][0] == th[0]
    assert r0["bias_z"][0] == pytest.approx(0.4 / (np.std(boot0, ddof=1) / 2.0), rel=1e-12)
    # the interval is widened, not moved: it holds the unmoved one, the moved one and theta +- q s* sqrt(1.25)
    half = t.ppf(0.975, 3) * np.std(boot0, ddof=1) * np.sqrt(1.25)
    assert r0["interval"][0][0] == pytest.approx(min(old[0][0] - 0.4, th[0] - half), rel=1e-12)
    assert r0["interval"][1][0] == pytest.approx(max(old[1][0], th[0] + half), rel=1e-12)


def test_the_rule_divides_the_spread_by_sqrt_b():
    # mean shift 1.5 with s* = 1.137: 2.64 standard errors of a mean of four (corrected), 1.32 of
    # the spread itself (a rule on s* alone would leave it)
    th = np.array([0.0])
    boot = np.array([[0.2], [1.0], [2.0], [2.8]])
    res = bs.corrected(th, boot, LO, HI, (th - 1, th + 1))
    assert res["applied"][0] and res["theta"][0] == pytest.approx(-1.5, abs=1e-12)
    assert not bs.corrected(th, boot, LO, HI, (th - 1, th + 1), min_z=3.0)["applied"][0]


def test_how_often_a_parameter_without_bias_is_corrected():
    """Over many datasets with no bias, |b| / (s* / sqrt(B)) is |t_{B-1}|: corrected with probability
    P(|t_3| > 2) = 0.139 at B = 4 (module doc); 2000 datasets give it to +-0.031 (4 binomial s.e.).
    A rule on s* alone (0.028) or one that always corrects (1.0) is far outside."""
    rng = np.random.default_rng(11)
    D, B = 2000, 4
    th = np.array([0.0])
    sim, fit = _shifted(0.0, 1.0)
    hits = np.mean([bs.corrected(th, bs.parametric_bootstrap(th, sim, fit, B, rng), LO, HI, (th, th))["applied"][0]
                    for _ in range(D)])
    p = 2 * t.sf(2.0, B - 1)
    assert hits == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / D))


def test_refused_refits_are_the_ones_whose_loss_never_fell():
    hist = [[1.0, 1.1, 1.05], [1.0, 0.9, 0.95], [1.0, 1.0, 1.0], [0.8, 0.79, 0.81]]
    got = bs.refused_refits(hist)
    assert [i for i, _ in got] == [0, 2]            # equal is refused: a step must lower the loss
    assert "refused every Gauss-Newton step" in got[0][1] and "1.1" in got[0][1]


class _Sibling:
    def close(self):
        pass


class _Replay:
    def sibling(self, ms):
        return _Sibling()


class _Ev:
    replay, sigma, dt, runs, scene_frames = _Replay(), 1e-3, None, 0, 0


def _estimate():
    c = Candidate("x", "physical", "everywhere", (Param("x", "-", -10.0, 10.0, 0.1),), np.array([0.0]),
                  lambda th, v: {"x": float(th[0])})
    return Estimate(Parts([c]), np.array([2.0]), (np.array([1.9]), np.array([2.1])), np.array([0.02]),
                    np.zeros((3, 1)), [0, 1, 2], 0.5)


def _fake_fits(monkeypatch, thetas, histories, rescue=None):
    """gauss_newton returns these refits; the second chance (fit.backtrack_refused) lowers none of
    the refused ones, or, with `rescue` {index: (theta, loss)}, those."""
    monkeypatch.setattr(bs, "replica_measurements", lambda *a, **k: [[None] * 3 for _ in thetas])

    def gauss_newton(ev, parts_list, starts, episodes, iterations, episode_sets=None):
        return [FitResult(p, np.array(th, float), h[-1], np.zeros(1), np.zeros((1, 1)), 1, list(h))
                for p, th, h in zip(parts_list, thetas, histories)]

    def backtrack_refused(ev, fits, episodes, episode_sets=None):
        out, recs = list(fits), []
        for i, f in enumerate(fits):
            if fit.refused_every_step(f):
                th, loss = (rescue or {}).get(i, (None, None))
                recs.append({"fit": i, "taken": None if th is None else "0.5 of the first step"})
                if th is not None:
                    out[i] = FitResult(f.parts, np.array(th, float), loss, f.r, f.J, 1, f.history + [loss])
        return out, recs

    import crosshand.diagnose.fit as fit
    monkeypatch.setattr(fit, "gauss_newton", gauss_newton)
    monkeypatch.setattr(fit, "backtrack_refused", backtrack_refused)


def test_a_refit_that_refused_every_step_is_dropped_and_b_reduced(monkeypatch):
    est = _estimate()
    thetas = [[2.3], [2.0], [2.32], [2.28]]                 # the second returned its start
    hist = [[0.5, 0.4, 0.39], [0.5, 0.52, 0.51], [0.5, 0.45, 0.44], [0.5, 0.41, 0.42]]
    _fake_fits(monkeypatch, thetas, hist)
    new = bs.bias_corrected_estimate(_Ev(), est, bs.BootstrapConfig(refits=4))
    rec = new.bias_correction
    assert rec["refits_used"] == 3 and [d["refit"] for d in rec["dropped"]] == [1]
    assert rec["boot_theta"] == [[2.3], [2.32], [2.28]] and len(rec["boot_theta_all"]) == 4
    # the bias of the three that moved (0.30, s* 0.02: applied), not diluted by the refused one
    assert rec["bias"][0] == pytest.approx(0.30, abs=1e-12) and rec["applied"] == [True]
    assert new.theta[0] == pytest.approx(1.70, abs=1e-12)
    assert rec["quantile"] == pytest.approx(t.ppf(0.975, 2), rel=1e-12)   # B - 1 = 2 degrees of freedom


def test_a_refused_refit_that_a_shorter_step_lowers_is_kept(monkeypatch):
    est = _estimate()
    thetas = [[2.3], [2.0], [2.32], [2.28]]
    hist = [[0.5, 0.4, 0.39], [0.5, 0.52, 0.51], [0.5, 0.45, 0.44], [0.5, 0.41, 0.42]]
    _fake_fits(monkeypatch, thetas, hist, rescue={1: ([2.1], 0.49)})
    rec = bs.bias_corrected_estimate(_Ev(), est, bs.BootstrapConfig(refits=4)).bias_correction
    assert rec["refits_used"] == 4 and rec["dropped"] == []
    assert rec["boot_theta"] == [[2.3], [2.1], [2.32], [2.28]]
    assert rec["boot_histories"][1] == [0.5, 0.52, 0.51, 0.49]
    assert rec["backtracked"] == [{"fit": 1, "taken": "0.5 of the first step"}]
    assert rec["bias"][0] == pytest.approx(0.25, abs=1e-12)     # mean(2.3, 2.1, 2.32, 2.28) - 2.0


def test_too_few_usable_refits_leave_the_estimate_uncorrected(monkeypatch):
    est = _estimate()
    _fake_fits(monkeypatch, [[2.3], [2.0], [2.0]], [[0.5, 0.4, 0.39], [0.5, 0.6, 0.55], [0.5, 0.5, 0.5]])
    new = bs.bias_corrected_estimate(_Ev(), est, bs.BootstrapConfig(refits=3))
    assert new.theta[0] == 2.0 and new.interval[0][0] == 1.9 and new.interval[1][0] == 2.1
    rec = new.bias_correction
    assert "theta_uncorrected" not in rec and "1 of 3 refits usable" in rec["error"]


def test_a_refit_on_a_bound_leaves_that_parameter_as_fitted(monkeypatch):
    est = _estimate()
    est.theta = np.array([9.5])                              # 25 jackknife s.e. from the bound 10
    est.interval = (np.array([9.4]), np.array([9.6]))
    _fake_fits(monkeypatch, [[10.0], [9.7], [9.8]], [[0.5, 0.4, 0.39]] * 3)
    rec = bs.bias_corrected_estimate(_Ev(), est, bs.BootstrapConfig(refits=3)).bias_correction
    assert rec["fixed_at_bound"] == [True] and rec["applied"] == [False]


def test_min_z_is_validated():
    from crosshand.core.errors import ConfigError

    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="min_z"):
            bs.BootstrapConfig(min_z=bad).validate()
