"""Noise floor, effective sample size and the decision gates: closed forms and error paths."""
import numpy as np
import pytest
from scipy.stats import chi2

from crosshand.core.errors import SchemaError
from crosshand.diagnose import noise_floor as nf
from crosshand.diagnose import stats
from crosshand.diagnose.measured import Measurement


def _static_plane_measurement(sigma, T=4, M=400, seed=0, drift=0.0):
    rng = np.random.default_rng(seed)
    clouds = np.zeros((T, M, 3))
    for t in range(T):
        clouds[t, :, :2] = rng.uniform(-0.02, 0.02, (M, 2))
        clouds[t, :, 2] = 0.02 - drift * t + rng.normal(0, sigma, M)
    hand = np.tile(np.array([[0.0, 0.0, 0.3]]), (T, 10, 1)) + rng.normal(0, 1e-3, (T, 10, 3))
    return Measurement("plane", 0.02, clouds, np.ones((T, M), bool), hand, np.zeros(10, int), ["h"], False, {},
                       np.zeros((0, 3)))


def test_noise_floor_of_a_noisy_plane():
    sigma = 5e-4
    m = _static_plane_measurement(sigma)
    f = nf.estimate(m)
    assert f.source.startswith("static frames")
    # the MAD estimate of a Gaussian scale from n = 1200 points has a relative standard error of
    # about 1.17 / sqrt(n) = 3.4%; the plane through 12 noisy neighbours is accounted for in the
    # sqrt(1 + 1/k) factor; 15% covers 4 standard errors
    assert f.sigma == pytest.approx(sigma, rel=0.15)


def test_noise_floor_does_not_absorb_motion_in_the_static_frames():
    # the object sinks 2 mm per "static" frame (4x the noise), as an unsettled dough does: the
    # scatter about the surface is still the sensor's. A floor from each frame's distance to the
    # other frames' surface alone would hold the drop (about 2.6 mm here, 5x sigma): the plane of
    # a point's nearest neighbours of its own frame does not move with the object
    sigma = 5e-4
    f = nf.estimate(_static_plane_measurement(sigma, drift=2e-3))
    assert f.sigma == pytest.approx(sigma, rel=0.2)


def test_noise_floor_without_static_frames_or_sensor_is_an_error():
    m = _static_plane_measurement(5e-4)
    m.hand[:] = m.clouds[:, :10]          # the hand touches the object from the first frame
    with pytest.raises(SchemaError, match="noise floor"):
        nf.estimate(m)
    m.sensor = {"sigma_a": 1e-3, "sigma_b": 0.0}
    m.camera_eyes = np.array([[0.3, 0.0, 0.3]])
    assert nf.estimate(m).sigma == pytest.approx(1e-3)


def test_held_out_gain_and_its_standard_error():
    g, se = stats.held_out_gain(np.array([1.0, 2.0]), np.array([2.0, 2.0]))
    assert g == pytest.approx(1 - 3 / 4)
    rel = np.array([0.5, 0.0])
    assert se == pytest.approx(np.std(rel, ddof=1) / np.sqrt(2))


def test_delta_bic_penalises_a_parameter():
    assert stats.delta_bic(1.0, 1.0, 1, 100.0) == pytest.approx(np.log(100.0))
    assert stats.delta_bic(0.5, 1.0, 1, 100.0) == pytest.approx(100 * np.log(0.5) + np.log(100))


def test_effective_sample_size_of_white_and_smooth_residuals():
    rng = np.random.default_rng(1)
    pts = [rng.uniform(0, 0.04, (300, 3)) for _ in range(6)]
    white = [[(p, rng.normal(size=len(p))) for p in pts]]
    smooth = [[(p, np.sin(p[:, 0] / 0.01)) for p in pts]]   # one field, the same in every frame
    w = stats.effective_sample_size(white)
    s = stats.effective_sample_size(smooth)
    assert w["n"] == s["n"] == 1800
    assert w["n_eff"] > 0.5 * w["n"]                # white noise: nearly every point counts
    assert s["n_eff"] < 0.1 * s["n"]                # a smooth persistent field: few independent pieces
    assert s["lag1_correlation"] > 0.9


