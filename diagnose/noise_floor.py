"""The noise floor of a measurement: the residual a perfect model would leave.

From the data: in static frames (before the hand comes near) the object does not move, so the
distance of a frame's points to the surface through the other static frames' points is sensor
noise. Per point: a plane through its k nearest points of the pooled other frames (PCA); the
distance to it has variance sigma^2 (1 + 1/k) (the point's own noise plus the plane's), so
sigma = robust RMS / sqrt(1 + 1/k) (1.4826 MAD: outliers do not inflate it). Without two static
frames, the stated sensor model of the file (sigma_a + sigma_b z^2 at the cameras' distance).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from crosshand.core.errors import SchemaError
from crosshand.diagnose.measured import Measurement, static_frames

K_PLANE = 12


@dataclass
class NoiseFloor:
    sigma: float          # [m]
    source: str           # "static frames (n)" | "sensor model"
    n_points: int


def plane_distances(points: np.ndarray, reference: np.ndarray, k: int = K_PLANE) -> np.ndarray:
    tree = cKDTree(reference)
    _, idx = tree.query(points, k=k)
    nb = reference[idx]                       # [M, k, 3]
    c = nb.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(nb - c)
    normal = vt[:, 2, :]                      # smallest principal direction
    return np.abs(np.einsum("mi,mi->m", points - c[:, 0], normal))


def estimate(m: Measurement) -> NoiseFloor:
    frames = static_frames(m)
    if len(frames) >= 2:
        dists = []
        for t in frames:
            ref = np.concatenate([m.points(s) for s in frames if s != t])
            dists.append(plane_distances(m.points(t), ref))
        d = np.concatenate(dists)
        # median |N(0, s)| = 0.6745 s, so 1.4826 median |d| estimates the standard deviation of d
        sigma = 1.4826 * np.median(d) / np.sqrt(1.0 + 1.0 / K_PLANE)
        return NoiseFloor(float(sigma), f"static frames ({len(frames)})", int(len(d)))
    s = m.sensor
    if "sigma_a" in s and "sigma_b" in s and len(m.camera_eyes):
        z = np.linalg.norm(m.camera_eyes - m.points(0).mean(axis=0), axis=1).mean()
        return NoiseFloor(float(s["sigma_a"] + s["sigma_b"] * z * z), "sensor model", 0)
    raise SchemaError(f"{m.name}: no static frames before the hand comes near and no sensor model in the "
                      f"file's params; cannot estimate a noise floor")


def pooled(floors: list[NoiseFloor]) -> NoiseFloor:
    """One floor for several episodes of one rig (root mean square, weighted by points)."""
    w = np.array([max(f.n_points, 1) for f in floors], float)
    s = np.sqrt(np.sum(w * np.array([f.sigma for f in floors]) ** 2) / w.sum())
    return NoiseFloor(float(s), ", ".join(sorted({f.source.split(" (")[0] for f in floors})), int(w.sum()))
