"""The parametric-bootstrap bias correction (diagnose.bootstrap): on estimators whose bias is known
in closed form, its interval arithmetic, and the move of a measured point onto a predicted surface
along its ray; no Taichi."""
import numpy as np
import pytest

from crosshand.diagnose import bootstrap as bs
from crosshand.diagnose.residuals import Surface


def _variance_mle(n):
    """theta = the maximum-likelihood variance of n normal draws, biased by -theta / n: copies at
    theta have E[theta*] = theta (n - 1) / n, so the correction's expectation is theta (1 + 1/n)."""
    def simulate(theta, B, rng):
        return rng.normal(0.0, np.sqrt(theta[0]), (B, n))

    def refit(datasets, start):
        return np.var(datasets, axis=1)[:, None]

    return simulate, refit


def test_the_bias_of_the_variance_mle_is_removed_to_first_order():
    n, B = 5, 20000
    rng = np.random.default_rng(3)
    x = rng.normal(2.0, 1.5, n)
    theta_hat = np.array([np.mean((x - x.mean()) ** 2)])
    simulate, refit = _variance_mle(n)
    boot = bs.parametric_bootstrap(theta_hat, simulate, refit, B, np.random.default_rng(4))
    res = bs.corrected(theta_hat, boot, np.array([0.0]), np.array([np.inf]), (theta_hat * 0.9, theta_hat * 1.1))
    # E[theta*] = theta_hat (n-1)/n exactly; the mean of B refits is off by sd(theta*)/sqrt(B) =
    # theta_hat sqrt(2 (n-1)) / n / sqrt(B) = 0.0040 theta_hat: five of those
    tol = 5 * np.sqrt(2 * (n - 1)) / n / np.sqrt(B)
    assert res["bias"][0] == pytest.approx(-theta_hat[0] / n, abs=tol * theta_hat[0])
    assert res["theta"][0] == pytest.approx(theta_hat[0] * (1 + 1 / n), abs=tol * theta_hat[0])
    # the spread of the refits: sd of a scaled chi^2_{n-1}, theta_hat (n-1)/n sqrt(2/(n-1))
    sd = theta_hat[0] * np.sqrt(2 * (n - 1)) / n
    assert res["spread"][0] == pytest.approx(sd, rel=0.05)


def test_over_many_datasets_the_corrected_estimate_is_closer_to_the_truth_on_average():
    """E[theta_hat] = s2 (1 - 1/n), E[theta_c] = s2 (1 - 1/n^2): at n = 4 a mean of -25% becomes
    -6.25% (a sign slip in the correction gives -44%, returning the refits' mean -44% too)."""
    n, s2, D, B = 4, 2.0, 4000, 200
    rng = np.random.default_rng(7)
    simulate, refit = _variance_mle(n)
    hats, cs = [], []
    for _ in range(D):
        x = rng.normal(0.0, np.sqrt(s2), n)
        th = np.array([np.mean((x - x.mean()) ** 2)])
        boot = bs.parametric_bootstrap(th, simulate, refit, B, rng)
        cs.append(bs.corrected(th, boot, np.array([0.0]), np.array([np.inf]), (th, th))["theta"][0])
        hats.append(th[0])
    # standard errors of the means over D datasets: sd(theta_hat) = s2 sqrt(2 (n-1)) / n = 0.61 s2,
    # / sqrt(D) = 0.0097 s2; theta_c's a little larger (x (1 + 1/n) and the refits' own noise): 4 of those
    tol = 4 * 1.3 * s2 * np.sqrt(2 * (n - 1)) / n / np.sqrt(D)
    assert np.mean(hats) == pytest.approx(s2 * (1 - 1 / n), abs=tol)
    assert np.mean(cs) == pytest.approx(s2 * (1 - 1 / n ** 2), abs=tol)