def test_gates():
    cfg = stats.GateConfig()
    cov = np.diag([1e-4, 1e-4, 1e-4])
    args = dict(theta=np.array([0.0, 0.0, 0.5]), cov=cov, eff_index=[2], base_index=[0, 1], off=np.array([0.0]),
                lo=np.array([-1, -1, 0.0]), hi=np.array([1, 1, 3.0]), region_before=3.0, region_after=1.5, cfg=cfg)
    ok = stats.decide("x", 0.3, 0.05, 4, -10.0, **args)
    assert ok.accepted and all(ok.gates.values())
    assert not stats.decide("x", 0.04, 0.0, 4, -10.0, **args).gates["held_out_gain"]        # < 5%
    assert not stats.decide("x", 0.2, 0.15, 100, -10.0, **args).gates["held_out_gain"]      # < 1.98 s.e.
    assert not stats.decide("x", 0.3, 0.05, 4, 1.0, **args).gates["information_criterion"]
    wide = dict(args, cov=np.diag([1e-4, 1e-4, 1.0]))
    assert not stats.decide("x", 0.3, 0.05, 4, -10.0, **wide).gates["identifiable"]          # interval holds off
    # a saturating effect: the Wald interval holds off, but the likelihood at off is far worse
    lr_gate = float(chi2.ppf(cfg.off_level, 1))                                                    # 3.84
    assert stats.decide("x", 0.3, 0.05, 4, -10.0, **wide, lr_off=1.01 * lr_gate).gates["identifiable"]
    assert not stats.decide("x", 0.3, 0.05, 4, -10.0, **wide, lr_off=0.99 * lr_gate).gates["identifiable"]
    assert stats.off_likelihood_ratio(1.0, np.e, 7.0) == pytest.approx(7.0, rel=1e-12)  # n_eff ln(L0 / Lc)
    stuck = dict(args, theta=np.array([0.0, 0.0, 3.0]))
    assert not stats.decide("x", 0.3, 0.05, 4, -10.0, **stuck).gates["identifiable"]         # at the bound
    assert not stats.decide("x", 0.3, 0.05, 4, -10.0, **stuck, lr_off=100.0).gates["identifiable"]  # ... whatever the LR
    c = np.array([[1e-4, 0, 0.99e-4], [0, 1e-4, 0], [0.99e-4, 0, 1e-4]])
    assert not stats.decide("x", 0.3, 0.05, 4, -10.0, **dict(args, cov=c)).gates["identifiable"]  # collinear
    assert not stats.decide("x", 0.3, 0.05, 4, -10.0, **dict(args, region_after=3.5)).gates["flagged_region_improves"]


def _hand_measurement(centres):
    """Two links of 10 particles each around per-frame centres [T, 2, 3], over a 4 cm object."""
    T = len(centres)
    rng = np.random.default_rng(2)
    offs = rng.normal(0, 1e-3, (10, 3))
    hand = np.concatenate([centres[:, k, None, :] + offs[None] for k in range(2)], axis=1)
    obj = np.tile(rng.uniform([-0.02, -0.02, 0], [0.02, 0.02, 0.02], (50, 3)), (T, 1, 1))
    return Measurement("h", 0.02, obj, np.ones((T, 50), bool), hand, np.repeat([0, 1], 10), ["a", "b"], False, {},
                       np.zeros((0, 3)))


def test_action_kind_and_the_stratified_split():
    from crosshand.diagnose.attribute import split
    from crosshand.diagnose.measured import action_kind

    T = 6
    base = np.zeros((T, 2, 3))
    base[:, 0, 0], base[:, 1, 0] = -0.01, 0.01
    press = base.copy()
    press[:, :, 2] = np.linspace(0.04, 0.01, T)[:, None]
    push = press.copy()
    push[:, :, 0] += np.linspace(0, 0.015, T)[:, None]
    pinch = press.copy()
    pinch[:, 0, 0] += np.linspace(0, 0.006, T)
    pinch[:, 1, 0] -= np.linspace(0, 0.006, T)
    kinds = [action_kind(_hand_measurement(c)) for c in (press, push, pinch, push, press)]
    assert kinds == ["vertical", "horizontal", "grasp", "horizontal", "vertical"]
    cal, held = split(kinds)
    assert cal == [0, 1, 2] and held == [3, 4]     # the first of each kind calibrates


