"""Structured residual or noise: the coherent part and its sign-flip test on synthetic residual fields.

Closed forms: white noise of any RMS has a coherent part of mean 0 whose sign-flip spread is the
formula's; a constant offset c has exactly c^2 whatever the noise; a smooth field's coherent part
is its mean square. And the decision the diagnosis takes from them: a smooth field after the hand
acts is "structured", white noise of the same RMS is not, nor is a field that was already there
before the hand acted, nor one a tenth of the threshold (the null dataset's size).
"""
import numpy as np
import pytest

from crosshand.diagnose import structure as S
from crosshand.diagnose.attribute import AttributeConfig, _answer, structured
from crosshand.diagnose.compare import Comparison, EpisodeComparison, FrameResiduals
from crosshand.diagnose.localise import localise
from crosshand.diagnose.noise_floor import NoiseFloor

SIGMA = 0.001


def _cloud(rng, n=600):
    """A 4 x 4 x 2 cm slab's surface-like cloud: points uniform in the box (spacing ~2 mm)."""
    return rng.uniform([-0.02, -0.02, 0.0], [0.02, 0.02, 0.02], (n, 3))


def test_white_noise_has_no_coherent_part_whatever_its_rms():
    rng = np.random.default_rng(0)
    for rms in (1.0, 5.0):
        c = S.pooled(S.frame_coherence(p, rms * rng.normal(size=len(p))) for p in [_cloud(rng) for _ in range(10)])
        # E[S] = 0; |z| is a standard normal deviate under the null (the sign-flip distribution's
        # own standard deviation): 4 covers it at 6e-5
        assert abs(c.z) < 4.0, c.to_json()
        # the mean square of the whole is the noise's (6000 points: 2% s.e. of a mean square), none of it coherent
        assert c.total_ms == pytest.approx(rms ** 2, rel=0.1)
        assert abs(c.coherent_ms) < 0.05 * rms ** 2


def test_the_sign_flip_variance_is_that_of_random_signs():
    # V is exact for independent random signs conditional on |r|: 4000 sign draws of one frame,
    # their S's standard deviation within 5 x its own relative s.e. (1 / sqrt(2 x 4000) = 1.1%)
    rng = np.random.default_rng(1)
    p = _cloud(rng, 300)
    r = rng.standard_t(3, len(p))                       # heavy tails: the test does not assume Gaussian noise
    base = S.frame_coherence(p, r)
    pairs = S.neighbour_pairs(p)
    a, b = pairs[:, 0], pairs[:, 1]
    deg = np.bincount(np.concatenate([a, b]), minlength=len(p)).astype(float)
    w = 1.0 / deg[a] + 1.0 / deg[b]
    flips = rng.choice([-1.0, 1.0], (4000, len(p)))
    draws = np.array([np.sum(w * (f * r)[a] * (f * r)[b]) for f in flips])
    assert np.std(draws) == pytest.approx(np.sqrt(base.V), rel=0.06)
    assert abs(np.mean(draws)) < 5 * np.sqrt(base.V / 4000)
    # and S itself is the neighbour covariance sum_i r_i mean_{j in N(i)} r_j
    nb = [[] for _ in p]
    for x, y in pairs:
        nb[x].append(y)
        nb[y].append(x)
    direct = sum(r[i] * np.mean(r[js]) for i, js in enumerate(nb) if js)
    assert base.S == pytest.approx(direct, rel=1e-10)     # two summation orders of the same float sum


def test_a_constant_offset_is_its_square_whatever_the_noise():
    # S = c^2 sum_pairs w + c sum_pairs w (n_a + n_b) + sum_pairs w n_a n_b and sum_pairs w = M, so
    # E[S / M] = c^2; its spread for unit noise and M = 6000 points of ~20 neighbours is about
    # sqrt(4 c^2 / M + 1 / (10 M)) = 0.05 at c = 2: 0.25 (5 s.e.) covers it
    rng = np.random.default_rng(2)
    c = S.pooled(S.frame_coherence(p, 2.0 + rng.normal(size=len(p))) for p in [_cloud(rng) for _ in range(10)])
    assert c.coherent_ms == pytest.approx(4.0, abs=0.25)
    assert c.total_ms - c.coherent_ms == pytest.approx(1.0, abs=0.1)      # the white part: the noise's variance
    noiseless = S.frame_coherence(_cloud(rng), np.full(600, 2.0))
    assert noiseless.coherent_ms == pytest.approx(4.0, rel=1e-12)


def test_a_smooth_field_is_coherent_and_white_noise_of_the_same_rms_is_not():
    # a field of 12 cm wavelength over the 4 cm slab; neighbourhoods are h ~ 5 mm across. The
    # neighbours' mean of s is s + (1/2) lap(s) E[dx^2] = s (1 - k^2 h^2 / 5) for k = 2 pi / 0.12
    # along x and y (E[dx^2] = h^2 / 5 in a ball): 1.5% low. The noise's share of the estimate has
    # an s.e. of about sqrt(4 ms / M) = 0.03 of it (M = 3600): 10% covers both
    rng = np.random.default_rng(3)
    clouds = [_cloud(rng) for _ in range(6)]
    k = 2 * np.pi / 0.12
    field = [2.0 * np.sin(k * p[:, 0] + 0.5) * np.cos(k * p[:, 1]) for p in clouds]
    rms = np.sqrt(np.mean(np.concatenate(field) ** 2))
    smooth = S.pooled(S.frame_coherence(p, f + rng.normal(size=len(p))) for p, f in zip(clouds, field))
    white = S.pooled(S.frame_coherence(p, np.sqrt(rms ** 2 + 1) * rng.normal(size=len(p))) for p in clouds)
    assert smooth.total_ms == pytest.approx(white.total_ms, rel=0.15)      # the same RMS
    assert smooth.coherent_ms == pytest.approx(rms ** 2, rel=0.1)
    assert smooth.z > 20 and abs(white.z) < 4


