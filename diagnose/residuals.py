"""Residuals of measured points against a predicted particle body, and per-frame distances.

Signed distance of a measured point to the predicted surface: the predicted body is the union of
balls of radius r (the model's surface offset, by default half a particle spacing) about the
particles. Outside (nearest particle farther than r): d = |x - nearest particle| - r > 0. Inside: minus
the depth below the surface: r - |x - p| within the ball of a surface particle p, r + |x - nearest
surface particle| where the nearest particle is interior (exact for lattice points; off by up to
half a spacing in the band just below the surface particles' centres, where measured points are
rare); surface particles are the ones with fewer than 15 of the 18 face and edge neighbours a
lattice interior has within 1.5 spacings. Positive: the measurement lies outside the prediction.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

INTERIOR_NEIGHBOURS = 15


def surface_mask(particles: np.ndarray, spacing: float) -> np.ndarray:
    tree = cKDTree(particles)
    counts = tree.query_ball_point(particles, 1.5 * spacing, return_length=True) - 1
    return counts < INTERIOR_NEIGHBOURS


def signed_distance(points: np.ndarray, particles: np.ndarray, spacing: float, r: float | None = None) -> np.ndarray:
    """[m] signed distance of each point [M, 3] to the surface of particles [n, 3] (offset r)."""
    r = 0.5 * spacing if r is None else float(r)
    d_all, nearest = cKDTree(particles).query(points)
    out = d_all - r
    inside = out < 0.0
    if inside.any():
        on_surface = surface_mask(particles, spacing)
        surf = particles[on_surface]
        # within a surface particle's ball: depth r - |x - p| (0 on the surface, r at its centre);
        # nearest to an interior particle: depth r + distance to the nearest surface particle
        layer = inside & on_surface[nearest]
        out[layer] = d_all[layer] - r
        deep = inside & ~on_surface[nearest]
        if deep.any() and len(surf):
            d_s, _ = cKDTree(surf).query(points[deep])
            out[deep] = -(d_s + r)
    return out


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance [m]: mean nearest distance a->b plus b->a, halved."""
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(0.5 * (da.mean() + db.mean()))


def emd(a: np.ndarray, b: np.ndarray, max_points: int = 256, seed: int = 0) -> float:
    """Earth mover's distance [m] between equal-size subsamples (exact assignment; complete views only)."""
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(seed)
    n = min(len(a), len(b), max_points)
    a = a[rng.choice(len(a), n, replace=False)]
    b = b[rng.choice(len(b), n, replace=False)]
    cost = np.linalg.norm(a[:, None] - b[None], axis=-1)
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].mean())


def visible_surface(particles: np.ndarray, spacing: float) -> np.ndarray:
    """Surface particles of a prediction (what a complete view would sample)."""
    return particles[surface_mask(particles, spacing)]


def huber_residual(r: np.ndarray, c: float) -> np.ndarray:
    """Pseudo-residuals whose squares are the Huber loss 2 rho_c(r): r inside |r| <= c, beyond it
    sign(r) sqrt(2 c |r| - c^2), so depth outliers pull linearly, not quadratically."""
    a = np.abs(r)
    return np.where(a <= c, r, np.sign(r) * np.sqrt(np.maximum(2.0 * c * a - c * c, 0.0)))