def test_stratified_standard_error():
    # two kinds: the effect helps one kind by 1.0 in both of its episodes, the other by 0:
    # between-kind spread is design, so the stratified error is 0 where the plain one is large
    loss_0 = np.array([2.0, 2.0, 2.0, 2.0])
    loss_c = np.array([1.0, 1.0, 2.0, 2.0])
    g, se_plain = stats.held_out_gain(loss_c, loss_0)
    g2, se_strat = stats.held_out_gain(loss_c, loss_0, ["push", "push", "press", "press"])
    assert g == g2 == pytest.approx(0.25)
    assert se_plain > 0.1 and se_strat == pytest.approx(0.0, abs=1e-12)


def test_standard_error_of_the_gain_is_that_of_a_ratio():
    # episodes of different sizes that gain the same share agree exactly: the ratio estimator's
    # error is 0, although the loss differences themselves (1 and 3) spread
    loss_0 = np.array([2.0, 6.0, 4.0])
    loss_c = 0.5 * loss_0
    g, se = stats.held_out_gain(loss_c, loss_0)
    assert g == pytest.approx(0.5) and se == pytest.approx(0.0, abs=1e-12)
    # closed form with unequal shares: d = (1, 0), L_0 = (2, 4): R = 1/6, u = d - R L_0 = (2/3, -2/3),
    # se = sqrt(n / (n - 1) sum u^2) / sum L_0 = sqrt(2 * 8 / 9) / 6
    g, se = stats.held_out_gain(np.array([1.0, 4.0]), np.array([2.0, 4.0]))
    assert g == pytest.approx(1 / 6) and se == pytest.approx(np.sqrt(16 / 9) / 6)


def test_degrees_of_freedom_of_the_gain():
    assert stats.gain_degrees_of_freedom(4) == 3
    # a ratio per kind: two kinds of two episodes leave 2, of three episodes 4
    assert stats.gain_degrees_of_freedom(4, ["a", "b", "a", "b"]) == 2
    assert stats.gain_degrees_of_freedom(6, ["a", "b"] * 3) == 4
    # a kind of one episode borrows the others' spread and adds nothing
    assert stats.gain_degrees_of_freedom(4, ["a", "a", "a", "b"]) == 2
    assert stats.gain_degrees_of_freedom(2, ["a", "b"]) == 1      # all singletons: the plain estimator
    assert stats.gain_degrees_of_freedom(1) == 0


def test_the_gain_gate_is_a_student_t_test():
    from scipy.stats import t

    cfg = stats.GateConfig()
    assert stats.gain_threshold(0.1, 2, cfg) == pytest.approx(0.1 * 4.302652729749464)   # t_{0.975, 2}
    assert stats.gain_threshold(0.1, 10 ** 6, cfg) == pytest.approx(0.196, rel=1e-3)       # the normal 1.96
    assert stats.gain_threshold(0.001, 4, cfg) == cfg.min_gain
    assert stats.gain_threshold(0.1, 0, cfg) == float("inf")
    # the size of the test: under the null (a gain of mean 0, its standard error estimated from
    # nu degrees of freedom) gain / se is t_nu, so "2 s.e." passes a chance gain 9% of the time at
    # nu = 2 (0.5 (1 - 2 / sqrt(6)), closed form), the t-quantile gate 2.5%
    assert t.sf(2.0, 2) == pytest.approx(0.5 * (1 - 2 / np.sqrt(6)))
    assert t.sf(stats.gain_threshold(1.0, 2, cfg), 2) == pytest.approx(0.025)


def test_the_null_dataset_that_two_standard_errors_accepted_is_rejected():
    # measured on the benchmark's tiny null dataset (no hidden effect): four held-out episodes in
    # two action kinds, an extrinsic offset "gained" 0.171 with a standard error of 0.083; it passed
    # max(5%, 2 s.e.) = 0.166. The floor friction of the 10x dataset gained 0.629 at 0.061.
    cfg = stats.GateConfig()
    dof = stats.gain_degrees_of_freedom(4, ["vertical", "horizontal", "vertical", "horizontal"])
    args = dict(theta=np.array([0.0, 0.0, 0.5]), cov=np.diag([1e-4, 1e-4, 1e-4]), eff_index=[2], base_index=[0, 1],
                off=np.array([0.0]), lo=np.array([-1, -1, 0.0]), hi=np.array([1, 1, 3.0]), region_before=1.38,
                region_after=1.12, cfg=cfg)
    null_gain, null_se = 0.1713433059251079, 0.0825536461088068
    assert null_gain >= max(0.05, 2 * null_se)                          # the old gate's false positive
    d = stats.decide("extrinsic_offset", null_gain, null_se, dof, -133.0, **args)
    assert not d.gates["held_out_gain"] and not d.accepted
    assert d.figures["gain_threshold"] == pytest.approx(4.3027 * null_se, rel=1e-4)
    true = stats.decide("floor_friction", 0.6288320362524403, 0.06076977675837275, dof, -977.0, **args)
    assert true.accepted



