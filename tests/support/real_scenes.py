"""Ground truth of simulator scenes for the perception tests: the surface the virtual cameras see.

An object of particles is the union of balls of radius r around them (crosshand.sim.observe.spheres
renders exactly that), resting on the table z = 0. Its surface is (a) the points of the ball
spheres that lie in no other ball, above the table, and (b) its bottom face: the table inside the
union. Both are sampled densely, so a Chamfer distance to it measures the estimate, not the
ground truth's own sampling.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def ball_union_surface(centers: np.ndarray, radius: float, rng: np.random.Generator, per_ball: int = 200,
                       table_z: float = 0.0, bottom_samples: int = 200_000) -> np.ndarray:
    """Dense samples [M, 3] of the surface of the union of balls cut by the table (see the module doc)."""
    centers = np.asarray(centers, np.float64)
    tree = cKDTree(centers)
    u = rng.normal(size=(len(centers) * per_ball, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = np.repeat(centers, per_ball, axis=0) + radius * u
    # a sphere point strictly inside a neighbour's ball is interior (1e-9 m: rounding of |p - c|)
    side = p[(tree.query(p)[0] >= radius - 1e-9) & (p[:, 2] >= table_z)]
    lo, hi = centers[:, :2].min(0) - radius, centers[:, :2].max(0) + radius
    xy = rng.uniform(lo, hi, size=(bottom_samples, 2))
    bottom = np.column_stack([xy, np.full(len(xy), table_z)])
    bottom = bottom[tree.query(bottom)[0] < radius]
    # the same areal density on both parts: uniform random points of density rho have a mean
    # nearest-neighbour distance 0.5 / sqrt(rho) (2D Poisson process)
    d = cKDTree(side).query(side, k=2)[0][:, 1]
    side_density = 0.25 / float(np.mean(d)) ** 2
    bottom_area = len(bottom) / bottom_samples * float(np.prod(hi - lo))
    keep = min(len(bottom), int(side_density * bottom_area))
    return np.concatenate([side, bottom[:keep]])
