"""What "at a bound" means (stats.at_bound; its users: the gates' "not stuck at a bound" arm, the
all-episode profile verdict, the bootstrap's parameters left as fitted): on the bound to float
rounding (the optimiser's projection put it there), or the bound within the fit's own interval;
not a fixed share of the range. No Taichi."""
import numpy as np

from crosshand.diagnose import stats
from crosshand.diagnose.estimate import bound_verdict

HARD_LO, HARD_HI = 0.0, 5e5          # the hardening candidate's range [Pa] (diagnose.library)


def test_a_value_half_a_percent_of_a_wide_range_from_its_bound_with_a_small_se_is_not_at_it():
    # session 13's hardening 3x: 2.6 kPa with s.e. ~60 Pa was "at its bound" under the old rule
    # (within 1% of 0-500 kPa); its interval 2.6 kPa +- 120 Pa is 20 of those from 0
    v = 0.005 * (HARD_HI - HARD_LO)
    assert not stats.at_bound(np.array([v]), np.array([HARD_LO]), np.array([HARD_HI]), 2 * 60.0)[0]
    assert not stats.at_bound(np.array([HARD_HI - v]), np.array([HARD_LO]), np.array([HARD_HI]), 2 * 60.0)[0]
    # a lower bound that is not the off value (hand friction's factor 0..10, off 1) likewise
    assert not stats.at_bound(np.array([0.05]), np.array([0.0]), np.array([10.0]), 0.01, off=np.array([1.0]))[0]


def test_a_clamped_value_is_at_its_bound():
    lo, hi = np.array([0.0, -0.15, 1e3]), np.array([1.2, 0.15, 5e5])
    wanted = np.array([1.7, -0.4, 2e6])                       # beyond the range: np.clip puts them on it
    assert np.all(stats.at_bound(np.clip(wanted, lo, hi), lo, hi, 0.0))
    # fit.py's bounded step, theta + x h with x = (bound - theta) / h (bvls' active bound), rounds
    # within a few ulps of the bound: still on it, with no reach at all
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b = sorted(rng.uniform(-1e4, 1e4, 2))
        theta, h = rng.uniform(a, b), rng.uniform(1e-3, 1e3)
        onto = theta + ((a - theta) / h) * h
        assert stats.at_bound(np.array([onto]), np.array([a]), np.array([b]))[0]
    # one step of a part in a million inside is not on it
    assert not stats.at_bound(np.array([1.2 - 1.2e-6]), np.array([0.0]), np.array([1.2]))[0]


def test_the_reach_of_the_interval_decides_near_a_bound():
    lo, hi = np.array([0.0]), np.array([1.2])
    assert stats.at_bound(np.array([1.15]), lo, hi, 0.06)[0]           # the bound inside its interval
    assert not stats.at_bound(np.array([1.15]), lo, hi, 0.04)[0]
    assert stats.at_bound(np.array([0.6]), lo, hi, np.inf)[0]          # a value the data do not determine
    assert stats.at_bound(np.array([0.6]), lo, hi, np.nan)[0]


def test_a_lower_bound_that_is_the_off_value_does_not_count_in_the_gates():
    lo, hi, off = np.array([0.0]), np.array([1.2]), np.array([0.0])
    assert not stats.at_bound(np.array([0.0]), lo, hi, 0.1, off)[0]   # an effect may well be off
    assert stats.at_bound(np.array([0.0]), lo, hi, 0.1)[0]            # for the bootstrap it is a bound
    assert stats.at_bound(np.array([1.2]), lo, hi, 0.0, off)[0]


def _gate(theta, var, verdict):
    cfg = stats.GateConfig()
    return stats.decide("floor_friction", 0.6, 0.05, 4, -50.0, np.array([0.0, theta]), np.diag([1e-4, var]), [1], [0],
                        np.array([0.0]), np.array([-1.0, 0.0]), np.array([1.0, 1.2]), 3.0, 1.5, cfg, lr_off=100.0,
                        bound_verdicts=[verdict])


def test_an_interior_minimum_fails_on_the_bound_and_not_near_it():
    g = np.linspace(0.0, 1.2, 9)
    inner = bound_verdict(g, 5.0 + 20.0 * (g - 1.0) ** 2, 1.2, 0.0, 1.2, 200.0)
    assert inner["verdict"] == "interior minimum"
    # on the bound, with the profile's minimum inside: the optimiser stopped there, not at the optimum
    on = _gate(1.2, 1e-4, inner)
    assert on.figures["stuck_at_bound"] and not on.gates["identifiable"]
    # at 1.0 with s.e. 0.15 the Wald interval reaches the bound, but the profile puts the minimum
    # inside and excludes the bound: not at it, and accepted
    near = _gate(1.0, 0.15 ** 2, inner)
    assert not near.figures["at_bound"] and near.accepted
