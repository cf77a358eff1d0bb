"""Hidden strengths the diagnosis can bracket: inside the fit's range with a margin, capped where
a level is out of reach, and the level a capped dataset reached counted in the figures."""
from pathlib import Path

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.diagnose import library as lib
from crosshand.diagnose.benchmark import strength as S
from crosshand.diagnose.model import load_model

MODEL = Path(__file__).resolve().parents[2] / "configs" / "diagnose" / "tiny.yaml"
SIGMA = 8e-4
# log-log interpolation of an exact power law is exact but for rounding: a few ulps of the logs
TOL = 1e-12


@pytest.fixture(scope="module")
def model():
    return load_model(MODEL)


def _cand(model, name):
    return {c.name: c for c in lib.library(model)}[name]


def test_a_power_law_is_inverted_exactly():
    grid = np.geomspace(0.1, 100.0, 10)
    d = 2e-4 * grid ** 0.5            # sublinear: 1x at s = 16, 3x at 144 (beyond the grid)
    got = S.invert(grid, d, [1.0, 3.0], SIGMA)
    assert got[1.0].capped is None and got[1.0].reached == 1.0
    assert got[1.0].value == pytest.approx((SIGMA / 2e-4) ** 2, rel=TOL)
    # 3x is out of reach: capped at the knee, 90% of the most the grid reaches, and it says so
    top = 2e-4 * 100.0 ** 0.5
    assert got[3.0].capped == "range"
    assert got[3.0].reached == pytest.approx(S.KNEE_SHARE * top / SIGMA, rel=TOL)
    assert got[3.0].value == pytest.approx((S.KNEE_SHARE * top / 2e-4) ** 2, rel=TOL)


def test_a_saturating_effect_is_capped_before_its_plateau():
    grid = np.geomspace(1e-3, 1.0, 30)
    d = 5e-3 * (1 - np.exp(-grid / 0.02))     # flat past ~0.1 of the range: 6.25x at most
    got = S.invert(grid, d, [3.0, 10.0], SIGMA)
    assert got[3.0].capped is None
    ten = got[10.0]
    assert ten.capped == "saturates" and ten.value < 0.1
    assert ten.reached == pytest.approx(S.KNEE_SHARE * d[-1] / SIGMA, rel=TOL)
    # the cap sits where the displacement first reaches the knee, not at the grid's end (on the plateau)
    assert ten.value == pytest.approx(-0.02 * np.log(1 - S.KNEE_SHARE * d[-1] / 5e-3), rel=0.05)


def test_a_level_below_the_grid_asks_for_a_lower_grid():
    grid = np.geomspace(1.0, 10.0, 5)
    got = S.invert(grid, 1e-3 * grid, [1.0, 10.0], SIGMA)
    assert got[1.0] is None                       # 0.8 mm is below d(1) = 1 mm
    assert got[10.0].value == pytest.approx(8.0, rel=TOL)
    with pytest.raises(ValueError, match="ascending"):
        S.invert(grid[::-1], grid, [1.0], SIGMA)


def test_a_hidden_value_at_or_near_a_bound_is_refused(model):
    damping = _cand(model, "damping")             # 0 .. 200 /s, off 0
    S.check_inside(damping, [180.0])              # 10% of the span from the bound: allowed
    for clipped in (200.0, 181.0, 250.0):         # the old generator's clip, just past the margin, beyond
        with pytest.raises(ConfigError, match="could not bracket"):
            S.check_inside(damping, [clipped])
    friction = _cand(model, "hand_friction")      # 0 .. 10, off 1: the margin is per side
    S.check_inside(friction, [0.1])
    with pytest.raises(ConfigError, match="hand.friction_scale = 0.05"):
        S.check_inside(friction, [0.05])
    tilt = _cand(model, "gravity_tilt")           # every parameter is checked, not the first only
    with pytest.raises(ConfigError, match="gravity tilt y"):
        S.check_inside(tilt, [0.01, -0.149])
    sign, span = S.admissible_span(damping)
    assert sign == 1.0 and span == pytest.approx(180.0, rel=TOL)


def test_a_clipped_strength_is_refused_before_anything_is_simulated(model, tmp_path, monkeypatch):
    from crosshand.diagnose.benchmark import generate as G

    def no_simulation(*a, **k):
        raise AssertionError("simulated a dataset whose hidden value the fit cannot bracket")

    monkeypatch.setattr(G, "simulate_worlds", no_simulation)
    spec = G.DatasetSpec("damping_10x_s0", 1, hidden=[("damping", 10.0)], families=["press", "push_slide"],
                         n_frames=10)
    with pytest.raises(ConfigError, match="damping.rate = 200 lies outside"):
        G.write_dataset(model, spec, {("damping", 10.0): 200.0}, tmp_path / "data", tmp_path / "labels",
                        G.RigConfig(), 0.02, G.BenchPrior())
    assert not (tmp_path / "labels").exists()


