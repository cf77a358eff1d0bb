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
no bias can be read there; the profile's one-sided verdict stands).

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

    def validate(self) -> None:
        if self.refits < 0 or self.refits == 1:
            raise ConfigError(f"bootstrap refits must be 0 (off) or at least 2 (a spread), got {self.refits}")
        if self.iterations < 1:
            raise ConfigError(f"bootstrap iterations must be at least 1, got {self.iterations}")


def corrected(theta_hat: np.ndarray, boot: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              interval: tuple[np.ndarray, np.ndarray], fixed: np.ndarray | None = None,
              level: float = 0.95) -> dict[str, Any]:
    """The bias-corrected estimate from the refits `boot` [B, p] of copies made at `theta_hat`
    (module doc): {"theta", "interval" (lo, hi), "bias", "se" (s* sqrt(1 + 1/B)), "spread" (s*)};
    parameters where `fixed` [p] is true (at a bound) keep theta_hat and `interval`."""
    from scipy.stats import t

    theta_hat = np.asarray(theta_hat, float)
    boot = np.atleast_2d(np.asarray(boot, float))
    B = len(boot)
    if B < 2 or boot.shape[1] != len(theta_hat):
        raise ValueError(f"corrected: need refits [B >= 2, {len(theta_hat)}], got {boot.shape}")
    fixed = np.zeros(len(theta_hat), bool) if fixed is None else np.asarray(fixed, bool)
    bias = np.where(fixed, 0.0, boot.mean(axis=0) - theta_hat)
    theta = np.clip(theta_hat - bias, lo, hi)
    spread = boot.std(axis=0, ddof=1)
    se = spread * np.sqrt(1.0 + 1.0 / B)
    q = float(t.ppf(0.5 + level / 2.0, B - 1))
    a = np.minimum(np.asarray(interval[0], float) - bias, theta - q * se)
    b = np.maximum(np.asarray(interval[1], float) - bias, theta + q * se)
    a = np.where(fixed, interval[0], a)
    b = np.where(fixed, interval[1], b)
    return {"theta": theta, "interval": (a, b), "bias": bias, "se": np.where(fixed, np.nan, se), "spread": spread,
            "quantile": q, "refits": B}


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


def bias_corrected_estimate(ev, est, cfg: BootstrapConfig, margin: float = 0.01):
    """The all-episode estimate `est` (diagnose.estimate.Estimate) corrected by a parametric
    bootstrap (module doc): a new Estimate with the corrected theta and interval and its
    `bias_correction` record (the uncorrected values, the refits, the bias, the spread, the cost).
    Every copy is refitted side by side on the replay's own engine (Replay.sibling; one batched
    solve per Gauss-Newton iteration for all copies)."""
    import time

    from crosshand.diagnose.estimate import at_bound_of
    from crosshand.diagnose.evaluate import Evaluator
    from crosshand.diagnose.fit import gauss_newton

    cfg.validate()
    if cfg.refits == 0:
        return est
    t0 = time.time()
    runs0 = ev.runs
    parts, episodes = est.parts, list(est.episodes)
    lo, hi = parts.bounds()
    fixed = np.array([at_bound_of(v, a, b, margin) for v, a, b in zip(est.theta, lo, hi)])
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
        finally:
            sib.close()
        ev.runs += ev2.runs
        ev.scene_frames += ev2.scene_frames
        holder["losses"] = [f.loss for f in fits]
        return np.array([f.theta for f in fits])

    boot = parametric_bootstrap(est.theta, simulate, refit, cfg.refits, np.random.default_rng([cfg.seed, 17]))
    res = corrected(est.theta, boot, lo, hi, est.interval, fixed)
    record = {"method": "parametric bootstrap: copies of the data made by the fitted model (points moved "
                        "onto its surface along their rays, fresh depth noise of the floor's sigma), refitted "
                        "from the estimate; theta_c = 2 theta_hat - mean(refits); interval: the estimate's moved "
                        "by -bias, united with theta_c +- t_{0.975,B-1} s* sqrt(1 + 1/B)",
              "refits": cfg.refits, "iterations": cfg.iterations, "seed": cfg.seed, "sigma": float(ev.sigma),
              "theta_uncorrected": est.theta.tolist(),
              "interval_uncorrected": [est.interval[0].tolist(), est.interval[1].tolist()],
              "boot_theta": boot.tolist(), "boot_losses": holder.get("losses"), "bias": res["bias"].tolist(),
              "spread": res["spread"].tolist(), "se": [None if not np.isfinite(x) else float(x) for x in res["se"]],
              "quantile": res["quantile"], "fixed_at_bound": fixed.tolist(),
              "batched_solves": ev.runs - runs0, "seconds": time.time() - t0}
    new = copy.copy(est)
    new.theta = res["theta"]
    new.interval = res["interval"]
    new.bias_correction = record
    return new
