"""CEM / MPPI: minima of known functions, over a box and over primitive plans."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.plan.cem import CEMConfig, PlanSearch, minimize_box, sample_weights


@pytest.mark.parametrize("method", ["cem", "mppi"])
def test_box_search_finds_the_minimum_of_a_quadratic(method):
    x_star = np.array([0.3, -0.7, 1.2])
    f = lambda x: ((x - x_star) ** 2).sum(1) + 2.0  # noqa: E731
    r = minimize_box(f, [-1, -1, -1], [2, 2, 2], CEMConfig(method=method, samples=200, iterations=25, seed=1))
    # the std floor (0.02 of the unit cube = 0.06 of the 3-wide box) limits how close samples come;
    # 200 draws of the converged distribution land within a few hundredths of x*
    np.testing.assert_allclose(r.x, x_star, atol=0.03)
    assert r.cost == pytest.approx(2.0, abs=3e-3)
    assert all(a >= b for a, b in zip(r.history, r.history[1:]))  # best-so-far never gets worse


def test_minimum_outside_the_box_is_found_on_its_face():
    # Rosenbrock's valley, with the box cutting it at x0 <= 0.5: the constrained optimum is (0.5, 0.25)
    f = lambda x: (1 - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2  # noqa: E731
    r = minimize_box(f, [-1.0, -1.0], [0.5, 1.0], CEMConfig(samples=300, iterations=40, min_std=0.002, seed=0))
    assert np.all(r.x >= [-1.0, -1.0]) and np.all(r.x <= [0.5, 1.0])
    np.testing.assert_allclose(r.x, [0.5, 0.25], atol=0.02)


@pytest.mark.parametrize("method", ["cem", "mppi"])
def test_plan_search_finds_the_right_primitive_and_parameters(method):
    # 3 primitives x horizon 2: the optimum chooses 2 then 0, with u = (0.8, 0.1) and u = (0.25, -)
    want_choice = np.array([2, 0])
    want_u = np.array([[0.8, 0.1], [0.25, 0.5]])
    active = np.array([[True, False], [True, True], [True, True]])  # primitive 0 has one parameter

    def f(choice, u):
        wrong = (choice != want_choice).sum(1).astype(float)
        d = ((u - want_u) ** 2)
        d[:, 1, 1] = 0.0  # primitive 0 ignores its second coordinate
        return wrong + d.sum((1, 2))

    s = PlanSearch(3, 2, 2, CEMConfig(method=method, samples=200, iterations=20, seed=3), active=active)
    r = s.search(f)
    np.testing.assert_array_equal(r.choice, want_choice)
    np.testing.assert_allclose(r.x[0], want_u[0], atol=0.03)
    assert r.x[1, 0] == pytest.approx(0.25, abs=0.03)
    assert r.x[1, 1] == 0.5  # inactive coordinates stay at the centre
    assert s.probs[0, 2] > 0.8 and s.probs[1, 0] > 0.8


def test_samples_stay_in_the_unit_cube_with_a_wide_distribution():
    s = PlanSearch(2, 3, 3, CEMConfig(init_std=5.0, seed=0))
    s.mean[:] = 0.99
    _, u = s.sample(1000)
    assert u.min() >= 0.0 and u.max() <= 1.0
    assert (u == 1.0).mean() > 0.3  # the draws do hit the bound: clipping, not rejection


def test_weights():
    c = np.array([3.0, 1.0, 2.0, np.nan, 0.5])
    w = sample_weights(c, CEMConfig(method="cem", elite_fraction=0.4))  # ceil(0.4 * 5) = 2 elites
    np.testing.assert_allclose(w, [0, 0.5, 0, 0, 0.5])
    w = sample_weights(c, CEMConfig(method="mppi", temperature=0.5))
    assert w[3] == 0 and w.sum() == pytest.approx(1.0) and np.argmax(w) == 4
    finite = c[np.isfinite(c)]
    lam = 0.5 * finite.std()
    assert w[1] / w[4] == pytest.approx(np.exp(-(1.0 - 0.5) / lam))


def test_bad_config_is_a_config_error():
    with pytest.raises(ConfigError, match="method"):
        CEMConfig(method="random").validate()
    with pytest.raises(ConfigError, match="samples"):
        minimize_box(lambda x: x.sum(1), [0], [1], CEMConfig(samples=1))