# -- the decision, through localise: hand coming down (approach: frames 0-3), then acting ----------

HAND_Z = np.array([0.08, 0.075, 0.07, 0.065, 0.05, 0.035, 0.035, 0.035, 0.05, 0.065, 0.08, 0.08])
IN_CONTACT = np.array([False] * 4 + [True] * 5 + [False] * 3)


def _episode(rng, residual):
    """residual(points, t) -> [M] in noise floors; unit white noise is added to it."""
    T = len(HAND_Z)
    frames = []
    for t in range(T):
        p = _cloud(rng, 400)
        r = SIGMA * (residual(p, t) + rng.normal(size=len(p)))
        frames.append(FrameResiduals(p, r, np.linalg.norm(p - [0, 0, HAND_Z[t]], axis=1), None))
    hand = np.zeros((T, 4, 3))
    hand[:, :, 2] = HAND_Z[:, None]
    rms = np.array([np.sqrt(np.mean(f.residual ** 2)) for f in frames])
    speed = np.zeros(T)
    speed[1:] = np.abs(np.diff(HAND_Z)) / 0.02
    return EpisodeComparison("ep", frames, rms, np.abs(rms), np.full(T, np.nan), np.full(T, np.nan), speed,
                             np.where(IN_CONTACT, 0.002, 0.03), hand)


def _loc(residual, seed=0):
    rng = np.random.default_rng(seed)
    return localise(Comparison([_episode(rng, residual) for _ in range(3)], NoiseFloor(SIGMA, "test", 0), 0))


def _spread(amplitude, start=4):
    """A swelling-like field: outward from the centre, growing from frame `start` (the hand acts),
    the same in every region and phase after it."""
    return lambda p, t: amplitude * max(t - start + 1, 0) / 8 * (p[:, 0] + p[:, 1]) / 0.02


def _spread_ms(amplitude):
    """The spreading field's mean square over the acting frames 4-11, closed form: x, y uniform on
    +-2 cm give E[((x + y) / 0.02)^2] = 2/3, the ramp (1..8) / 8 a mean square of 204 / 512. A
    linear field is its own neighbours' mean (no curvature), so the coherent part estimates this
    up to the cloud's edges, whose one-sided neighbourhoods pull it in (a few %), and the Huber
    clip at 3 floors (the field reaches 4 at amplitude 2): 15%."""
    return amplitude ** 2 * (2 / 3) * (204 / 512)


def test_a_spreading_field_after_the_hand_acts_is_an_unexplained_residual():
    cfg = AttributeConfig()
    loc = _loc(_spread(2.0))
    st = loc["structure"]
    assert st["acting"]["coherent_ms"] == pytest.approx(_spread_ms(2.0), rel=0.15)
    assert abs(st["rest"]["z"]) < 4                      # nothing coherent before the hand acts
    assert structured(loc, cfg)
    answer = _answer([], loc, cfg, [])
    assert answer.startswith("unexplained residual, ") and "no library effect passes the gates" in answer
    # an accepted effect is the answer, not "unexplained"
    assert not _answer([(type("C", (), {"name": "damping", "k": 1, "params": []})(), None)], loc, cfg, [],
                       [{}]).count("unexplained")


def test_white_noise_of_the_same_rms_after_the_hand_acts_is_not_structured():
    # the spreading field's RMS after the hand acts, as white noise (a floor estimated too low):
    # its excess over the floor is the same, its coherent part none
    cfg = AttributeConfig()
    field = _loc(_spread(2.0))
    excess = np.sqrt(field["structure"]["acting"]["total_ms"] - 1.0)
    loc = _loc(lambda p, t: (excess * np.random.default_rng(t).normal(size=len(p))) if t >= 4 else 0.0 * p[:, 0])
    assert loc["structure"]["acting"]["total_ms"] == pytest.approx(field["structure"]["acting"]["total_ms"], rel=0.15)
    assert abs(loc["structure"]["acting"]["z"]) < cfg.unexplained_z
    assert not structured(loc, cfg)
    assert _answer([], loc, cfg, []).startswith("no confident answer")


def test_a_field_there_before_the_hand_acts_is_not_blamed_on_the_action():
    # the same coherent field in every frame (a sensor's correlated error, the fill's): it rises
    # not at all after the hand acts
    cfg = AttributeConfig()
    loc = _loc(lambda p, t: 1.5 * (p[:, 0] + p[:, 1]) / 0.02)
    st = loc["structure"]
    assert st["acting"]["z"] > cfg.unexplained_z and st["rest"]["coherent_ms"] > 4 * cfg.unexplained_coherent
    assert not structured(loc, cfg)


def test_a_coherent_part_of_the_null_datasets_size_is_not_structured():
    # the benchmark's null dataset after the base refit: coherent mean square 0.029 floor^2 after the
    # hand acts, significant (z 6.4) yet a tenth of the threshold. The spreading field at amplitude
    # 0.35 has that mean square (0.033) and its z is as significant: not structured
    cfg = AttributeConfig()
    small = _loc(_spread(0.35))
    assert small["structure"]["acting"]["coherent_ms"] == pytest.approx(_spread_ms(0.35), rel=0.15)
    assert small["structure"]["acting"]["z"] > cfg.unexplained_z
    assert not structured(small, cfg)
    # the rule switches at the threshold's mean square, not elsewhere: 0.8 and 1.2 x it
    below, above = (np.sqrt(f * cfg.unexplained_coherent / _spread_ms(1.0)) for f in (0.8, 1.2))
    assert not structured(_loc(_spread(below)), cfg)
    assert structured(_loc(_spread(above)), cfg)
