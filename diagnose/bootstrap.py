"""Parametric-bootstrap bias correction of the all-episode estimate.

Why (docs/diagnose.md, session 12): the fitted hidden parameter missed its truth by more than its
interval said. Not the optimiser, not the split: a bias of the objective under the sensor noise
(the same worlds observed without noise are fitted exactly; with the rig's noise at fresh seeds
E lands 9-10% high and damping 2-3% high), common to all episodes, so a jackknife over episodes
cannot see it (the reported interval held the truth on 1 of 9 rows).

The correction: take the fitted model as the truth, make `refits` synthetic copies of the data
from it, refit each from the estimate, and read the estimator's bias off the refits:
    b = mean_b(theta*_b) - theta_hat,   theta_c = theta_hat - b = 2 theta_hat - mean(theta*),
the spread of the refits s* (sample standard deviation) gives the noise's share of the
uncertainty: theta_c's variance is about s*^2 (1 + 1/B) (theta_hat's own plus the mean of B
refits'), so the bootstrap interval is theta_c +- t_{0.975, B-1} s* sqrt(1 + 1/B). The reported
interval is that united with the estimate's own interval (jackknife over episodes united with
the profile) moved by -b: the jackknife holds the spread between episodes (their fills, their
contacts) that copies made by the model itself do not have; the bootstrap holds the offset.
A parameter at a bound of its range keeps its value and interval (refits pile up at the bound:
no bias can be read there; the profile's one-sided verdict stands): at a bound as stats.at_bound
says it (the estimate's jackknife interval reaches the bound, or it lies on it to rounding), or a
refit ended on it.

Where the correction is applied (session 14): only where the refits resolve the bias, |b| >
min_z x s* / sqrt(B) (default 2; s* / sqrt(B) is the standard error of the refits' mean shift).
Why: subtracting b-hat removes the bias b but adds the noise of b-hat, variance s*^2 / B; where
|b| is below about one such standard error that trade loses, and a b-hat within 2 of them is not
told from zero (measured, session 13: hardening 10x had b-hat = -267 Pa against s* = 434 Pa, 1.2
standard errors of a mean of four, and the correction moved a value 0.6% off its truth to 1.2%).
With B = 4 the ratio is t-distributed with 3 degrees of freedom, so a parameter with no bias is
still corrected in about 14% of datasets (P(|t_3| > 2)); 18% at B = 3 (a refit dropped), 9% at
B = 8.
Where the shift is not applied the value stays theta_hat and the interval is widened, not moved
(corrected()): the bias may be real but unresolved.

A refit that refused every Gauss-Newton step (its loss never fell below its start's) returned its
start, theta_hat, exactly; it is dropped, with its reason in the record, and B is reduced (fewer
than 2 left: no correction). Why it happens (the two session-13 cases, damping 3x copy 1 and
hardening 3x copy 3, remade exactly: docs/diagnose.md, session 14): not a copy the solver cannot fill
or fit (hardening's copies fill every episode with the data's particle count; damping's copy 1
has 5 more particles in one episode than the other copies, one of nine) but the optimiser: the
first step overshoots (the forward-difference secant, steps of 10% in E and the yield stress,
promised the loss a fall of 0.23% / 0.16%; the step, 0.17 / 0.31 steps in the yield stress,
raised it 0.13% / 0.59%), and the retry with 4x the damping is the same step (a damping of 1% of J^T J's
scale shortens nothing), so with 2 iterations both are refused. Half the step lowers hardening's
loss by 0.10%, a 10x damped one damping's by 0.005%: the copy's optimum is not theta_hat (its
refit would have moved as far as the others', 0.05-0.2 steps), so its exact zero shift is not a
measurement and would pull the mean shift toward zero by 1/B. Since session 15 such a refit
gets a second chance first (fit.backtrack_refused, one batched solve for all of them: 1/2, 1/4
and 1/8 of the refused first step, and fresh steps damped by lambda 1 and 10); the lowest loss
below its start's is taken (its history gains that loss, the record's `backtracked` says what was
tried), and only a refit that none of these lowers is dropped. gauss_newton itself is unchanged:
every other fit of the diagnosis is as before.

A synthetic copy (`replica_measurements`): the fitted model is replayed once from each episode's
filled first frame (what the fit predicts); every measured point is moved along its view ray
(the depth direction, `replay.view_rays`; the surface normal without cameras) onto the predicted
surface, then given fresh depth noise N(0, sigma) along that ray, sigma the noise floor the
diagnosis estimated (the "fitted noise level"). So a copy keeps each frame's point pattern (the
cameras, the occlusion by the hand, the resampling) and its measurement effects (the point
corrections of the fitted model are put back), and differs from the data in the signal (the
fitted model's surface, not the world's) and the noise draw. The refit starts from the copy's own
first frame (filled and settled again): the fill's error under noise is part of the estimator,
and so of its bias. Outliers (|residual| > `keep_beyond` floors at the estimate) stay where they
were measured: a fresh draw of the rig's outlier process is not known from the data.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from crosshand.core.errors import ConfigError


@dataclass
class BootstrapConfig:
    refits: int = 4            # synthetic copies refitted (B); 0: no correction
    iterations: int = 2        # Gauss-Newton iterations per refit, from the estimate
    seed: int = 0              # of the copies' noise
    keep_beyond: float = 4.0   # measured points farther than this many floors from the fitted
                               # surface stay as measured (outliers), not re-drawn
    min_z: float = 2.0         # the bias is subtracted only where |b| > min_z x s* / sqrt(B) (module doc)

    def validate(self) -> None:
        if self.refits < 0 or self.refits == 1:
            raise ConfigError(f"bootstrap refits must be 0 (off) or at least 2 (a spread), got {self.refits}")
        if self.iterations < 1:
            raise ConfigError(f"bootstrap iterations must be at least 1, got {self.iterations}")
        if not np.isfinite(self.min_z) or self.min_z < 0:
            raise ConfigError(f"bootstrap min_z must be a finite number >= 0, got {self.min_z}")


def corrected(theta_hat: np.ndarray, boot: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              interval: tuple[np.ndarray, np.ndarray], fixed: np.ndarray | None = None,
              level: float = 0.95, min_z: float = 2.0) -> dict[str, Any]:
    """The bias-corrected estimate from the refits `boot` [B, p] of copies made at `theta_hat`
    (module doc): {"theta", "interval" (lo, hi), "bias" (the refits' mean shift b), "bias_se"
    (s* / sqrt(B), its standard error), "bias_z" (|b| / bias_se), "applied" (per parameter), "se"
    (s* sqrt(1 + 1/B)), "spread" (s*)}.

    The shift is subtracted only where it is supported, |b| > `min_z` x s* / sqrt(B) (module doc:
    below that the correction adds about as much noise as it removes bias). Where it is not, the
    value stays theta_hat and the interval is widened, not moved: the estimate's own interval
    united with the same interval moved by -b (the bias may be real, only not resolved) and with
    theta_hat +- t_{level, B-1} s* sqrt(1 + 1/B) (the noise's share the refits measured). Parameters
    where `fixed` [p] is true (at a bound) keep theta_hat and `interval`."""
    from scipy.stats import t

    theta_hat = np.asarray(theta_hat, float)
    boot = np.atleast_2d(np.asarray(boot, float))
    B = len(boot)
    if B < 2 or boot.shape[1] != len(theta_hat):
        raise ValueError(f"corrected: need refits [B >= 2, {len(theta_hat)}], got {boot.shape}")
    fixed = np.zeros(len(theta_hat), bool) if fixed is None else np.asarray(fixed, bool)
    bias = np.where(fixed, 0.0, boot.mean(axis=0) - theta_hat)
    spread = boot.std(axis=0, ddof=1)
    bias_se = spread / np.sqrt(B)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(bias == 0.0, 0.0, np.abs(bias) / bias_se)      # a shift with no spread: inf
    applied = ~fixed & (z > min_z)
    theta = np.where(applied, np.clip(theta_hat - bias, lo, hi), theta_hat)
    se = spread * np.sqrt(1.0 + 1.0 / B)
    q = float(t.ppf(0.5 + level / 2.0, B - 1))
    i0, i1 = np.asarray(interval[0], float), np.asarray(interval[1], float)
    a = np.minimum(i0 - bias, theta - q * se)
    b = np.maximum(i1 - bias, theta + q * se)
    a = np.where(applied, a, np.minimum(a, i0))          # not applied: the unmoved interval too
    b = np.where(applied, b, np.maximum(b, i1))
    a = np.where(fixed, i0, a)
    b = np.where(fixed, i1, b)
    return {"theta": theta, "interval": (a, b), "bias": bias, "bias_se": bias_se, "bias_z": z,
            "applied": applied, "min_z": float(min_z), "se": np.where(fixed, np.nan, se), "spread": spread,
            "quantile": q, "refits": B}


def refused_refits(histories: Sequence[Sequence[float]]) -> list[tuple[int, str]]:
    """The refits that refused every step (no loss below their start's; gauss_newton's history:
    the start's loss first): (index, reason) each. Such a refit returns its start, theta_hat,
    exactly: a shift of zero that was not measured (module doc, session 14)."""
    out = []
    for i, h in enumerate(histories):
        h = [float(x) for x in h]
        if len(h) > 1 and min(h[1:]) >= h[0]:
            out.append((i, f"refit {i} refused every Gauss-Newton step (loss at its start {h[0]:.6g}; the "
                           f"steps tried {', '.join(f'{x:.6g}' for x in h[1:])}): it returned its start unmeasured"))
    return out


def parametric_bootstrap(theta_hat: np.ndarray, simulate: Callable[[np.ndarray, int, np.random.Generator], list],
                         refit: Callable[[list, np.ndarray], np.ndarray], refits: int,
                         rng: np.random.Generator) -> np.ndarray:
    """Refits [B, p]: `simulate(theta_hat, B, rng)` makes B synthetic datasets from the fitted
    model, `refit(datasets, start)` fits them all (side by side where it can) from theta_hat."""
    data = simulate(np.asarray(theta_hat, float), refits, rng)
    out = np.asarray(refit(data, np.asarray(theta_hat, float)), float)
    if out.shape != (refits, len(theta_hat)):
        raise ValueError(f"refit returned {out.shape}, expected {(refits, len(theta_hat))}")
    return out


# ---- synthetic copies of measured episodes -------------------------------------------------------

def onto_surface(points: np.ndarray, rays: np.ndarray | None, surface, reach: float, steps: int = 30
                 ) -> np.ndarray:
    """Each point moved onto the surface (residuals.Surface): along its ray (a unit vector per
    point) to the crossing nearest the point within +-`reach` (bisection of the signed distance),
    or, where the ray does not cross within reach (or no rays), to the nearest point of the
    nearest particle's ball (exact where that ball's surface is the body's)."""
    pts = np.asarray(points, float)
    out = np.empty_like(pts)
    done = np.zeros(len(pts), bool)
    if rays is not None and len(pts):
        d0 = surface.distance(pts)
        # signed distance along the ray: x(s) = p - s u; of the first sign change on either side of
        # s = 0 (an even grid: 0 is a grid point), each bisected, the crossing with the smaller |s|
        grid = np.linspace(-reach, reach, 2 * 8 + 1)
        vals = np.stack([surface.distance(pts - s * rays) for s in grid], axis=1)   # [M, G]
        change = np.signbit(vals[:, :-1]) != np.signbit(vals[:, 1:])
        mid = 0.5 * (grid[:-1] + grid[1:])
        rows = np.arange(len(pts))
        best_s = np.full(len(pts), np.inf)
        for side in (mid > 0, mid < 0):
            cost = np.where(change & side[None], np.abs(mid)[None], np.inf)
            k = np.argmin(cost, axis=1)
            found = np.isfinite(cost[rows, k])
            a, b, fa = grid[k], grid[k + 1], vals[rows, k]
            for _ in range(steps):
                m = 0.5 * (a + b)
                fm = surface.distance(pts - m[:, None] * rays)
                left = np.signbit(fm) == np.signbit(fa)
                a, fa = np.where(left, m, a), np.where(left, fm, fa)
                b = np.where(left, b, m)
            s_side = np.where(found, 0.5 * (a + b), np.inf)
            best_s = np.where(np.abs(s_side) < np.abs(best_s), s_side, best_s)
        best_s = np.where(d0 == 0.0, 0.0, best_s)
        ok = np.isfinite(best_s)
        out[ok] = pts[ok] - best_s[ok, None] * rays[ok]
        done = ok
    if (~done).any():
        c, v = _nearest_ball_normals(pts[~done], surface)
        out[~done] = c + surface.r * v
    return out


def _nearest_ball_normals(points: np.ndarray, surface) -> tuple[np.ndarray, np.ndarray]:
    """Each point's nearest particle [M, 3] and the unit vector from it to the point [M, 3] (+z for a
    point at the centre): the outward normal of that particle's ball."""
    _, i = surface.nearest(points)
    c = surface.particles[i]
    v = points - c
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return c, np.where(n > 0, v / np.where(n > 0, n, 1.0), np.array([0.0, 0.0, 1.0]))


def replica_measurements(replay, params: dict[str, Any], episodes: Sequence[int], sigma: float, copies: int,
                         rng: np.random.Generator, keep_beyond: float = 4.0, floor: float | None = None
                         ) -> list[list[Any]]:
    """`copies` synthetic copies of the measured `episodes`, made by the model at `params` (module
    doc): [copy][episode] -> Measurement (the hand, the cameras and the point pattern of the
    original; the points on the predicted surface plus fresh depth noise of `sigma` along their
    rays; points beyond `keep_beyond` x `floor` (default: sigma) from it stay as measured)."""
    floor = sigma if floor is None else float(floor)
    from crosshand.diagnose.replay import Job, apply_measurement, corrected_points, view_rays
    from crosshand.diagnose.residuals import Surface

    m0 = replay.measurements
    preds = replay.run([Job(e, 0, m0[e].n_frames, params) for e in episodes])
    sp, off = replay.model.particle_spacing, replay.model.surface
    shift = np.asarray(params.get("observe.extrinsic_offset", (0.0, 0.0, 0.0)), float)
    bias = float(params.get("observe.depth_bias", 0.0))
    out: list[list[Any]] = [[] for _ in range(copies)]
    for e, pred in zip(episodes, preds):
        m = m0[e]
        pred = apply_measurement(pred, params, m.dt)
        clean, rays_all, keep_all = [], [], []
        for t in range(m.n_frames):
            pts = corrected_points(m, t, params)          # the measured points in the model's world
            surf = Surface(pred[t], sp, off)
            rays = view_rays(m, t) if len(m.camera_eyes) else None
            q = onto_surface(pts, rays, surf, reach=max(keep_beyond * floor, sp))
            u = rays if rays is not None else _nearest_ball_normals(q, surf)[1]
            keep = np.abs(surf.distance(pts)) > keep_beyond * floor     # outliers stay as measured
            clean.append(np.where(keep[:, None], pts, q))
            rays_all.append(u)
            keep_all.append(keep)
        for c in range(copies):
            clouds = m.clouds.copy()
            for t in range(m.n_frames):
                u, keep = rays_all[t], keep_all[t]
                noise = np.where(keep, 0.0, rng.normal(0.0, sigma, len(u)))
                y = clean[t] + noise[:, None] * u
                # back into the measured frame: the fitted rig errors put back (corrected_points inverted)
                y = y + shift + (bias * u if bias else 0.0)
                clouds[t][m.real[t]] = y
            r = copy.copy(m)
            r.__dict__.pop("_view_rays", None)             # the copy's own rays (from its own points)
            r.clouds = clouds
            r.name = f"{m.name}_bootstrap{c}"
            out[c].append(r)
    return out


def bias_corrected_estimate(ev, est, cfg: BootstrapConfig):
    """The all-episode estimate `est` (diagnose.estimate.Estimate) corrected by a parametric
    bootstrap (module doc): a new Estimate with the corrected theta and interval and its
    `bias_correction` record (the uncorrected values, the refits, the bias, its standard error,
    where it was applied, the refits dropped and why, the spread, the cost). Every copy is refitted
    side by side on the replay's own engine (Replay.sibling; one batched solve per Gauss-Newton
    iteration for all copies). Fewer than 2 refits left after dropping those that refused every
    step: the estimate is returned as fitted, the record saying why."""
    import time

    from crosshand.diagnose.evaluate import Evaluator
    from crosshand.diagnose.fit import backtrack_refused, gauss_newton

    cfg.validate()
    if cfg.refits == 0:
        return est
    t0 = time.time()
    runs0 = ev.runs
    parts, episodes = est.parts, list(est.episodes)
    lo, hi = parts.bounds()
    n = len(episodes)
    holder: dict[str, Any] = {}

    def simulate(theta, B, rng):
        return replica_measurements(ev.replay, parts.overrides(theta), episodes, ev.sigma, B, rng, cfg.keep_beyond)

    def refit(copies, start):
        sib = ev.replay.sibling([m for c in copies for m in c])
        try:
            ev2 = Evaluator(sib, ev.sigma, ev.dt)
            sets = [list(range(i * n, (i + 1) * n)) for i in range(len(copies))]
            fits = gauss_newton(ev2, [parts] * len(copies), [start] * len(copies), [], cfg.iterations,
                                episode_sets=sets)
            # a refit that refused every step gets shorter / more damped steps before it is dropped
            fits, holder["backtracked"] = backtrack_refused(ev2, fits, [], episode_sets=sets)
        finally:
            sib.close()
        ev.runs += ev2.runs
        ev.scene_frames += ev2.scene_frames
        holder["losses"] = [f.loss for f in fits]
        holder["histories"] = [list(f.history) for f in fits]
        return np.array([f.theta for f in fits])

    boot = parametric_bootstrap(est.theta, simulate, refit, cfg.refits, np.random.default_rng([cfg.seed, 17]))
    theta, interval, rec = from_refits(est.theta, est.interval, est.se, len(episodes), boot, lo, hi, cfg,
                                       refused_refits(holder.get("histories") or []))
    record = {"method": METHOD, "refits": cfg.refits, "iterations": cfg.iterations, "seed": cfg.seed,
              "sigma": float(ev.sigma), "boot_losses": holder.get("losses"), "boot_histories": holder.get("histories"),
              "backtracked": holder.get("backtracked") or [],
              **rec, "batched_solves": ev.runs - runs0, "seconds": time.time() - t0}
    new = copy.copy(est)
    new.theta, new.interval, new.bias_correction = theta, interval, record
    return new


METHOD = ("parametric bootstrap: copies of the data made by the fitted model (points moved onto its surface "
          "along their rays, fresh depth noise of the floor's sigma), refitted from the estimate; a refit that "
          "refused every step dropped; theta_c = 2 theta_hat - mean(refits) where |bias| > min_z s*/sqrt(B), "
          "else theta_hat; interval: the estimate's moved by -bias (and, where not applied, unmoved), united "
          "with theta_c +- t_{0.975,B-1} s* sqrt(1 + 1/B)")


def from_refits(theta_hat: np.ndarray, interval: tuple[np.ndarray, np.ndarray], se: np.ndarray, n_episodes: int,
                boot: np.ndarray, lo: np.ndarray, hi: np.ndarray, cfg: BootstrapConfig,
                refused: Sequence[tuple[int, str]]) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], dict[str, Any]]:
    """(theta, interval, record) from the refits `boot` [B, p] of copies made at `theta_hat`, the
    estimate's interval and jackknife `se` over `n_episodes`: the `refused` refits (refused_refits)
    dropped, parameters at a bound fixed, the rest through corrected(). Fewer than 2 refits left:
    theta_hat and `interval` unchanged, the record's "error" says why (no "theta_uncorrected": the
    estimate was not corrected)."""
    from scipy.stats import t

    from crosshand.diagnose.stats import at_bound

    theta_hat, boot = np.asarray(theta_hat, float), np.atleast_2d(np.asarray(boot, float))
    keep = np.setdiff1d(np.arange(len(boot)), [i for i, _ in refused])
    # at a bound: the estimate within its jackknife interval's reach of it (or on it), or a kept
    # refit on it (stats.at_bound): the refits pile up there and their mean shift is not the bias
    q_jk = float(t.ppf(0.975, n_episodes - 1)) if n_episodes > 1 else float("inf")
    fixed = at_bound(theta_hat, lo, hi, q_jk * np.asarray(se, float))
    for th in boot[keep]:
        fixed |= at_bound(th, lo, hi)
    rec: dict[str, Any] = {"boot_theta_all": boot.tolist(), "dropped": [{"refit": int(i), "reason": why} for i, why in refused],
                           "refits_used": int(len(keep)), "fixed_at_bound": fixed.tolist()}
    if len(keep) < 2:
        rec["error"] = (f"{len(keep)} of {len(boot)} refits usable (dropped: {'; '.join(w for _, w in refused)}): "
                        "not corrected")
        return theta_hat, interval, rec
    res = corrected(theta_hat, boot[keep], lo, hi, interval, fixed, min_z=cfg.min_z)
    finite = lambda x: [None if not np.isfinite(v) else float(v) for v in x]   # noqa: E731 (json: no inf/nan)
    rec.update({"theta_uncorrected": theta_hat.tolist(),
                "interval_uncorrected": [np.asarray(interval[0]).tolist(), np.asarray(interval[1]).tolist()],
                "boot_theta": boot[keep].tolist(), "bias": res["bias"].tolist(), "bias_se": res["bias_se"].tolist(),
                "bias_z": finite(res["bias_z"]), "applied": res["applied"].tolist(), "min_z": res["min_z"],
                "spread": res["spread"].tolist(), "se": finite(res["se"]), "quantile": res["quantile"]})
    return res["theta"], res["interval"], rec