def test_a_stronger_unidentifiable_candidate_holds_a_weaker_one_back():
    """Accepting a weaker candidate while a stronger one fails only identifiability would name a
    wrong effect (the demo: extrinsic offset accepted while floor friction, fitted at its bound,
    explained more): attribute accepts nothing in that round."""
    from crosshand.diagnose.attribute import stronger_unidentifiable

    def dec(name, gain, failed=()):
        gates = {"held_out_gain": True, "information_criterion": True, "identifiable": True,
                 "flagged_region_improves": True}
        gates.update({k: False for k in failed})
        return stats.Decision(name, not failed, gates, {"held_out_gain": gain})

    weak, strong = dec("offset", 0.27), dec("friction", 0.63, ["identifiable"])
    assert [d.candidate for d in stronger_unidentifiable([weak, strong])] == ["friction"]
    assert stronger_unidentifiable([dec("offset", 0.7), strong]) == []                     # the passing one is stronger
    assert stronger_unidentifiable([weak, dec("f", 0.63, ["identifiable", "held_out_gain"])]) == []  # fails more
    assert stronger_unidentifiable([strong]) == []                                          # nothing accepted anyway


def _identifiability_args(**kw):
    cfg = stats.GateConfig()
    args = dict(theta=np.array([0.0, 0.0, 0.5]), cov=np.diag([1e-4, 1e-4, 1e-4]), eff_index=[2], base_index=[0, 1],
                off=np.array([0.0]), lo=np.array([-1, -1, 0.0]), hi=np.array([1, 1, 3.0]), region_before=3.0,
                region_after=1.5, cfg=cfg, names=["E", "yield", "mu"])
    args.update(kw)
    return args


