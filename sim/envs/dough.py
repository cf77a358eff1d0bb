"""Plasticine pieces: cube, cylinder or a random rounded blob, as MPM particles resting on the table.

Every shape is a (jittered) lattice of spacing s cut by an inside test, each particle carrying the
rest volume s^3 (8 particles per cell at s = dx / 2). A blob is a sphere whose radius varies
smoothly with direction, r(u) = R (1 + a sum_k c_k (u . d_k)^2 ...) normalised so the mean radius
is R. Its bottom is cut flat (`blob_flat` of its height, raised until its centre of mass lies well
inside the cut face, FOOTPRINT_MARGIN): a blob resting on its curved underside is not in a stable
equilibrium (its centre of mass need not lie over the lowest point; measured on the paper preset:
a lobed blob sagged 5 mm and then rolled 24 mm across the table, still moving 0.4-0.8 mm per frame
after 0.3 s), while a flat face holds it. Every shape's lowest particles then sit one half spacing
above z = 0.
"""
from __future__ import annotations

import math

import numpy as np

from crosshand.sim.envs.config import DoughConfig

N_BLOB_LOBES = 4
# The blob's centre of mass must lie at least this fraction of the cut face's equivalent radius
# sqrt(area / pi) inside the face's convex hull (measured: a cut at 0.2 of the height gives 0.82-0.92
# on seeds 0-11 of the paper preset, a cut at 0.1 gives 0.74-0.91)
FOOTPRINT_MARGIN = 0.5
FLAT_STEP = 0.05  # the cut is raised by this fraction of the height until the margin holds


def _lattice(half: np.ndarray, spacing: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """Cell-centred lattice points in the box [-half, half], jittered by up to jitter * s / 2."""
    counts = np.maximum(np.round(2 * half / spacing).astype(int), 1)
    axes = [(np.arange(counts[d]) + 0.5) * spacing - counts[d] * spacing / 2 for d in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if jitter > 0:
        pts = pts + rng.uniform(-0.5, 0.5, pts.shape) * jitter * spacing
    return pts


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def footprint_margin(pts: np.ndarray, spacing: float) -> float:
    """How far the centre of mass of `pts` lies inside the convex hull of its bottom layer (the
    particles within one spacing of the lowest), over the layer's equivalent radius sqrt(area / pi);
    negative outside, -inf for a layer of fewer than 3 points or no area."""
    from scipy.spatial import ConvexHull, QhullError

    z = pts[:, 2]
    foot = pts[z < z.min() + spacing][:, :2]
    if len(foot) < 3:
        return -math.inf
    try:
        hull = ConvexHull(foot)
    except QhullError:  # collinear points: no area
        return -math.inf
    com = pts[:, :2].mean(0)
    # facets n . x + d <= 0 inside (unit n): the signed distance inside is -max(n . c + d)
    inside = -float((hull.equations[:, :2] @ com + hull.equations[:, 2]).max())
    return inside / math.sqrt(hull.volume / math.pi)


def _cut_flat(pts: np.ndarray, fraction: float, spacing: float) -> np.ndarray:
    """The points above a horizontal cut at `fraction` of their height, the cut raised by FLAT_STEP
    until the centre of mass lies FOOTPRINT_MARGIN inside the cut face (at most to half the height)."""
    z = pts[:, 2]
    lo, h = z.min(), z.max() - z.min()
    f = fraction
    while True:
        kept = pts[z >= lo + f * h]
        if footprint_margin(kept, spacing) >= FOOTPRINT_MARGIN or f >= 0.5:
            return kept
        f = min(f + FLAT_STEP, 0.5)


def sample_dough(cfg: DoughConfig, dx: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, str]:
    """(positions [n, 3] m, rest volumes [n] m^3, the shape drawn) of one piece on the table."""
    s = cfg.particle_spacing(dx)
    shape = cfg.shape if cfg.shape != "random" else ("cube", "cylinder", "blob")[int(rng.integers(3))]
    size = float(rng.uniform(*cfg.size))
    ratio = float(rng.uniform(*cfg.height_ratio))
    yaw = float(rng.uniform(-math.pi, math.pi))
    if shape == "cube":
        half = np.array([size / 2, size / 2, ratio * size / 2])
        pts = _lattice(half, s, cfg.jitter, rng)
        pts = pts[np.all(np.abs(pts) <= half, axis=1)]
    elif shape == "cylinder":
        half = np.array([size / 2, size / 2, ratio * size / 2])
        pts = _lattice(half, s, cfg.jitter, rng)
        pts = pts[(np.linalg.norm(pts[:, :2], axis=1) <= size / 2) & (np.abs(pts[:, 2]) <= half[2])]
    else:
        R = size / 2
        a = cfg.blob_roughness
        d = rng.normal(size=(N_BLOB_LOBES, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        c = rng.uniform(-1.0, 1.0, N_BLOB_LOBES)
        pts = _lattice(np.full(3, R * (1 + a)), s, cfg.jitter, rng)
        r = np.linalg.norm(pts, axis=1)
        u = pts / np.maximum(r, 1e-12)[:, None]
        # (u . d)^2 has mean 1/3 over the sphere: subtract it so the mean radius stays R
        bump = ((u @ d.T) ** 2 - 1.0 / 3.0) @ c
        radius = R * (1.0 + a * np.clip(bump / max(np.abs(c).sum() * 2.0 / 3.0, 1e-12), -1.0, 1.0))
        pts = _cut_flat(pts[r <= radius], cfg.blob_flat, s)
    pts = pts @ _rz(yaw).T
    pts[:, 2] += s / 2 - pts[:, 2].min()
    pts[:, 0] += cfg.center[0]
    pts[:, 1] += cfg.center[1]
    return pts, np.full(len(pts), s ** 3), shape


def dough_capacity(cfg: DoughConfig, dx: float) -> int:
    """Particles the largest piece can hold (an upper bound, jitter and rounding included)."""
    s = cfg.particle_spacing(dx)
    side = cfg.size[1] * max(1.0 + cfg.blob_roughness, cfg.height_ratio[1])
    n = int(math.ceil(side / s) + 1) ** 3
    return int(n * 1.05) + 8
