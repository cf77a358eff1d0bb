"""Looking at data: frame a camera on particles, and render an episode file (or Episode) to a GIF.

    render_episode("runs/d/allegro/push/allegro-push-000003.h5", gif_path="ep3.gif")

Hand particles are coloured by link, object particles by how far they have moved since frame 0
(with correspondence) or by height (measured clouds), over a floor grid at z = 0.
"""
from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from crosshand.sim.render.camera import CameraConfig
from crosshand.sim.render.colors import RenderInputError, id_colors, scalar_colors
from crosshand.sim.render.images import render_sequence
from crosshand.sim.render.splat import StyleConfig, floor_grid

HAND_PALETTE = np.array([[0.45, 0.45, 0.50], [0.60, 0.60, 0.66], [0.35, 0.36, 0.42], [0.72, 0.72, 0.76]],
                        dtype=np.float32)  # greys, so the object's colour map stands out


def fit_camera(points: Sequence[np.ndarray], camera: CameraConfig | None = None, margin: float = 1.1) -> CameraConfig:
    """`camera` (default: CameraConfig()) aimed at the centre of the points' bounding box, with the
    distance (or orthographic height) at which the box's bounding sphere fills the view."""
    camera = camera or CameraConfig()
    pts = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points])
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise RenderInputError("fit_camera: no finite points to frame")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3) * margin
    target = tuple(float(c) for c in 0.5 * (lo + hi))
    aspect = camera.width / camera.height
    if camera.ortho_height is not None:
        return replace(camera, target=target, distance=3 * radius, ortho_height=2 * radius * max(1.0, 1.0 / aspect))
    half_v = math.radians(camera.fov_deg) / 2
    half = min(half_v, math.atan(math.tan(half_v) * aspect))  # the narrower of vertical and horizontal
    return replace(camera, target=target, distance=radius / math.sin(half))


def render_episode(episode, gif_path: str | os.PathLike | None = None, png_dir: str | os.PathLike | None = None,
                   camera: CameraConfig | None = None, style: StyleConfig | None = None,
                   fps: float | None = None, workers: int = 1, frames: slice | None = None) -> list[np.ndarray]:
    """Render an episode (an Episode or a path to an episode file) frame by frame.

    camera: its azimuth/elevation/size are kept, target and distance are fitted to the episode
    unless `camera` is given. fps defaults to real time (1/dt), at most 30. Returns the frames.
    """
    from crosshand.core.io import Episode, read_episode

    ep = episode if isinstance(episode, Episode) else read_episode(episode, frames=frames)
    if isinstance(episode, Episode) and frames is not None:
        ep = ep.frames(frames)
    hand, obj = ep.hand_particles, ep.object_particles  # [T, Ne, 3], [T, No, 3]
    if camera is None:
        camera = fit_camera([hand, obj])
    if ep.has_correspondence:
        moved = np.linalg.norm(obj - obj[:1], axis=2)  # [T, No] m since frame 0
        vmax = max(float(moved.max()), 1e-6)
        obj_rgb = np.stack([scalar_colors(m, "viridis", 0.0, vmax)[0] for m in moved])
        _, bar = scalar_colors(moved[0], "viridis", 0.0, vmax, label="moved [m]")
    else:
        z = obj[..., 2]
        obj_rgb = np.stack([scalar_colors(h, "viridis", float(z.min()), float(z.max()))[0] for h in z])
        _, bar = scalar_colors(z[0], "viridis", float(z.min()), float(z.max()), label="height [m]")
    hand_rgb = id_colors(ep.hand_link_ids, HAND_PALETTE)
    span = max(float(np.ptp(np.concatenate([hand[..., :2].ravel(), obj[..., :2].ravel()]))), 0.05)
    center = tuple(float(c) for c in np.concatenate([hand, obj], axis=1)[..., :2].reshape(-1, 2).mean(axis=0))
    grid = floor_grid(extent=0.75 * span, spacing=round(span / 6, 3) or 0.01, center=center, camera=camera)
    titles = [f"{ep.embodiment} {ep.task} ({ep.domain})  t = {t * ep.dt:.2f} s" for t in range(ep.n_frames)]
    if fps is None:
        fps = min(30.0, 1.0 / ep.dt)
    return render_sequence([grid, obj, hand], ["0.82", obj_rgb, hand_rgb], camera, style=style, radii=[1, 2, 2],
                           colorbar=bar, titles=titles, png_dir=png_dir,
                           gif_path=None if gif_path is None else Path(gif_path), fps=fps, workers=workers)
