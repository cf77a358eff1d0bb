"""A particle lattice standing on the table and noisy samples of its surface as the benchmark's
depth rig sees it: the union of balls of radius `offset` about the particles (top and sides; the
bottom and downward faces are never seen)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def dough_lattice(half: tuple[float, float], n_layers: int, spacing: float, phase: tuple[float, float]) -> np.ndarray:
    """A lattice of `n_layers` on z = 0 (bottom particles half a spacing up), columns inside
    +-half, shifted horizontally by `phase` [m]."""
    s = spacing
    gx = np.arange(-half[0] + s / 2, half[0], s) + phase[0]
    gy = np.arange(-half[1] + s / 2, half[1], s) + phase[1]
    gz = s / 2 + s * np.arange(n_layers)
    return np.stack(np.meshgrid(gx, gy, gz, indexing="ij"), -1).reshape(-1, 3)


def ball_surface_frames(lattice: np.ndarray, offset: float, n_frames: int, count: int, sigma: float,
                        rng: np.random.Generator) -> list[np.ndarray]:
    """`n_frames` clouds of `count` points each: uniform samples of the visible union-of-balls
    surface with Gaussian depth noise `sigma` [m] along a camera ray."""
    dirs = rng.normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = dirs[dirs[:, 2] > -0.2]        # a ring of cameras above the table sees no downward face
    cand = (lattice[:, None, :] + offset * dirs[None]).reshape(-1, 3)
    # on the union's boundary: no other ball holds the sample
    d, _ = cKDTree(lattice).query(cand)
    surface = cand[(d > offset - 1e-9) & (cand[:, 2] > 0.0005)]
    # depth noise: along the ray of one of four cameras on a ring at 50 degrees elevation (the
    # benchmark's rig), one that faces the sample's side
    az = np.arange(4) * np.pi / 2
    el = np.deg2rad(50.0)
    rays = -np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(4, np.sin(el))])
    out = []
    for _ in range(n_frames):
        p = surface[rng.choice(len(surface), count, replace=False)]
        outward = p[:, :2] - lattice[:, :2].mean(axis=0)
        facing = np.argmax(-(outward @ rays[:, :2].T), axis=1)
        out.append(p + rays[facing] * rng.normal(0.0, sigma, (count, 1)))
    return out
