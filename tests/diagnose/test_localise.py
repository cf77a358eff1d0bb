"""Localise on synthetic residual fields whose region, phase and temporal signature are known."""
import numpy as np
import pytest

from crosshand.diagnose import localise as L
from crosshand.diagnose.compare import Comparison, EpisodeComparison, FrameResiduals
from crosshand.diagnose.noise_floor import NoiseFloor

SIGMA = 0.001
# the hand's centre height per frame: coming down from high (approach: frames 0-3), down onto the
# object (load: 4-5), still (hold: 6-7), up (release: 8), gone (relax: 9-11)
HAND_Z = np.array([0.08, 0.075, 0.07, 0.065, 0.05, 0.035, 0.035, 0.035, 0.05, 0.065, 0.08, 0.08])
IN_CONTACT = np.array([False] * 4 + [True] * 5 + [False] * 3)
PHASE = ["approach"] * 4 + ["load"] * 2 + ["hold"] * 2 + ["release"] + ["relax"] * 3


def _episode(rng, extra, region_noise=None, n=60):
    """Per frame n points in each region (near hand: 5 mm from the hand; near floor: 2 mm up; free
    surface: 15 mm up, 30 mm from the hand), residuals N(0, sigma) times the region's noise factor,
    plus extra[(region, phase)] [m] on that cell's points."""
    region_noise = region_noise or {}
    frames = []
    T = len(HAND_Z)
    for t in range(T):
        pts, hd, res = [], [], []
        for r, (z, d) in enumerate([(0.02, 0.005), (0.002, 0.03), (0.015, 0.03)]):
            xy = rng.uniform(-0.02, 0.02, (n, 2))
            pts.append(np.column_stack([xy, np.full(n, z)]))
            hd.append(np.full(n, d))
            e = rng.normal(0.0, SIGMA * region_noise.get(L.REGIONS[r], 1.0), n)
            res.append(e + extra.get((L.REGIONS[r], PHASE[t]), 0.0))
        frames.append(FrameResiduals(np.concatenate(pts), np.concatenate(res), np.concatenate(hd), None))
    hand = np.zeros((T, 4, 3))
    hand[:, :, 2] = HAND_Z[:, None]
    gap = np.where(IN_CONTACT, 0.002, 0.03)
    rms = np.array([np.sqrt(np.mean(f.residual ** 2)) for f in frames])
    speed = np.zeros(T)
    speed[1:] = np.abs(np.diff(HAND_Z)) / 0.02
    return EpisodeComparison("ep", frames, rms, np.abs(rms), np.full(T, np.nan), np.full(T, np.nan), speed, gap, hand)


def _comparison(eps):
    return Comparison(eps, NoiseFloor(SIGMA, "test", 0), 0)


def test_phases_follow_the_hand():
    e = _episode(np.random.default_rng(0), {})
    cen = np.stack([f.points.mean(axis=0) for f in e.frames])
    assert L.phases(e.hand_particles, e.hand_gap, cen, L.LocaliseConfig()) == PHASE


@pytest.mark.parametrize("cell", [("near floor", "hold"), ("free surface", "relax"), ("near hand", "load")])
def test_the_flagged_cell_is_where_the_residual_was_put(cell):
    rng = np.random.default_rng(1)
    loc = L.localise(_comparison([_episode(rng, {cell: 2.0 * SIGMA}) for _ in range(2)]))
    top = loc["top"]
    assert (top["region"], top["phase"]) == cell
    # the cell's excess: sqrt(1 + 2^2) floors (an offset of 2 sigma on unit noise); its 240 points
    # give the RMS a relative standard error of ~1/sqrt(2 x 240) x (a few): 10% covers it
    assert top["excess"] == pytest.approx(np.sqrt(5.0), rel=0.1)
    assert top["direction"] == "measured outside the prediction"
    # every other observed cell holds noise only: ~1 floor
    others = [v["excess"] for k, v in loc["table"].items() if v["excess"] is not None and k != "|".join(cell)]
    assert max(others) < 1.25