def test_corrected_interval_arithmetic():
    theta_hat = np.array([1.0, 5.0, 0.0])
    boot = np.array([[1.2, 5.0, 0.1], [1.4, 5.2, 0.3], [1.0, 4.8, 0.0], [1.4, 5.0, 0.2]])
    old = (np.array([0.9, 4.0, 0.0]), np.array([1.1, 6.0, 0.5]))
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([10.0, 10.0, 1.0])
    fixed = np.array([False, False, True])         # the third at its lower bound: left as fitted
    res = bs.corrected(theta_hat, boot, lo, hi, old, fixed)
    # bias 0.25 and 0: theta_c = 0.75, 5.0
    np.testing.assert_allclose(res["bias"], [0.25, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(res["theta"], [0.75, 5.0, 0.0], atol=1e-12)
    from scipy.stats import t

    q = t.ppf(0.975, 3)
    s = np.array([np.std([1.2, 1.4, 1.0, 1.4], ddof=1), np.std([5.0, 5.2, 4.8, 5.0], ddof=1)])
    half = q * s * np.sqrt(1.25)
    # first: the bootstrap interval 0.75 +- 3.18 * 0.191 * 1.118 is wider than the moved old one
    # [0.65, 0.85]; second: the old interval [4, 6] is wider than 5 +- 0.58
    assert res["interval"][0][0] == pytest.approx(min(0.9 - 0.25, 0.75 - half[0]))
    assert res["interval"][1][0] == pytest.approx(max(1.1 - 0.25, 0.75 + half[0]))
    assert res["interval"][0][1] == pytest.approx(4.0) and res["interval"][1][1] == pytest.approx(6.0)
    assert res["interval"][0][2] == 0.0 and res["interval"][1][2] == 0.5 and res["theta"][2] == 0.0
    with pytest.raises(ValueError):
        bs.corrected(theta_hat, boot[:1], lo, hi, old)
    with pytest.raises(Exception, match="at least 2"):
        bs.BootstrapConfig(refits=1).validate()


def test_corrected_estimate_stays_inside_the_bounds():
    res = bs.corrected(np.array([0.05]), np.array([[0.3], [0.4]]), np.array([0.0]), np.array([1.0]),
                       (np.array([0.0]), np.array([0.1])))
    assert res["theta"][0] == 0.0          # 0.05 - 0.3 clipped to the lower bound


def test_a_point_moves_along_its_ray_onto_a_ball():
    """One particle, offset r: the surface is a sphere; a point off it moved along a ray u lands
    on the crossing of its line with the sphere nearest it (closed form)."""
    r = 0.0045
    surf = Surface(np.zeros((1, 3)), 0.005, r)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(50, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    # points on the sphere moved by depth noise along their (camera -> point) rays
    dirs = rng.normal(size=(50, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    u = np.where(np.einsum("mi,mi->m", u, dirs)[:, None] < 0, u, -u)   # the rays come from outside
    on = r * dirs
    delta = rng.uniform(-0.001, 0.001, 50)
    p = on + delta[:, None] * u
    q = bs.onto_surface(p, u, surf, reach=0.004)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), r, atol=1e-9)
    # the nearest crossing of p - s u with |x| = r: s = b -+ sqrt(b^2 - c), b = p.u, c = |p|^2 - r^2
    b = np.einsum("mi,mi->m", p, u)
    c = np.einsum("mi,mi->m", p, p) - r * r
    roots = np.stack([b - np.sqrt(b * b - c), b + np.sqrt(b * b - c)], axis=1)
    s = roots[np.arange(50), np.argmin(np.abs(roots), axis=1)]
    # the nearest where the two crossings lie more than the search grid's step (reach / 8) apart;
    # a grazing ray's two crossings within one step of each other: either
    apart = np.abs(roots[:, 1] - roots[:, 0]) > 0.004 / 8
    assert apart.sum() >= 40
    np.testing.assert_allclose(q[apart], (p - s[:, None] * u)[apart], atol=1e-9)
    # a ray that misses within reach: the nearest point of the ball instead
    far = np.array([[0.02, 0.0, 0.0]])
    q2 = bs.onto_surface(far, np.array([[0.0, 1.0, 0.0]]), surf, reach=0.004)
    np.testing.assert_allclose(q2, [[r, 0.0, 0.0]], atol=1e-12)
    # without rays: the nearest point of the ball
    np.testing.assert_allclose(bs.onto_surface(p, None, surf, 0.004), r * p / np.linalg.norm(p, axis=1)[:, None],
                               atol=1e-12)


def test_the_switch_cli_and_benchmark():
    import argparse

    from crosshand.commands.diagnose import _attribute_config
    from crosshand.core.errors import ConfigError
    from crosshand.diagnose.benchmark.run import attribute_config

    ns = argparse.Namespace(fitter="gauss_newton", no_grid_check=True, bootstrap_refits=None)
    assert _attribute_config(ns).bootstrap.refits == bs.BootstrapConfig().refits == 4   # on by default
    ns.bootstrap_refits = 0
    assert _attribute_config(ns).bootstrap.refits == 0
    ns.bootstrap_refits = 1                      # one refit has no spread: refused, clearly
    with pytest.raises(ConfigError, match="at least 2"):
        _attribute_config(ns)
    assert attribute_config("test").bootstrap.refits == 0
    assert attribute_config("small").bootstrap.refits == 4
    assert attribute_config("small", 0).bootstrap.refits == 0
