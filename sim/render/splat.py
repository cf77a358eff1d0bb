"""Point splatting in numpy: every particle is a screen-space disc, nearer discs hide farther ones.

Visibility is an integer z-buffer. The visible points of all sets are ranked by depth (0 =
nearest); each disc fragment gets the key `rank * K + offset_index` (K = fragments of the largest
disc), and every pixel keeps the smallest key (`np.minimum.at`). That is exact depth ordering
between points (exactly equal depths are broken arbitrarily but reproducibly) and deterministic, unlike
"last write wins" fancy assignment, whose order numpy does not promise. The winning key gives
back both the point (its colour, its depth) and the disc offset (for rim shading) per pixel.

Cost is one argsort of N depths plus N * K fragment updates: ~1.3M for 100k points of radius 2.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crosshand.sim.render.camera import CameraConfig
from crosshand.sim.render.colors import ColorBar, RenderInputError, resolve_colors


@dataclass
class StyleConfig:
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)  # RGB in [0, 1]
    point_radius_px: float = 2.0  # disc radius of every set unless render_frame gets `radii`
    depth_shading: float = 0.35  # farthest point is darkened by this fraction vs the nearest (0 = off)
    sphere_shading: float = 0.3  # a disc's rim is darkened by this fraction, a ball-like look (0 = off)
    depth_range: tuple[float, float] | None = None  # m, range mapped by depth shading; None = per frame


def disc_offsets(radius_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel offsets (drow, dcol) [K] covering a disc of this radius, and each one's distance from
    the centre as a fraction of the radius in [0, 1) (for rim shading). Radius 0 is one pixel."""
    if not radius_px >= 0:
        raise RenderInputError(f"point radius must be >= 0 px, got {radius_px}")
    r = int(np.ceil(radius_px))
    dr, dc = np.mgrid[-r:r + 1, -r:r + 1]
    d2 = dr ** 2 + dc ** 2
    # + 0.25: include pixels whose centre is within half a pixel of the rim, so radius 1 is a
    # plus sign and radius 2 a 13-pixel disc rather than a lonely centre pixel.
    keep = d2 <= radius_px ** 2 + 0.25
    # Order by distance so offset index 0 is the centre (ties between fragments of one point
    # never matter, but a stable order keeps renders reproducible).
    order = np.argsort(d2[keep], kind="stable")
    rim = np.sqrt(d2[keep][order]) / (radius_px + 0.5)
    return dr[keep][order], dc[keep][order], rim.astype(np.float32)


def _check_points(points: Any, i: int) -> np.ndarray:
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise RenderInputError(f"point set {i}: expected an array [N, 3], got shape {arr.shape}")
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise RenderInputError(f"point set {i}: {int((~finite).sum())} points are NaN/inf "
                               f"(first at index {bad}: {arr[bad].tolist()})")
    return arr