def test_the_identifiability_log_names_the_arm_that_failed_with_its_statistics():
    """Each arm fails alone, and the decision's record says which one, with the numbers behind it
    (a log that only said "identifiable" could not tell a wide interval from a bound or a trade-off)."""
    ok = stats.decide("x", 0.3, 0.05, 4, -10.0, **_identifiability_args())
    arms = ok.figures["identifiability"]
    assert ok.accepted and arms["failed"] == []
    # sd 0.01 each, no covariance: the Wald interval 0.5 +- 2 x 0.01, no correlation
    assert arms["off_value"]["wald_interval"] == [[pytest.approx(0.48)], [pytest.approx(0.52)]]
    assert arms["collinearity"]["max_abs_correlation"] == 0.0 and not arms["bound"]["stuck"]

    wide = stats.decide("x", 0.3, 0.05, 4, -10.0, **_identifiability_args(cov=np.diag([1e-4, 1e-4, 1.0])), lr_off=2.0)
    a = wide.figures["identifiability"]
    assert not wide.gates["identifiable"] and len(a["failed"]) == 1
    assert a["failed"][0].startswith("interval holds the off value")
    assert "mu [-1.5, 2.5] holds 0" in a["failed"][0] and "2 < 3.84" in a["failed"][0]   # 0.5 +- 2 x 1
    assert wide.reason == f"failed: identifiable ({a['failed'][0]})"
    assert not a["off_value"]["excluded"] and a["off_value"]["likelihood_ratio"] == 2.0

    # at the upper bound with a profile still falling there: stuck (the verdict's statistics logged)
    verdict = {"verdict": "past bound", "bound": 3.0, "slope_likelihood_ratio": 12.0, "bound_likelihood_ratio": 0.0,
               "threshold": 3.84, "interval": [2.9, 3.0], "one_sided": None}
    stuck = stats.decide("x", 0.3, 0.05, 4, -10.0, **_identifiability_args(theta=np.array([0.0, 0.0, 3.0])),
                         bound_verdicts=[verdict])
    a = stuck.figures["identifiability"]
    assert not stuck.gates["identifiable"] and len(a["failed"]) == 1
    assert a["failed"][0].startswith("stuck at a bound: mu = 3.0 (past bound") and "12" in a["failed"][0]
    assert a["bound"]["at_bound"] == [{"parameter": "mu", "verdict": "past bound", "stuck": True, "bound": 3.0,
                                       "slope_likelihood_ratio": 12.0, "bound_likelihood_ratio": 0.0, "threshold": 3.84}]
    # the same fit on a plateau is at its bound but not stuck, and nothing is reported failed
    flat = stats.decide("x", 0.3, 0.05, 4, -10.0, **_identifiability_args(theta=np.array([0.0, 0.0, 3.0])),
                        bound_verdicts=[{**verdict, "verdict": "plateau", "one_sided": "lower bound"}])
    assert flat.gates["identifiable"] and flat.figures["identifiability"]["failed"] == []
    assert flat.figures["identifiability"]["bound"]["at_bound"][0]["stuck"] is False

    # correlation 0.97 of mu with the yield stress (index 1), none with E: the pair and |r| are logged
    c = np.array([[1e-4, 0, 0], [0, 1e-4, -0.97e-4], [0, -0.97e-4, 1e-4]])
    col = stats.decide("x", 0.3, 0.05, 4, -10.0, **_identifiability_args(cov=c))
    a = col.figures["identifiability"]
    assert not col.gates["identifiable"] and len(a["failed"]) == 1
    assert a["collinearity"]["pair"] == ["mu", "yield"] and a["collinearity"]["max_abs_correlation"] == pytest.approx(0.97)
    assert a["failed"][0] == "collinear with a base parameter: |corr(mu, yield)| = 0.970 >= 0.95"

    # several arms at once: each named, in the gate's order (s.e. 100 on a range of 3: the Wald
    # interval also reaches the bound, and no profile was given, so the bound arm fails as well)
    both = stats.decide("x", 0.3, 0.05, 4, -10.0, **_identifiability_args(cov=np.array(
        [[1e-4, 0, 0], [0, 1e-4, -0.97], [0, -0.97, 1e4]])))
    assert [f.split(":")[0] for f in both.figures["identifiability"]["failed"]] == [
        "interval holds the off value", "stuck at a bound", "collinear with a base parameter"]
    # other gates keep their plain names in the reason
    assert stats.decide("x", 0.01, 0.0, 4, -10.0, **_identifiability_args()).reason == "failed: held_out_gain"


def test_a_fit_that_trades_one_kind_of_action_for_another_is_refused():
    # the held-out losses of hand friction on the out-of-library swelling (benchmark size small):
    # every push-slide better, every press worse, the pooled gain 0.077 over its gate 0.067
    before = np.array([5.82, 6.16, 0.97, 6.77, 5.99, 7.53])
    after = np.array([5.93, 5.03, 1.51, 5.56, 6.12, 6.53])
    strata = ["vertical", "horizontal"] * 3
    g = stats.kind_gains(after, before, strata)
    assert g["vertical"] == pytest.approx(1 - (5.93 + 1.51 + 6.12) / (5.82 + 0.97 + 5.99), rel=1e-12)
    assert g["horizontal"] == pytest.approx(1 - (5.03 + 5.56 + 6.53) / (6.16 + 6.77 + 7.53), rel=1e-12)
    args = _identifiability_args()
    d = stats.decide("hand_friction", 0.077, 0.024, 4, -7.6, **args, kinds=g)
    assert not d.accepted and not d.gates["no_action_kind_worse"]
    assert "no_action_kind_worse (vertical -0.061 < -0.05)" in d.reason
    assert d.figures["kind_gains"] == g
    # a kind the effect does not touch may lose a little (less than the relevance floor); one kind
    # alone is the pooled gate's business
    assert stats.decide("x", 0.3, 0.05, 4, -10.0, **args, kinds={"a": -0.04, "b": 0.5}).accepted
    assert "no_action_kind_worse" not in stats.decide("x", 0.3, 0.05, 4, -10.0, **args, kinds={"a": -0.5}).gates
