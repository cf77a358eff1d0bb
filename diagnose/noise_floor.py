"""The noise floor of a measurement: the residual a perfect model would leave.

From the data: in static frames (before the hand comes near) the object is at rest, so the
scatter of the measured points about the surface they sample is sensor noise. Per point: a plane
through its k nearest other points of the pooled static frames (its own frame's included: leave
one out, PCA); the distance to it has variance sigma^2 (1 + 1/k) (the point's own noise plus the
plane's), so sigma = robust RMS / sqrt(1 + 1/k) (1.4826 MAD: outliers do not inflate it).

An object that still moves in its "static" frames (settling onto the table, a slow creep) would
put that motion into the distance to the other frames' surface, and the floor with it: so every
other static frame is first aligned to the point's frame by the translation that best closes its
point-to-plane distances (three Gauss-Newton steps; a drop or a drift is rigid, a sag below the
noise), and the point's own frame is in the reference too (leave one out). Measured on the
diagnosis benchmark's unsettled doughs (a 1-3 mm drop in the rest frames, 0.8 mm depth noise):
the other frames unaligned gave 1.2-2.1 mm per episode; leave one out with them 0.75-0.93 mm;
on settled doughs 0.61-0.80 mm (the true model's own residual there: 0.68 mm). A plane through
k = 8 neighbours spans about one cloud spacing (12 spanned the curvature of the edges). Without a static frame, the stated sensor model of the file (sigma_a + sigma_b z^2
at the cameras' distance).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from crosshand.core.errors import SchemaError
from crosshand.diagnose.measured import Measurement, static_frames

K_PLANE = 8


@dataclass
class NoiseFloor:
    sigma: float          # [m]
    source: str           # "static frames (n)" | "sensor model"
    n_points: int


def plane_distances(points: np.ndarray, reference: np.ndarray, k: int = K_PLANE,
                    leave_one_out: bool = False) -> np.ndarray:
    """Distance of every point to the plane through its k nearest reference points (PCA).
    leave_one_out: the points are themselves in the reference; each one's own entry (its nearest,
    at distance 0) is skipped."""
    return np.abs(plane_fits(points, reference, k, leave_one_out)[0])


def plane_fits(points: np.ndarray, reference: np.ndarray, k: int,
               leave_one_out: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance [M] of every point to the plane through its k nearest reference points and
    the planes' unit normals [M, 3] (leave_one_out as in plane_distances)."""
    _, idx = cKDTree(reference).query(points, k=k + 1 if leave_one_out else k)
    if leave_one_out:
        idx = idx[:, 1:]
    nb = reference[idx]                       # [M, k, 3]
    c = nb.mean(axis=1)
    _, _, vt = np.linalg.svd(nb - c[:, None])
    normal = vt[:, 2, :]                      # the direction of least spread
    return np.einsum("mi,mi->m", points - c, normal), normal


def aligned(reference: np.ndarray, points: np.ndarray, k: int = K_PLANE, steps: int = 3) -> np.ndarray:
    """`reference` translated onto `points`: the shift minimising the squared point-to-plane
    distances of `points` (Gauss-Newton; directions the surface does not constrain, such as
    sliding along a plane, stay at zero: the least-norm step)."""
    shift = np.zeros(3)
    for _ in range(steps):
        d, n = plane_fits(points, reference + shift, k)
        keep = np.abs(d) <= 3.0 * 1.4826 * np.median(np.abs(d)) + 1e-12   # outliers do not pull
        step, *_ = np.linalg.lstsq(n[keep], d[keep], rcond=1e-3)
        shift += step
    return reference + shift


def estimate(m: Measurement) -> NoiseFloor:
    frames = static_frames(m)
    n_pts = sum(len(m.points(t)) for t in frames)
    if n_pts > 4 * K_PLANE:
        dists = []
        for t in frames:
            own = m.points(t)
            others = [aligned(m.points(s), own) for s in frames if s != t]
            # own points first: the nearest of each query is itself, skipped (leave one out)
            dists.append(plane_distances(own, np.concatenate([own] + others), leave_one_out=True))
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
