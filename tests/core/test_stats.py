"""The 95 % Student-t half-width of a mean (crosshand.core.stats)."""
import math

from crosshand.core.stats import t_half_width


def test_half_width_against_the_closed_form():
    # [1, 2, 3]: s = 1, n = 3, t_{0.975, 2} = 4.30265272974946 (tables): 4.3027 / sqrt(3)
    # (scipy's quantile comes from an iterative inverse of the incomplete beta, converged to ~1e-12
    # relative; the literal holds 15 digits: 1e-9 leaves that room and still fails a wrong t or n)
    assert math.isclose(t_half_width([1.0, 2.0, 3.0]), 4.30265272974946 / math.sqrt(3.0), rel_tol=1e-9)
    # the spread (float64 std of three values: rounding ~1e-16 relative, so 1e-12 is loose), not the level: shifting every value changes nothing; scaling scales it
    assert math.isclose(t_half_width([11.0, 12.0, 13.0]), t_half_width([1.0, 2.0, 3.0]), rel_tol=1e-12)
    assert math.isclose(t_half_width([2.0, 4.0, 6.0]), 2.0 * t_half_width([1.0, 2.0, 3.0]), rel_tol=1e-12)


def test_fewer_than_two_values_have_no_interval():
    assert math.isnan(t_half_width([5.0])) and math.isnan(t_half_width([]))
