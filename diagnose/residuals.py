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
    return Surface(particles, spacing, r).distance(points)


class Surface:
    """The predicted body of `particles` (offset r, signed_distance's rule) with its search trees
    built once: for many distance queries against one prediction (the bootstrap's ray search)."""

    def __init__(self, particles: np.ndarray, spacing: float, r: float | None = None):
        self.particles = np.asarray(particles, np.float64)
        self.spacing = float(spacing)
        self.r = 0.5 * spacing if r is None else float(r)
        self.tree = cKDTree(self.particles)
        self._on_surface: np.ndarray | None = None
        self._surf_tree: cKDTree | None = None

    def _surface(self) -> tuple[np.ndarray, cKDTree | None]:
        if self._on_surface is None:
            self._on_surface = surface_mask(self.particles, self.spacing)
            surf = self.particles[self._on_surface]
            self._surf_tree = cKDTree(surf) if len(surf) else None
        return self._on_surface, self._surf_tree

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the nearest particle [M], its index [M])."""
        return self.tree.query(points)

    def distance(self, points: np.ndarray) -> np.ndarray:
        r = self.r
        d_all, nearest = self.tree.query(points)
        out = d_all - r
        inside = out < 0.0
        if inside.any():
            on_surface, surf_tree = self._surface()
            # within a surface particle's ball: depth r - |x - p| (0 on the surface, r at its centre);
            # nearest to an interior particle: depth r + distance to the nearest surface particle
            layer = inside & on_surface[nearest]
            out[layer] = d_all[layer] - r
            deep = inside & ~on_surface[nearest]
            if deep.any() and surf_tree is not None:
                d_s, _ = surf_tree.query(points[deep])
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
