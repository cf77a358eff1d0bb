"""Deployment targets as point clouds [M, 3] (m, world).

- flatten: the first perceived object pressed to `height_ratio` r of its height above the table,
  at constant volume (plasticine is incompressible): z' = z_table + r (z - z_table) and
  xy' = c + (xy - c) / sqrt(r) about the footprint's centroid c. What a press (PalmPress) does to a
  piece of dough, so a planner that works lowers the Chamfer distance to it: the easy target of the
  simulation tutorial and test.
- file: a point cloud from disk: .npy [N, 3] in m, or any file trimesh reads (a mesh is sampled by
  area); reduced to `count` points by FPS.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.real.deploy.config import TargetConfig
from crosshand.real.perception.surface import farthest_points


def flatten_target(points: np.ndarray, ratio: float, table_z: float) -> np.ndarray:
    out = np.array(points, dtype=np.float64, copy=True)
    c = out[:, :2].mean(0)
    out[:, 2] = table_z + ratio * (out[:, 2] - table_z)
    out[:, :2] = c + (out[:, :2] - c) / np.sqrt(ratio)
    return out


def load_point_cloud(path: str | Path, count: int) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"target file not found: {p}")
    if p.suffix == ".npy":
        try:
            pts = np.load(p, allow_pickle=False)
        except ValueError as e:
            raise ConfigError(f"{p}: not a numpy array file ({e})") from None
    else:
        import trimesh

        try:
            geom = trimesh.load(str(p), process=False)
        except Exception as e:  # trimesh raises many types for unreadable files
            raise ConfigError(f"{p}: not a readable point cloud or mesh ({e})") from None
        if hasattr(geom, "faces") and len(getattr(geom, "faces", [])):
            pts = np.asarray(geom.sample(max(20 * count, 5000), seed=0))
        else:
            pts = np.asarray(geom.vertices)
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ConfigError(f"{p}: a target point cloud must be finite [N, 3] (m), got shape {pts.shape}")
    if len(pts) > count:
        pts = pts[farthest_points(pts, count)]
    return pts


def build_target(cfg: TargetConfig, first_object: np.ndarray, table_z: float, count: int) -> np.ndarray:
    if cfg.kind == "flatten":
        return flatten_target(first_object, cfg.height_ratio, table_z)
    return load_point_cloud(cfg.path, cfg.count or count)
