"""A fit at its parameter's bound (estimate.bound_verdict, stats.decide's "not stuck at a bound"):
on closed-form profile losses, a plateau (the data determine a one-sided interval: accept) is told
apart from a loss still falling at the bound (the bound decides: reject) and from a fit at the
bound whose profile has its minimum inside (not the optimum: reject); no Taichi.

Units as the diagnosis uses them: the loss is a mean squared residual in noise floors, n_eff the
effective sample size, the test n_eff ln(L_a / L_b) against chi2_{0.95,1} = 3.84."""
import numpy as np
import pytest
from scipy.stats import chi2

from crosshand.diagnose import stats
from crosshand.diagnose.estimate import bound_verdict

LO, HI = 0.0, 1.2        # floor friction's range
N_EFF = 400.0
CHI2 = float(chi2.ppf(0.95, 1))
GRID = np.linspace(LO, HI, 9)      # the profile's grid: steps of 0.15, the rule's last stretch


def _plateau(v):
    """The demo's shape: 28.9 at mu 0, saturating to 11.1 once the dough sticks (scale 0.15)."""
    return 11.1 + 17.8 * np.exp(-np.asarray(v) / 0.15)


def test_a_saturated_effect_is_a_plateau_with_a_one_sided_interval():
    v = bound_verdict(GRID, _plateau(GRID), HI, LO, HI, N_EFF)
    assert v["verdict"] == "plateau" and v["one_sided"] == "lower bound"
    # the last stretch 1.05 -> 1.2 falls 17.8 (e^-7 - e^-8) = 0.0102: 400 ln(1 + 0.0102 / 11.106) = 0.37
    assert v["slope_likelihood_ratio"] == pytest.approx(N_EFF * np.log(_plateau(1.05) / _plateau(1.2)), rel=1e-12)
    assert v["slope_likelihood_ratio"] < 0.1 * CHI2
    # the interval's lower end: 400 ln(L / L(1.2)) = 3.84 at 17.8 e^(-v / 0.15) = L(1.2) (e^(3.84/400) - 1)
    # + 17.8 e^-8, v = 0.767; on a fine grid the linear interpolation of a curve this smooth is
    # off by far less than 1e-3
    fine = np.linspace(LO, HI, 1201)
    exact = -0.15 * np.log((_plateau(HI) * np.expm1(CHI2 / N_EFF) + 17.8 * np.exp(-8.0)) / 17.8)
    vf = bound_verdict(fine, _plateau(fine), HI, LO, HI, N_EFF)
    assert vf["interval"][0] == pytest.approx(exact, abs=1e-3) and vf["interval"][1] == HI
    assert 0.7 < exact < 0.8


def test_a_loss_still_falling_at_the_bound_is_past_it():
    # linear: 28.9 - 10 mu; over the last stretch 18.4 -> 16.9: 400 ln(18.4 / 16.9) = 34 > 3.84. The
    # bound is also the profile's minimum and inside its LR interval: a rule that looks only at
    # the minimum or the interval would call it a plateau
    L = 28.9 - 10.0 * GRID
    v = bound_verdict(GRID, L, HI, LO, HI, N_EFF)
    assert v["verdict"] == "past bound" and v["one_sided"] is None
    assert v["bound_likelihood_ratio"] == 0.0 and v["interval"][1] == HI


def test_the_slope_rule_turns_at_the_chi2_threshold():
    # a linear loss whose fall over the last stretch gives exactly k x chi2: n_eff ln(L(b - w) / L(b)),
    # L(b) = 10, L(b - w) = 10 exp(k chi2 / n_eff); past above k = 1, a plateau below
    for k, want in ((1.01, "past bound"), (0.99, "plateau")):
        slope = 10.0 * np.expm1(k * CHI2 / N_EFF) / 0.15
        L = 10.0 + slope * (HI - GRID)
        assert bound_verdict(GRID, L, HI, LO, HI, N_EFF)["verdict"] == want


