"""Measured episodes as the diagnosis reads them: clouds, hand particles, static frames."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crosshand.core.errors import SchemaError


@dataclass
class Measurement:
    name: str
    dt: float                     # s between frames
    clouds: np.ndarray            # [T, No, 3] observed object points (no correspondences)
    real: np.ndarray              # [T, No] bool: a measured point (not a repeat)
    hand: np.ndarray              # [T, Ne, 3] hand surface particles
    link_ids: np.ndarray          # [Ne]
    link_names: list[str]
    has_correspondence: bool
    sensor: dict                  # the file's public sensor model (params.sensor), may be {}
    camera_eyes: np.ndarray       # [n_cam, 3] nominal camera positions (empty if none)

    @property
    def n_frames(self) -> int:
        return len(self.clouds)

    def points(self, t: int) -> np.ndarray:
        """Measured points of frame t (repeats dropped)."""
        return self.clouds[t][self.real[t]].astype(np.float64)


def read_measurement(path: str | Path) -> Measurement:
    from crosshand.core.io import read_episode

    ep = read_episode(path)
    T, No = ep.object_particles.shape[:2]
    real = np.asarray(ep.extra.get("object_visible", np.ones((T, No), bool)), bool)
    if real.shape != (T, No):
        real = np.ones((T, No), bool)
    if not real.any(axis=1).all():
        raise SchemaError(f"{path}: frames {np.flatnonzero(~real.any(axis=1)).tolist()} have no measured point")
    eyes = np.zeros((0, 3))
    if "camera_extrinsics" in ep.extra_static:
        eyes = np.asarray(ep.extra_static["camera_extrinsics"], np.float64)[:, :3, 3]
    params = ep.meta.params if isinstance(ep.meta.params, dict) else json.loads(ep.meta.params or "{}")
    return Measurement(Path(path).stem, float(ep.dt), np.asarray(ep.object_particles, np.float64), real,
                       np.asarray(ep.hand_particles, np.float64), np.asarray(ep.hand_link_ids),
                       list(ep.meta.link_names), bool(ep.meta.has_correspondence),
                       dict(params.get("sensor", {})), eyes)


def hand_object_distance(m: Measurement) -> np.ndarray:
    """[T] distance from the hand particles to the nearest measured object point [m]."""
    from scipy.spatial import cKDTree

    out = np.zeros(m.n_frames)
    for t in range(m.n_frames):
        d, _ = cKDTree(m.points(t)).query(m.hand[t])
        out[t] = d.min()
    return out


def static_frames(m: Measurement, clearance: float = 0.01) -> np.ndarray:
    """Frames before the hand first comes within `clearance` of the object (the object at rest)."""
    d = hand_object_distance(m)
    near = np.flatnonzero(d < clearance)
    first = int(near[0]) if near.size else m.n_frames
    return np.arange(max(first - 1, 0))  # the frame before the touch may already be loaded


ACTION_KINDS = ("vertical", "horizontal", "grasp")


def action_kind(m: Measurement, share: float = 0.15) -> str:
    """What the hand did to the object, from the measured hand alone: moved sideways (a push or a
    slide: its centroid travels horizontally by more than `share` of the object's width), changed
    the spread of its links by that much (a pinch or a grasp), or else moved vertically (a press).
    Stratifies the calibration / held-out split and the held-out statistics."""
    width = float(np.max(np.ptp(m.points(0)[:, :2], axis=0)))
    c = m.hand.mean(axis=1)
    horizontal = float(np.max(np.ptp(c[:, :2], axis=0)))
    spread = 0.0
    links = np.unique(m.link_ids)
    if len(links) > 1:
        cents = np.stack([m.hand[:, m.link_ids == k].mean(axis=1) for k in links], axis=1)  # [T, L, 3]
        gap = np.linalg.norm(cents - cents.mean(axis=1, keepdims=True), axis=2).mean(axis=1)
        spread = 2.0 * float(np.ptp(gap))
    if max(horizontal, spread) < share * width:
        return "vertical"
    return "horizontal" if horizontal >= spread else "grasp"