def _fake_worlds(monkeypatch, key, metres_per_unit):
    """simulate_worlds stand-in: one particle per world whose x is metres_per_unit x the parameter
    `key` (so displacement = metres_per_unit x |strength - off|), counting the batched runs."""
    from crosshand.diagnose.benchmark import generate as G

    runs = []

    def fake(model, worlds, frame_dt, params, extra=None):
        runs.append(len(params))
        out = []
        for p in params:
            x = np.zeros((2, 1, 3))
            x[1, 0, 0] = metres_per_unit * float(p.get(key, 0.0))
            out.append([x for _ in worlds])
        return None, out

    monkeypatch.setattr(G, "simulate_worlds", fake)
    return runs


@pytest.mark.parametrize("per_unit, asked, want, capped", [
    (1e-4, 10.0, 80.0, None),                   # 10x at 80 /s: inside
    (1e-5, 10.0, 0.9 * 180.0, "range"),         # 10x needs 800 /s: capped at the knee of the admissible range
])
def test_calibrated_damping_lies_inside_the_fit_range(model, monkeypatch, per_unit, asked, want, capped):
    _fake_worlds(monkeypatch, "damping.rate", per_unit)
    got = S.calibrate(model, "damping", [{}], 0.02, SIGMA, [asked], {})
    st = got[asked]
    assert st.value == pytest.approx(want, rel=1e-9) and st.capped == capped
    assert st.reached == pytest.approx(per_unit * want / SIGMA, rel=1e-9)
    S.check_inside(_cand(model, "damping"), [st.value])


def test_an_effect_with_a_small_natural_scale_extends_the_grid_down(model, monkeypatch):
    # rate-dependent yield: 50 Pa s (1e-3 of its span) moved particles by more than 3x the noise, and
    # the old calibration gave 1x and 3x that lowest strength
    runs = _fake_worlds(monkeypatch, "plasticine.viscosity", 1e-3)     # 1 mm per Pa s
    got = S.calibrate(model, "rate_dependent_yield", [{}], 0.02, SIGMA, [1.0, 3.0], {})
    assert got[1.0].value == pytest.approx(0.8, rel=1e-9) and got[1.0].capped is None
    assert got[3.0].value == pytest.approx(2.4, rel=1e-9)
    assert len(runs) == 2                          # the grid and one extension down


def test_a_capped_dataset_counts_at_the_level_it_reached():
    from crosshand.diagnose.benchmark.run import score

    def row(name, effect, asked, reached, capped):
        lv = {effect: {"asked": asked, "value": 1.0, "reached": reached, "capped": capped}}
        return {"label": {"name": name, "hidden": [[effect, asked]], "outside": None, "values": {}, "levels": lv},
                "answer": "x", "accepted": [effect], "top1": effect, "top1_accepted": effect, "correct_accepted": True,
                "error_fall": None, "true_ratio": None, "recovery": None, "localised": None, "cost_s": 1.0,
                "log": [], "error": None}

    fig = score([row("damping_10x_s0", "damping", 10.0, 7.9, "range"),
                 row("gravity_scale_10x_s0", "gravity_scale", 10.0, 2.1, "range"),
                 row("gravity_scale_3x_s0", "gravity_scale", 3.0, 2.1, "range"),
                 row("hardening_3x_s0", "hardening", 3.0, 3.0, None)])
    assert fig["attribution_top1_10x"] == "1.00 (1/1)"       # 7.9x still nearest 10x
    assert fig["attribution_top1_3x"] == "1.00 (3/3)"        # 2.1x is a 3x dataset, whatever was asked
    assert fig["strength_capped"].startswith("3 (damping_10x_s0: damping asked 10x, reached 7.9x (range), "
                                             "counted at 10x; gravity_scale_10x_s0: gravity_scale asked 10x, "
                                             "reached 2.1x (range), counted at 3x;")
    assert S.level_bin(0.5) == 1.0 and S.level_bin(1.8) == 3.0 and S.level_bin(5.4) == 3.0 and S.level_bin(5.6) == 10.0


def test_a_two_sided_effect_is_calibrated_on_the_side_that_reaches_farther(model, monkeypatch):
    # gravity g: +-40% of 9.81; here a weaker gravity moves particles 3x as far as a stronger one
    from crosshand.diagnose.benchmark import generate as G

    g0 = 9.81

    def fake(model, worlds, frame_dt, params, extra=None):
        out = []
        for p in params:
            x = np.zeros((2, 1, 3))
            dg = float(p["gravity.g"]) - g0
            x[1, 0, 0] = 1e-3 * (dg if dg > 0 else 3 * dg)
            out.append([x])
        return None, out

    monkeypatch.setattr(G, "simulate_worlds", fake)
    got = S.calibrate(model, "gravity_scale", [{}], 0.02, SIGMA, [3.0], {})[3.0]
    assert got.value == pytest.approx(g0 - 3 * SIGMA / 3e-3, rel=1e-9) and got.capped is None
    assert [s for s, _ in S.admissible_sides(_cand(model, "gravity_scale"))] == [1.0, -1.0] or \
        [s for s, _ in S.admissible_sides(_cand(model, "gravity_scale"))] == [-1.0, 1.0]
    assert [s for s, _ in S.admissible_sides(_cand(model, "hand_friction"))] == [1.0]   # 0 .. 10, off 1
