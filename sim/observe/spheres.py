"""Exact depth images of a union of balls (numpy): the surface a camera sees of a particle body.

Each particle is a ball of radius r around its centre. For every pixel whose ray can hit a ball
(the ball's projected bounding square), the near intersection of the pixel-centre ray with the
sphere is computed in closed form; a z-buffer keeps the nearest hit per pixel. This is ray casting
against the union of balls, without a mesh:

    ray p(s) = s d (camera frame, |d| = 1), centre c:  a = d.c,  h^2 = |c|^2 - a^2
    hit iff h <= r;  s = a - sqrt(r^2 - h^2);  depth z = s d_z

Why balls and not marching cubes of a density grid: the balls' union is the particle body's own
surface (r = half the particle spacing closes the gaps and puts the surface half a spacing outside
the outermost centres, where an MPM body's material ends), the intersection is exact (no grid
resolution or iso-level that would bias the surface), thin parts survive, and the cost is
proportional to the covered pixels, with nothing to rebuild per frame but a sort.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crosshand.sim.observe.camera import PinholeCamera


@dataclass
class SphereHits:
    """The front-most ball hit of every covered pixel."""
    pix: np.ndarray  # [M] int64 flat pixel index row * width + col, sorted
    depth: np.ndarray  # [M] float64 depth z in the camera frame, m
    index: np.ndarray  # [M] int64 the ball hit (index into the centres)


def _bounding_half_size(cam: PinholeCamera, z: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Half size in pixels of a square that contains a ball's image: the silhouette of a ball at depth
    z has angular radius asin(r / dist) <= r / (z - r) in the image plane; + 1 covers pixel centres."""
    f = max(cam.K[0, 0], cam.K[1, 1])
    return np.ceil(f * r / np.maximum(z - r, 1e-9)).astype(np.int64) + 1


def render_spheres(cam: PinholeCamera, centers: np.ndarray, radius: float | np.ndarray,
                   max_fragments: int = 20_000_000) -> SphereHits:
    """Nearest ball per pixel for balls of `radius` (m, scalar or [N]) at world `centers` [N, 3].

    Balls with any part closer than `cam.near` or whose hit lies beyond `cam.far` are not seen
    (a depth camera returns nothing there)."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r_all = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(centers),))
    empty = SphereHits(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))
    if len(centers) == 0:
        return empty
    c = cam.to_camera(centers)
    uv, z = cam.project(centers)
    W, H = cam.width, cam.height
    half = _bounding_half_size(cam, z, r_all)
    keep = (z - r_all > cam.near) & (z - r_all < cam.far)
    keep &= (uv[:, 0] + half >= 0) & (uv[:, 0] - half < W) & (uv[:, 1] + half >= 0) & (uv[:, 1] - half < H)
    idx_all = np.flatnonzero(keep)
    if len(idx_all) == 0:
        return empty
    frag_pix, frag_depth, frag_idx = [], [], []
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    total = 0
    for h in np.unique(half[idx_all]):  # one vectorised pass per bounding-square size
        idx = idx_all[half[idx_all] == h]
        d = np.arange(-h, h + 1)
        du, dv = np.meshgrid(d, d, indexing="xy")
        du, dv = du.ravel(), dv.ravel()  # [K]
        total += len(idx) * len(du)
        if total > max_fragments:
            raise ValueError(f"camera {cam.name}: more than {max_fragments} ball fragments (balls too large "
                             f"for the image: radius {r_all.max():.4g} m, {len(centers)} balls)")
        col = np.floor(uv[idx, 0]).astype(np.int64)[:, None] + du[None]  # [n, K]
        row = np.floor(uv[idx, 1]).astype(np.int64)[:, None] + dv[None]
        inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
        # unit ray through the pixel centre, camera frame
        rx, ry = (col + 0.5 - cx) / fx, (row + 0.5 - cy) / fy
        inv_norm = 1.0 / np.sqrt(rx * rx + ry * ry + 1.0)
        cc = c[idx]  # [n, 3]
        a = (rx * cc[:, 0:1] + ry * cc[:, 1:2] + cc[:, 2:3]) * inv_norm  # d . c
        h2 = (cc * cc).sum(1)[:, None] - a * a
        r2 = (r_all[idx] ** 2)[:, None]
        hit = inside & (h2 <= r2)
        s = a - np.sqrt(np.maximum(r2 - h2, 0.0))
        depth = s * inv_norm  # z = s d_z
        hit &= (depth > cam.near) & (depth < cam.far)
        frag_pix.append((row * W + col)[hit])
        frag_depth.append(depth[hit])
        frag_idx.append(np.broadcast_to(idx[:, None], hit.shape)[hit])
    pix = np.concatenate(frag_pix)
    if len(pix) == 0:
        return empty
    depth = np.concatenate(frag_depth)
    index = np.concatenate(frag_idx)
    # z-buffer: sort by (pixel, depth); the first fragment of each pixel is its nearest hit
    order = np.lexsort((index, depth, pix))  # index breaks exact depth ties reproducibly
    pix, depth, index = pix[order], depth[order], index[order]
    first = np.ones(len(pix), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    return SphereHits(pix[first], depth[first], index[first])