def test_a_noisier_region_does_not_outrank_the_effect():
    # near the hand the replay leaves twice the floor everywhere, at rest too (occlusion, the hand
    # proxies); the missing effect raises the near-floor cells after the contact to sqrt(1 + 1.6^2)
    # = 1.9 floors, less than the near-hand cells' 2: the largest excess would name the hand, the
    # largest rise over the region's rest names the floor
    rng = np.random.default_rng(2)
    extra = {("near floor", "hold"): -1.6 * SIGMA, ("near floor", "relax"): -1.6 * SIGMA}
    loc = L.localise(_comparison([_episode(rng, extra, {"near hand": 2.0}) for _ in range(2)]))
    near_hand = max(v["excess"] for k, v in loc["table"].items() if k.startswith("near hand|") and v["n"])
    assert near_hand > loc["table"]["near floor|hold"]["excess"]
    assert loc["top"]["region"] == "near floor"
    assert loc["top"]["phase"] in ("hold", "relax")
    assert loc["top"]["direction"] == "measured inside the prediction"
    # its rise over the rest: 1.9 / ~1.0
    assert loc["top"]["over_rest"] == pytest.approx(np.sqrt(1 + 1.6 ** 2), rel=0.12)


def test_resting_error_of_a_region_without_enough_points_is_the_pooled_one():
    table = {"near hand|approach": {"excess": 5.0, "n": 10}, "near floor|approach": {"excess": 1.0, "n": 300},
             "free surface|approach": {"excess": 2.0, "n": 100}}
    rest = L.resting_by_region(table, min_points=30)
    # near hand: pooled over all approach points, sqrt((10 x 25 + 300 x 1 + 100 x 4) / 410)
    assert rest["near hand"] == pytest.approx(np.sqrt((250 + 300 + 400) / 410), rel=1e-12)
    assert rest["near floor"] == 1.0 and rest["free surface"] == 2.0


@pytest.mark.parametrize("p", [1.0, 2.0])
def test_growth_exponent_of_a_power_law_excess(p):
    # rms^2 = floor^2 + (a (t - t0)^p)^2: the excess above the floor grows as t^p exactly, so the
    # log-log fit returns p to float rounding (the fit is linear in log t)
    t0, floor = 3, 1e-3
    t = np.arange(12)
    ex = np.where(t > t0, 2e-4 * np.maximum(t - t0, 0) ** p, 0.0)
    rms = np.sqrt(floor ** 2 + ex ** 2)
    assert L.growth_exponent(rms, floor, t0) == pytest.approx(p, abs=1e-9)


def test_growth_exponent_needs_three_frames_above_the_floor():
    assert np.isnan(L.growth_exponent(np.full(10, 1e-3), 1e-3, 2))


@pytest.mark.parametrize("lag", [-2, 0, 1, 3])
def test_lagged_correlation_peaks_at_the_latency(lag):
    # the error follows the hand speed `lag` frames later: err[t] = speed[t - lag] (+ a small
    # independent jitter so no other lag correlates perfectly by chance)
    rng = np.random.default_rng(4)
    speed = rng.uniform(0.0, 1.0, 40)
    err = np.roll(speed, lag) + 0.01 * rng.normal(size=40)
    c = L.lagged_correlation(err, speed, 3)
    assert int(np.nanargmax(c)) - 3 == lag
    assert c[lag + 3] > 0.99


def test_one_short_phase_does_not_outrank_a_region_raised_throughout():
    # near the hand one frame (the release) rises to sqrt(1 + 2.2^2) = 2.4 floors; near the floor
    # load, hold and relax (7 of its 8 frames after the approach) rise to sqrt(1 + 1.3^2) = 1.64:
    # pooled, near hand sqrt((7 + 5.84) / 8) = 1.27 floors, near floor sqrt((7 x 2.69 + 1) / 8) =
    # 1.58: the floor is flagged (the largest single cell would name the hand's release)
    rng = np.random.default_rng(5)
    extra = {("near hand", "release"): 2.2 * SIGMA}
    extra.update({("near floor", p): 1.3 * SIGMA for p in ("load", "hold", "relax")})
    loc = L.localise(_comparison([_episode(rng, extra) for _ in range(2)]))
    assert loc["table"]["near hand|release"]["excess"] > 1.3 * loc["table"]["near floor|hold"]["excess"]
    top = loc["top"]
    assert top["region"] == "near floor" and top["phase"] in ("load", "hold", "relax")
    assert top["region_over_rest"] == pytest.approx(np.sqrt((7 * (1 + 1.3 ** 2) + 1) / 8), rel=0.1)