def render_frame(points_list: Sequence[np.ndarray], colors_list: Sequence[Any], camera: CameraConfig,
                 style: StyleConfig | None = None, radii: Sequence[float] | None = None,
                 colorbar: ColorBar | None = None, title: str | None = None) -> np.ndarray:
    """Draw several point sets (hand, object, floor hint, ...) into one image.

    points_list: arrays [N_i, 3] in world coordinates (m). colors_list: one colour spec per set
    (see crosshand.sim.render.colors). radii: disc radius per set in pixels (default style.point_radius_px).
    Returns the image [H, W, 3] uint8.
    """
    style = style or StyleConfig()
    camera.validate()
    if len(points_list) != len(colors_list):
        raise RenderInputError(f"{len(points_list)} point sets but {len(colors_list)} colour specs")
    radii = [style.point_radius_px] * len(points_list) if radii is None else list(radii)
    if len(radii) != len(points_list):
        raise RenderInputError(f"{len(points_list)} point sets but {len(radii)} radii")
    H, W = camera.height, camera.width

    offsets = [disc_offsets(r) for r in radii]
    K = max((len(o[0]) for o in offsets), default=1)
    rim_table = np.zeros((max(len(offsets), 1), K), dtype=np.float32)
    for s, (_, _, rim) in enumerate(offsets):
        rim_table[s, :len(rim)] = rim

    cols, rows, depths, colors, set_ids = [], [], [], [], []
    for s, (pts, spec) in enumerate(zip(points_list, colors_list)):
        pts = _check_points(pts, s)
        rgb = resolve_colors(spec, len(pts), what=f"colours of point set {s}")
        uv, depth = camera.project(pts)
        reach = np.ceil(radii[s]) + 1
        vis = ((depth > camera.near) & (uv[:, 0] > -reach) & (uv[:, 0] < W + reach)
               & (uv[:, 1] > -reach) & (uv[:, 1] < H + reach))
        cols.append(np.floor(uv[vis, 0]).astype(np.int64))
        rows.append(np.floor(uv[vis, 1]).astype(np.int64))
        depths.append(depth[vis])
        colors.append(rgb[vis])
        set_ids.append(np.full(int(vis.sum()), s, dtype=np.int32))

    image = np.empty((H * W, 3), dtype=np.float32)
    image[:] = np.asarray(style.background, dtype=np.float32)
    col, row = np.concatenate(cols or [[]]).astype(np.int64), np.concatenate(rows or [[]]).astype(np.int64)
    n = len(col)
    if n:
        depth = np.concatenate(depths)
        order = np.argsort(depth)  # nearest first (introsort: 6x faster than a stable sort)
        rank = np.empty(n, dtype=np.int64)
        rank[order] = np.arange(n)
        set_id = np.concatenate(set_ids)
        # int32 keys and pixel indices halve the memory traffic; int64 only when they would overflow.
        itype = np.int32 if n * K < np.iinfo(np.int32).max and H * W < np.iinfo(np.int32).max else np.int64
        empty = np.iinfo(itype).max
        zbuf = np.full(H * W, empty, dtype=itype)
        start = 0
        for s, (dr, dc, _) in enumerate(offsets):
            m = len(set_ids[s])
            if m == 0:
                continue
            r0, c0 = row[start:start + m], col[start:start + m]
            pix0 = (r0 * W + c0).astype(itype)
            key0 = (rank[start:start + m] * K).astype(itype)
            d_pix = (dr * W + dc).astype(itype)
            d_key = np.arange(len(dr), dtype=itype)
            # Discs entirely inside the image (almost all) need no per-fragment bounds test.
            reach = int(max(np.abs(dr).max(), np.abs(dc).max()))
            interior = (r0 >= reach) & (r0 < H - reach) & (c0 >= reach) & (c0 < W - reach)
            inn = np.flatnonzero(interior)
            np.minimum.at(zbuf, (pix0[inn, None] + d_pix[None, :]).ravel(),
                          (key0[inn, None] + d_key[None, :]).ravel())
            edge = np.flatnonzero(~interior)
            if len(edge):
                r = r0[edge, None] + dr[None, :]  # [m_edge, K_s]
                c = c0[edge, None] + dc[None, :]
                inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
                np.minimum.at(zbuf, (r * W + c)[inside].astype(itype),
                              (key0[edge, None] + d_key[None, :])[inside])
            start += m
        covered = np.flatnonzero(zbuf != empty)
        win = zbuf[covered].astype(np.int64)
        point = order[win // K]
        shade = np.ones(len(covered), dtype=np.float32)
        if style.depth_shading:
            lo, hi = style.depth_range if style.depth_range is not None else (depth.min(), depth.max())
            t = np.clip((depth[point] - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
            shade *= 1.0 - style.depth_shading * t.astype(np.float32)
        if style.sphere_shading:
            rim = rim_table[set_id[point], win % K]
            shade *= 1.0 - style.sphere_shading * rim ** 2
        image[covered] = np.concatenate(colors)[point] * shade[:, None]
    out = (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8).reshape(H, W, 3)
    if colorbar is not None or title:
        from crosshand.sim.render.overlay import draw_overlays

        out = draw_overlays(out, colorbar=colorbar, title=title)
    return out


def floor_grid(extent: float = 0.3, spacing: float = 0.05, z: float = 0.0,
               center: tuple[float, float] = (0.0, 0.0), density: float | None = None,
               camera: CameraConfig | None = None) -> np.ndarray:
    """Points [N, 3] along the lines of a square floor grid (a depth cue under the particles):
    lines every `spacing` m over [-extent, extent] around `center`, `density` points per metre
    (default: 2 per pixel at the camera's target distance, so lines look solid; 400 without a camera)."""
    if density is None:
        density = 400.0 if camera is None else 2.0 * float(camera.pixels_per_metre())
    if not (extent > 0 and spacing > 0 and density > 0):
        raise RenderInputError(f"floor grid needs positive extent, spacing and density, got "
                               f"{extent}, {spacing}, {density}")
    ticks = np.arange(-extent, extent + 1e-9, spacing)
    along = np.linspace(-extent, extent, max(2, int(2 * extent * density)))
    a, t = np.meshgrid(along, ticks, indexing="ij")
    a, t = a.ravel(), t.ravel()
    xs = np.concatenate([a, t]) + center[0]
    ys = np.concatenate([t, a]) + center[1]
    return np.stack([xs, ys, np.full_like(xs, z)], axis=1)