def test_a_fit_at_the_bound_with_an_interior_minimum_is_not_a_plateau():
    # 5 + 20 (mu - 0.5)^2: the loss rises toward the bound (no fall over the last stretch, which a
    # slope-only rule would take for flat), and the bound is far outside the LR interval
    L = 5.0 + 20.0 * (GRID - 0.5) ** 2
    v = bound_verdict(GRID, L, HI, LO, HI, N_EFF)
    assert v["slope_likelihood_ratio"] < 0
    assert v["verdict"] == "interior minimum" and v["one_sided"] is None
    # against the grid's minimum, 5 + 20 (0.45 - 0.5)^2 = 5.05 (the profile knows its grid only)
    assert v["bound_likelihood_ratio"] == pytest.approx(N_EFF * np.log(14.8 / 5.05), rel=1e-12)


def test_a_plateau_at_the_lower_bound_gives_an_upper_bound():
    # a tilt's range [-0.15, 0.15], the loss flat down to -0.15 (mirror of the plateau, scale 0.02)
    lo, hi = -0.15, 0.15
    g = np.linspace(lo, hi, 9)
    L = 4.0 + 6.0 * np.exp(-(hi - g) / 0.02)
    v = bound_verdict(g, L, lo, lo, hi, N_EFF)
    assert v["side"] == "lower" and v["verdict"] == "plateau" and v["one_sided"] == "upper bound"
    assert v["interval"][0] == lo and v["interval"][1] < hi


def _decide(theta, verdicts=None, var=1.0):
    cfg = stats.GateConfig()
    args = dict(theta=np.array([0.0, 0.0, theta]), cov=np.diag([1e-4, 1e-4, var]), eff_index=[2],
                base_index=[0, 1], off=np.array([0.0]), lo=np.array([-1, -1, LO]), hi=np.array([1, 1, HI]),
                region_before=3.0, region_after=1.5, cfg=cfg, lr_off=100.0)
    return stats.decide("floor_friction", 0.6, 0.05, 4, -50.0, **args, bound_verdicts=verdicts)


def test_the_gate_accepts_a_plateau_at_the_bound_and_reports_its_one_sided_interval():
    plateau = bound_verdict(GRID, _plateau(GRID), HI, LO, HI, N_EFF)
    past = bound_verdict(GRID, 28.9 - 10.0 * GRID, HI, LO, HI, N_EFF)
    inner = bound_verdict(GRID, 5.0 + 20.0 * (GRID - 0.5) ** 2, HI, LO, HI, N_EFF)
    d = _decide(HI, [plateau])
    assert d.accepted and d.figures["at_bound"] and not d.figures["stuck_at_bound"]
    assert d.figures["one_sided"] == ["lower bound"]
    assert d.figures["interval"] == [[plateau["interval"][0]], [plateau["interval"][1]]]   # not the Wald one
    assert d.figures["wald_interval"] == [[HI - 2.0], [HI + 2.0]]
    for v in (past, inner, None):
        bad = _decide(HI, [v])
        assert not bad.gates["identifiable"] and bad.figures["stuck_at_bound"]
    assert not _decide(HI).gates["identifiable"]                      # no profile: stuck, as before
    # away from the bound (its Wald interval 0.6 +- 0.02 far from either end) a verdict changes nothing
    mid = _decide(0.6, [past], var=1e-4)
    assert mid.accepted and not mid.figures["at_bound"] and mid.figures["one_sided"] == [None]
    # ... but where that interval reaches the bound (s.e. 1 on a range of 1.2) the bound may decide it
    assert _decide(0.6, [past]).figures["stuck_at_bound"]


def test_the_answer_says_when_a_value_is_only_bounded_or_ended_by_its_range():
    from crosshand.diagnose.attribute import _one_sided_note
    from crosshand.diagnose.library import Candidate, Param

    c = Candidate("floor_friction", "physical", "near floor", (Param("floor.friction", "-", LO, HI, 0.05),),
                  np.array([0.0]), lambda th, v: {"floor.friction": float(th[0])})
    plateau = _one_sided_note({"interval": [[0.77], [HI]], "one_sided": ["lower bound"]}, c)
    assert "floor.friction >= 0.77" in plateau and "lower bound" in plateau
    past = _one_sided_note({"interval": [[1.19], [HI]], "one_sided": [None],
                            "bound_verdicts_all_episodes": [{"verdict": "past bound", "bound": HI}]}, c)
    assert "= 1.2" in past and "may lie beyond" in past
    assert _one_sided_note({"interval": [[0.5], [0.6]]}, c) == ""        # inside its range: nothing to add
