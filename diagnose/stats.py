"""Statistics of the decision: effective sample size, information criterion, gates.

Residuals of one model are correlated in space (a misfit is a smooth field over the surface) and in
time (it persists over frames), so n measured points carry fewer independent pieces of information.
n_eff = sum over frames of M_t min(1, (d / l)^2) times (1 - rho) / (1 + rho): l the spatial
correlation length (where the residual correlation of point pairs falls below 1/e), d the cloud's
mean nearest-neighbour spacing, rho the lag-one correlation of residuals at matching points of
consecutive frames (the AR(1) factor). The information criterion is BIC on n_eff:
dBIC = n_eff ln(L_c / L_0) + k ln(n_eff), L the mean squared residual; the effect is supported when
dBIC < 0.

The held-out gain is a mean over a handful of episodes, so its test is Student's: the gain must
reach t_{0.975, nu} standard errors, nu the degrees of freedom of its standard error (held-out
episodes less one per action kind). "2 s.e." is that test only for many episodes: at nu = 2 (two
kinds of two held-out episodes each) a chance gain passes 2 s.e. 9% of the time, not 2.5%; the
95% quantile there is 4.30 s.e.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.spatial import cKDTree


def correlation_length(frames: Sequence[tuple[np.ndarray, np.ndarray]], max_pairs: int = 20000,
                       seed: int = 0) -> tuple[float, float]:
    """(l, d): spatial correlation length of residuals and mean nearest-neighbour spacing [m].
    frames: (points [M, 3], residual [M]) per frame."""
    rng = np.random.default_rng(seed)
    dists, prods, nn = [], [], []
    for pts, r in frames:
        if len(pts) < 4:
            continue
        rc = r - r.mean()
        var = rc.var()
        if var <= 0:
            continue
        d_nn, _ = cKDTree(pts).query(pts, k=2)
        nn.append(np.mean(d_nn[:, 1]))
        n = min(max_pairs // max(len(frames), 1), len(pts) * (len(pts) - 1) // 2)
        i = rng.integers(0, len(pts), n)
        j = rng.integers(0, len(pts), n)
        keep = i != j
        dists.append(np.linalg.norm(pts[i[keep]] - pts[j[keep]], axis=1))
        prods.append(rc[i[keep]] * rc[j[keep]] / var)
    if not dists:
        return 0.0, 0.0
    d = np.concatenate(dists)
    p = np.concatenate(prods)
    spacing = float(np.mean(nn))
    edges = np.quantile(d, np.linspace(0, 1, 21))
    centres, rho = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (d >= a) & (d < b)
        if sel.sum() > 20:
            centres.append(0.5 * (a + b))
            rho.append(float(np.mean(p[sel])))
    centres, rho = np.array(centres), np.array(rho)
    below = np.flatnonzero(rho < np.exp(-1.0))
    if not below.size:
        return float(centres[-1]), spacing
    k = below[0]
    if k == 0:
        return float(min(centres[0], spacing)), spacing
    # linear interpolation of the crossing
    x0, x1, y0, y1 = centres[k - 1], centres[k], rho[k - 1], rho[k]
    return float(x0 + (np.exp(-1.0) - y0) * (x1 - x0) / (y1 - y0)), spacing


def lag_one_correlation(frames: Sequence[tuple[np.ndarray, np.ndarray]], radius: float) -> float:
    """Correlation of residuals at points of consecutive frames within `radius` of each other."""
    a, b = [], []
    for (p0, r0), (p1, r1) in zip(frames[:-1], frames[1:]):
        if len(p0) == 0 or len(p1) == 0:
            continue
        d, j = cKDTree(p0).query(p1)
        sel = d < radius
        a.append(r1[sel])
        b.append(r0[j[sel]])
    if not a:
        return 0.0
    a, b = np.concatenate(a), np.concatenate(b)
    if len(a) < 10 or a.std() == 0 or b.std() == 0:
        return 0.0
    return float(np.clip(np.corrcoef(a, b)[0, 1], -0.99, 0.99))


def effective_sample_size(episodes: Sequence[Sequence[tuple[np.ndarray, np.ndarray]]]) -> dict[str, float]:
    """n, n_eff and the correlation figures behind it (frames of several episodes)."""
    frames = [f for ep in episodes for f in ep]
    n = int(sum(len(r) for _, r in frames))
    ell, d = correlation_length(frames)
    rho = float(np.mean([lag_one_correlation(list(ep), max(ell, d)) for ep in episodes]))
    spatial = min(1.0, (d / ell) ** 2) if ell > 0 else 1.0
    temporal = (1.0 - max(rho, 0.0)) / (1.0 + max(rho, 0.0))
    return {"n": n, "n_eff": float(max(n * spatial * temporal, 1.0)), "correlation_length_m": ell,
            "spacing_m": d, "lag1_correlation": rho}


def off_likelihood_ratio(loss_c: float, loss_0: float, n_eff: float) -> float:
    """n_eff ln(L_0 / L_c): the (Gaussian, effective-sample) likelihood-ratio statistic of the model
    without the candidate (L_0, its base refitted) against the model with it (L_c)."""
    return float(n_eff * np.log(max(loss_0, 1e-300) / max(loss_c, 1e-300)))


def delta_bic(loss_c: float, loss_0: float, k: int, n_eff: float) -> float:
    return float(n_eff * np.log(max(loss_c, 1e-300) / max(loss_0, 1e-300)) + k * np.log(max(n_eff, 2.0)))


def gain_degrees_of_freedom(n: int, strata: Sequence[str] | None = None) -> int:
    """Degrees of freedom of held_out_gain's standard error over n episodes: n - 1 unstratified
    (one ratio fitted); stratified, sum over kinds of two or more episodes of n_s - 1 (a ratio is
    fitted per kind, and a kind of one episode borrows the others' spread, adding nothing). 0: no
    spread was measured at all."""
    if n < 2:
        return 0
    if strata is None:
        return n - 1
    sizes = [list(strata).count(s_) for s_ in dict.fromkeys(strata)]
    multi = [k for k in sizes if k > 1]
    return int(sum(k - 1 for k in multi)) if multi else n - 1


def gain_threshold(se: float, dof: int, cfg: "GateConfig") -> float:
    """The held-out gate: gain >= max(min_gain, t_{q, dof} se), Student's t at the standard
    error's degrees of freedom (q = cfg.quantile; 1.96 s.e. for many episodes: the spec's 2 s.e.).
    No degrees of freedom: no gain passes."""
    from scipy.stats import t

    if dof < 1 or not np.isfinite(se):
        return float("inf")
    return float(max(cfg.min_gain, t.ppf(cfg.quantile, dof) * se))


def held_out_gain(loss_c: np.ndarray, loss_0: np.ndarray, strata: Sequence[str] | None = None) -> tuple[float, float]:
    """(gain, standard error): gain R = 1 - sum L_c / sum L_0 = sum d / sum L_0 over held-out
    episodes, d_e = L_0,e - L_c,e.

    R is a ratio estimator, so its standard error comes from the spread of the ratio residuals
    u_e = d_e - R L_0,e (Cochran): an episode with twice the error of another gaining twice as
    much agrees with it exactly and adds nothing to the error of R, whereas the spread of d itself
    would count the episodes' different sizes as chance. se^2 = n / (n - 1) sum u_e^2 / (sum L_0)^2.
    With strata (the action kind of each episode: an effect of the floor helps pushes, not presses,
    so the spread between kinds is design, not chance): the ratio is fitted per stratum, u_e =
    d_e - R_s L_0,e, and se^2 = sum_s n_s s_s^2 / (sum L_0)^2 with s_s^2 the spread of u within
    stratum s (a stratum of one episode takes the pooled spread of the others)."""
    lc, l0 = np.asarray(loss_c, float), np.asarray(loss_0, float)
    d = l0 - lc
    total = float(np.sum(l0))
    gain = float(np.sum(d) / total)
    n = len(d)
    if n < 2:
        return gain, float("inf")
    if strata is None:
        u = d - gain * l0
        return gain, float(np.sqrt(n / (n - 1) * np.sum(u ** 2)) / total)
    strata = list(strata)
    groups = {}
    for s_ in dict.fromkeys(strata):
        idx = [i for i, x in enumerate(strata) if x == s_]
        r_s = float(np.sum(d[idx]) / max(np.sum(l0[idx]), 1e-300))
        groups[s_] = d[idx] - r_s * l0[idx]
    multi = [g for g in groups.values() if len(g) > 1]
    if not multi:
        u = d - gain * l0
        return gain, float(np.sqrt(n / (n - 1) * np.sum(u ** 2)) / total)
    # the residuals of a ratio fitted per stratum sum to zero there: n_s - 1 degrees of freedom
    pooled = float(np.sum([np.sum(g ** 2) for g in multi]) / np.sum([len(g) - 1 for g in multi]))
    var = sum(len(g) * (np.sum(g ** 2) / (len(g) - 1) if len(g) > 1 else pooled) for g in groups.values())
    return gain, float(np.sqrt(var) / total)


def kind_gains(loss_c: np.ndarray, loss_0: np.ndarray, strata: Sequence[str]) -> dict[str, float]:
    """Held-out gain per action kind: 1 - sum L_c / sum L_0 over the held-out episodes of that kind.

    Why a gate on it (session 11): the model with a missing effect at its true value is the true
    model, whose held-out error is the noise floor on every kind of action; the base model is
    nested in it (the effect at off). So a truly missing effect does not make one kind of action
    systematically worse while it improves another: a fit that trades one kind for another is a
    compensating misfit. Measured on the benchmark (size small, sessions 10-11): every correct
    effect accepted improved every kind (its worst kind +0.027 .. +0.85); hand friction on the
    out-of-library swelling, accepted with a pooled gain of 0.077 (gate 0.067), improved every
    push-slide by 15-18% and worsened the presses by 6.2% (one by 55%)."""
    lc, l0 = np.asarray(loss_c, float), np.asarray(loss_0, float)
    out = {}
    for s_ in dict.fromkeys(strata):
        idx = [i for i, x in enumerate(strata) if x == s_]
        out[s_] = float(1.0 - np.sum(lc[idx]) / max(float(np.sum(l0[idx])), 1e-300))
    return out


@dataclass
class GateConfig:
    min_gain: float = 0.05        # held-out error must fall by at least this share
    quantile: float = 0.975       # ... and by t_{quantile, dof} standard errors (Student: the gain
                                  # is a mean over few episodes; 1.96 s.e. at many)
    collinearity: float = 0.95    # |correlation| with a base parameter above this: not identifiable
    kind_worse: float = 0.05      # no action kind's held-out error may rise by more than this share
                                  # (kind_gains; the same relevance floor as min_gain)
    interval_z: float = 2.0       # interval = theta +- z se
    off_level: float = 0.95       # ... or the likelihood-ratio test rejects the off value at this level


@dataclass
class Decision:
    candidate: str
    accepted: bool
    gates: dict[str, bool]
    figures: dict[str, Any] = field(default_factory=dict)
    reason: str = ""


BOUND_ROUNDING = 16 * np.finfo(float).eps   # x max(|lo|, |hi|): a value the optimiser's projection
                                             # put on a bound (np.clip is exact; bvls' theta + x h with
                                             # x = (lo - theta) / h rounds within a few ulps of it)


def at_bound(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, reach: np.ndarray | float = 0.0,
             off: np.ndarray | None = None) -> np.ndarray:
    """Per parameter: is the fit at a bound of its range? Yes where the bound lies within `reach`
    of the value (the half-width of the fit's own interval, z x its standard error: the data do
    not tell the value from the bound, so the bound may be what decided it) or within float
    rounding of it (BOUND_ROUNDING: the optimiser's projection was active). Not a share of the
    range: until session 14 "within 1% of the range" put hardening at 2.6 kPa (range 0-500 kPa,
    s.e. ~60 Pa) at its bound. With `off` (the gates), a lower bound equal to the off value does
    not count: an effect may well be off, and the off-value arm tests that. A reach that is not
    finite (a parameter the data do not determine) reaches any bound."""
    theta, lo, hi = (np.asarray(x, float) for x in (theta, lo, hi))
    reach = np.broadcast_to(np.nan_to_num(np.abs(np.asarray(reach, float)), nan=np.inf), theta.shape)
    tol = np.maximum(reach, BOUND_ROUNDING * np.maximum(np.abs(lo), np.abs(hi)))
    lower = theta - lo <= tol
    if off is not None:
        off = np.asarray(off, float)
        lower &= np.abs(off - lo) > BOUND_ROUNDING * np.maximum(np.abs(lo), np.abs(hi))
    return lower | (hi - theta <= tol)


def wald_at_bound(theta: np.ndarray, cov: np.ndarray, index: Sequence[int], off: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray, cfg: "GateConfig") -> np.ndarray:
    """at_bound of theta[index] with the reach of its Wald interval (cfg.interval_z x the Gauss-Newton
    s.e. from `cov`): what decide's "not stuck at a bound" arm tests, and so where attribute
    computes the profile verdicts that arm reads (both call this: they must agree)."""
    idx = list(index)
    sd = np.sqrt(np.maximum(np.diag(np.asarray(cov, float))[idx], 0.0))
    return at_bound(np.asarray(theta, float)[idx], np.asarray(lo, float)[idx], np.asarray(hi, float)[idx],
                    cfg.interval_z * sd, off)


def decide(name: str, gain: float, se: float, dof: int, dbic: float, theta: np.ndarray, cov: np.ndarray, eff_index: Sequence[int],
           base_index: Sequence[int], off: np.ndarray, lo: np.ndarray, hi: np.ndarray, region_before: float | None,
           region_after: float | None, cfg: GateConfig, lr_off: float | None = None,
           bound_verdicts: Sequence[dict[str, Any] | None] | None = None,
           names: Sequence[str] | None = None, kinds: dict[str, float] | None = None) -> Decision:
    """The gates of one candidate. "Interval excludes off" holds when the linearised (Wald) interval
    theta +- z se excludes the off value, or when `lr_off` = n_eff ln(L_off / L_fit) (the
    likelihood ratio of the model without the effect, its base refitted, against the fit: a profile
    likelihood at off) exceeds chi2_{off_level, k}. The Wald interval alone fails a saturating effect
    (floor friction once the dough sticks: the loss is flat above the fit, so the curvature-based
    interval is wide and symmetric, and reaches back past off although the loss there is far worse).

    "Not stuck at a bound": a parameter fitted at a bound (at_bound: its Wald interval reaches the
    bound, or it lies on it to float rounding; a lower bound that is the off value does not count)
    fails unless its `bound_verdicts` entry (estimate.bound_verdict of its profile) says "plateau":
    the loss is flat up to the bound, so the data determine a one-sided interval (the value is a
    lower or upper bound) and the bound only ends the range. Where the loss still falls at the bound
    ("past bound": the bound, not the data, decides the value) it fails; where the profile's minimum
    lies inside, it fails if the fit is on the bound (the optimiser stopped there, not at the
    optimum) and is not at the bound otherwise (the data place it inside).

    `names`: the parameter names of theta (for the record of which base parameter an effect
    parameter is collinear with); figures["identifiability"] holds each of the three arms with its
    statistics and the reason names the arms that failed (identifiability_arms).

    `kinds`: the held-out gain per action kind (kind_gains); with two kinds or more, the gate
    "no_action_kind_worse" fails when one of them falls below -cfg.kind_worse."""
    from scipy.stats import chi2

    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    ei = list(eff_index)
    th, s = theta[ei], sd[ei]
    lo_i, hi_i = th - cfg.interval_z * s, th + cfg.interval_z * s
    wald_excludes = bool(np.any((off > hi_i) | (off < lo_i)))
    wald = [lo_i.tolist(), hi_i.tolist()]
    lr_threshold = float(chi2.ppf(cfg.off_level, max(len(ei), 1)))
    lr_excludes = bool(lr_off is not None and np.isfinite(lr_off) and lr_off > lr_threshold)
    excludes_off = wald_excludes or lr_excludes
    at = wald_at_bound(theta, cov, ei, off, lo, hi, cfg)    # the Wald interval reaches the bound
    verdicts = list(bound_verdicts) if bound_verdicts is not None else [None] * len(ei)
    # a fit near a bound (within its Wald reach) but not on it, whose profile has its minimum inside
    # with the bound outside the likelihood-ratio interval, is not at the bound: the data place it
    # inside (on the bound, the same verdict says the optimiser stopped there short of the optimum)
    on = at_bound(th, lo[ei], hi[ei], 0.0, off)
    inner = np.array([v is not None and v.get("verdict") == "interior minimum" for v in verdicts], bool)
    at = at & ~(inner & ~on)
    plateau = np.array([v is not None and v.get("verdict") == "plateau" for v in verdicts], bool)
    stuck = bool(np.any(at & ~plateau))
    for i in np.flatnonzero(at & plateau):
        # on a plateau the curvature interval says nothing; the profile's one-sided interval is the answer
        lo_i[i], hi_i[i] = verdicts[i]["interval"]
    corr, pair = 0.0, None
    for i in ei:
        for j in base_index:
            r = abs(cov[i, j] / (sd[i] * sd[j])) if sd[i] > 0 and sd[j] > 0 else 0.0
            if r > corr:
                corr, pair = r, (i, j)
    label = (lambda i: str(names[i])) if names is not None else (lambda i: f"theta[{i}]")
    arms = identifiability_arms(excludes_off, wald, off, lr_off, lr_threshold, at, plateau, verdicts,
                                [label(i) for i in ei], corr, None if pair is None else (label(pair[0]), label(pair[1])),
                                cfg.collinearity)
    threshold = gain_threshold(se, dof, cfg)
    gates = {"held_out_gain": bool(gain >= threshold),
             "information_criterion": bool(dbic < 0.0),
             "identifiable": bool(excludes_off and not stuck and corr < cfg.collinearity),
             "flagged_region_improves": bool(region_before is not None and region_after is not None
                                             and region_after < region_before)}
    if kinds is not None and len(kinds) > 1:
        gates["no_action_kind_worse"] = bool(min(kinds.values()) >= -cfg.kind_worse)
    failed = [k for k, v in gates.items() if not v]
    figures = {"held_out_gain": gain, "gain_se": se, "gain_dof": dof, "gain_threshold": threshold, "delta_bic": dbic, "theta": th.tolist(),
               "interval": [lo_i.tolist(), hi_i.tolist()], "wald_interval": wald, "off": np.asarray(off).tolist(),
               "off_likelihood_ratio": lr_off, "off_likelihood_ratio_threshold": lr_threshold,
               "off_excluded_by": ("interval" if wald_excludes else "likelihood ratio" if lr_excludes else None),
               "max_base_correlation": corr, "at_bound": bool(np.any(at)), "stuck_at_bound": stuck,
               "bound_verdicts": [v if a else None for v, a in zip(verdicts, at)],
               "one_sided": [v.get("one_sided") if (a and p) else None for v, a, p in zip(verdicts, at, plateau)],
               "region_before": region_before,
               "region_after": region_after, "identifiability": arms, "kind_gains": kinds}
    def why(k: str) -> str:
        if k == "identifiable":
            return f"identifiable ({'; '.join(arms['failed'])})"
        if k == "no_action_kind_worse":
            worst = min(kinds, key=kinds.get)
            return f"no_action_kind_worse ({worst} {kinds[worst]:+.3f} < -{cfg.kind_worse:g})"
        return k

    reasons = [why(k) for k in failed]
    return Decision(name, not failed, gates, figures, "accepted" if not failed else "failed: " + ", ".join(reasons))


def identifiability_arms(excludes_off: bool, wald: list, off: np.ndarray, lr_off: float | None, lr_threshold: float,
                         at: np.ndarray, plateau: np.ndarray, verdicts: Sequence[dict[str, Any] | None],
                         effect_names: Sequence[str], corr: float, pair: tuple[str, str] | None,
                         collinearity: float) -> dict[str, Any]:
    """The three arms of the identifiability gate, each with the statistics that decided it, and
    `failed`: one sentence per arm that failed (what the decision log and the report print):
    * off value: the Wald interval [lo, hi] holds the off value and the likelihood ratio at off
      is under chi2 (both are given);
    * bound: a parameter fitted at a bound of its range whose profile is not a plateau (its
      bound_verdict: "past bound" or "interior minimum", with the likelihood ratios behind it);
    * collinearity: the largest |correlation| of an effect parameter with a base parameter, the
      pair, and the threshold it reached."""
    off = np.asarray(off, float)
    failed = []
    if not excludes_off:
        iv = ", ".join(f"{n} [{a:.4g}, {b:.4g}] holds {o:.4g}" for n, a, b, o in zip(effect_names, wald[0], wald[1], off))
        lr = "not computed" if lr_off is None else f"{lr_off:.3g} < {lr_threshold:.3g}"
        failed.append(f"interval holds the off value: Wald {iv}; likelihood ratio at off {lr}")
    bound_rows = []
    for n, a, p, v in zip(effect_names, at, plateau, verdicts):
        if not a:
            continue
        row = {"parameter": n, "verdict": None if v is None else v.get("verdict"), "stuck": bool(not p)}
        if v is not None:
            row.update({k: v.get(k) for k in ("bound", "slope_likelihood_ratio", "bound_likelihood_ratio", "threshold")})
        bound_rows.append(row)
        if not p:
            why = ("no profile" if v is None else
                   f"{v.get('verdict')}: likelihood ratio over the last stretch {v.get('slope_likelihood_ratio', float('nan')):.3g}, "
                   f"at the bound vs the minimum {v.get('bound_likelihood_ratio', float('nan')):.3g}, threshold "
                   f"{v.get('threshold', float('nan')):.3g}")
            failed.append(f"stuck at a bound: {n} = {v.get('bound') if v else 'its bound'} ({why})")
    collinear = bool(corr >= collinearity)
    if collinear:
        failed.append(f"collinear with a base parameter: |corr({pair[0]}, {pair[1]})| = {corr:.3f} >= {collinearity:g}")
    return {"off_value": {"excluded": bool(excludes_off), "wald_interval": wald, "off": off.tolist(),
                          "likelihood_ratio": lr_off, "likelihood_ratio_threshold": lr_threshold},
            "bound": {"stuck": bool(np.any(at & ~plateau)), "at_bound": bound_rows},
            "collinearity": {"collinear": collinear, "max_abs_correlation": float(corr), "threshold": collinearity,
                             "pair": list(pair) if pair else None},
            "failed": failed}
