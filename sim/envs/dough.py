"""Plasticine pieces: cube, cylinder or a random rounded blob, as MPM particles resting on the table.

Every shape is a (jittered) lattice of spacing s cut by an inside test, each particle carrying the
rest volume s^3 (8 particles per cell at s = dx / 2). A blob is a sphere whose radius varies
smoothly with direction, r(u) = R (1 + a sum_k c_k (u . d_k)^2 ...) normalised so the mean radius
is R; it is flattened where it meets the table (the lowest particles sit one half spacing above
z = 0, like the other shapes).
"""
from __future__ import annotations

import math

import numpy as np

from crosshand.sim.envs.config import DoughConfig

N_BLOB_LOBES = 4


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
        pts = pts[r <= radius]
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
