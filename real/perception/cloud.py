"""Point-cloud stages of object perception (numpy + scipy): depth images -> fused world cloud ->
workspace crop -> table plane removal -> statistical outlier removal -> oriented normals.

Each stage is a pure function of arrays, so the pipeline (object.py) reads as a recipe and each
stage is tested on its own closed form.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError


@dataclass
class FusedCloud:
    points: np.ndarray  # [N, 3] float64 world, m
    camera: np.ndarray  # [N] int: index of the camera that measured the point (orients its normal)
    returns: list[int] = field(default_factory=list)  # per camera: valid returns before cropping


def depth_to_points(depth: np.ndarray, cam) -> np.ndarray:
    """A depth image [H, W] (m, z in the camera frame; 0 or NaN: no return) -> world points [M, 3]
    through the pixel centres (crosshand.sim.observe.PinholeCamera.backproject). Returns outside
    (near, far) are discarded, as the sensor would."""
    pix, z = valid_returns(depth, cam)
    return cam.backproject(pix, z)


def valid_returns(depth: np.ndarray, cam) -> tuple[np.ndarray, np.ndarray]:
    """The flat pixel indices [M] with a return inside (near, far), and their depths [M] (m); the
    image's shape is checked against the calibration."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != (cam.height, cam.width):
        raise ConfigError(f"camera {cam.name}: depth image is {depth.shape}, calibration says "
                          f"{(cam.height, cam.width)} (height, width)")
    flat = depth.ravel()
    pix = np.flatnonzero(np.isfinite(flat) & (flat > cam.near) & (flat < cam.far))
    return pix, flat[pix]


def hand_pixels(cam, pix: np.ndarray, depth: np.ndarray, hand_mesh, tolerance: float,
                dilation: float = 0.0) -> np.ndarray:
    """[M] bool: the returns (flat pixels `pix`, depths `depth`) that are the hand's: the hand's mesh
    (vertices [V, 3] world, faces [F, 3]; from FK of the measured joints) crosses the pixel's ray no
    farther than the measured depth + tolerance. Per pixel, so dough right beside or under the hand
    is kept, unlike a 3D distance mask.

    dilation (m): how far the real hand may lie beside its posed mesh (the joints read a frame
    before or after the image, the hand-eye calibration, the mesh against the real links). The
    mesh's depth image is widened by that much, projected at the hand's nearest depth
    (r = ceil(fx dilation / z_min) pixels): a return is the hand's when it is no deeper than the
    deepest mesh depth within r pixels + tolerance. Measured on a finger 3 mm over a dough with its
    mesh moved 2 (4) mm sideways: 181 (547) of its returns were taken for dough without it."""
    from crosshand.sim.observe.mesh_rays import mesh_depth

    if len(pix) == 0:
        return np.zeros(0, dtype=bool)
    V, F = hand_mesh
    if dilation <= 0:
        return mesh_depth(cam, pix, V, F) <= depth + tolerance
    uv, zv = cam.project(np.asarray(V, np.float64))
    if not np.all(zv > cam.near):  # part of the hand at or behind the camera: no image box; per pixel only
        return mesh_depth(cam, pix, V, F) <= depth + tolerance
    from scipy.ndimage import maximum_filter

    r = int(np.ceil(cam.K[0, 0] * dilation / float(zv.min())))
    lo = np.floor(uv.min(0)).astype(int) - r - 1
    hi = np.ceil(uv.max(0)).astype(int) + r + 1
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [cam.width - 1, cam.height - 1])
    out = np.zeros(len(pix), dtype=bool)
    if np.any(hi < lo):
        return out  # the hand is outside the image
    vv, uu = np.mgrid[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
    box = mesh_depth(cam, (vv * cam.width + uu).ravel(), V, F).reshape(vv.shape)
    box[~np.isfinite(box)] = -np.inf  # a miss widens nothing
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    widest = maximum_filter(box, footprint=(xx * xx + yy * yy) <= r * r, mode="constant", cval=-np.inf)
    u, v = pix % cam.width, pix // cam.width
    inside = (u >= lo[0]) & (u <= hi[0]) & (v >= lo[1]) & (v <= hi[1])
    out[inside] = widest[v[inside] - lo[1], u[inside] - lo[0]] >= depth[inside] - tolerance
    return out


def fuse_depth(depths: Sequence[np.ndarray], cameras: Sequence, lo: Optional[Sequence[float]] = None,
               hi: Optional[Sequence[float]] = None, hand_mesh=None, hand_tolerance: float = 0.005,
               hand_dilation: float = 0.0) -> FusedCloud:
    """Every camera's depth image back-projected into the world frame, cropped to the box [lo, hi]
    (if given), the hand's returns dropped (if its posed mesh is given: hand_pixels, with its
    tolerance and dilation), and concatenated. `returns`: the valid returns before cropping, per camera."""
    if len(depths) != len(cameras):
        raise ConfigError(f"{len(depths)} depth images for {len(cameras)} cameras")
    pts, cams, returns = [], [], []
    for k, (d, cam) in enumerate(zip(depths, cameras)):
        pix, z = valid_returns(d, cam)
        returns.append(len(pix))
        p = cam.backproject(pix, z)
        if lo is not None:
            keep = crop_box(p, lo, hi)
            pix, z, p = pix[keep], z[keep], p[keep]
        if hand_mesh is not None:
            keep = ~hand_pixels(cam, pix, z, hand_mesh, hand_tolerance, hand_dilation)
            p = p[keep]
        pts.append(p)
        cams.append(np.full(len(p), k, dtype=np.int64))
    if not pts:
        return FusedCloud(np.zeros((0, 3)), np.zeros(0, np.int64), [])
    return FusedCloud(np.concatenate(pts), np.concatenate(cams), returns)


def crop_box(points: np.ndarray, lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """[N] bool: inside the axis-aligned box [lo, hi] (m)."""
    return np.all((points >= np.asarray(lo)) & (points <= np.asarray(hi)), axis=1)


@dataclass
class Plane:
    normal: np.ndarray  # [3] unit, pointing up (n_z > 0)
    offset: float       # plane: n . x + offset = 0
    inliers: int

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset


def fit_table_plane(points: np.ndarray, threshold: float, rng: np.random.Generator, iterations: int = 200,
                    max_tilt_deg: float = 20.0) -> Plane:
    """RANSAC for the table: the plane with the most points within `threshold` (m) among planes
    whose normal is within `max_tilt_deg` of world +z (so a large flat face of the object, e.g. a
    box's side, is never taken for the table), refined by least squares on its inliers.

    Iterations: with inlier share w the chance that none of k three-point samples is all-inlier is
    (1 - w^3)^k; the table is most of a cropped workspace (w >= 0.3) so k = 200 leaves < 1e-2."""
    n = len(points)
    if n < 3:
        raise ConfigError(f"table plane: {n} points, need at least 3 (nothing seen inside the workspace?)")
    cos_tilt = np.cos(np.radians(max_tilt_deg))
    idx = rng.integers(0, n, size=(iterations, 3))
    a, b, c = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    nrm = np.cross(b - a, c - a)
    length = np.linalg.norm(nrm, axis=1)
    ok = length > 1e-12
    nrm[ok] /= length[ok, None]
    nrm *= np.where(nrm[:, 2:3] < 0, -1.0, 1.0)
    ok &= nrm[:, 2] >= cos_tilt
    if not ok.any():
        raise ConfigError(f"table plane: no near-horizontal plane (within {max_tilt_deg} deg of +z) among "
                          f"{iterations} samples of {n} points")
    best, best_count = -1, -1
    for i in np.flatnonzero(ok):  # [k] candidates, each counted over all points
        count = int(np.count_nonzero(np.abs((points - a[i]) @ nrm[i]) < threshold))
        if count > best_count:
            best, best_count = i, count
    inl = np.abs((points - a[best]) @ nrm[best]) < threshold
    # least squares: the normal is the direction of least variance of the inliers
    q = points[inl]
    centre = q.mean(0)
    _, _, vt = np.linalg.svd(q - centre, full_matrices=False)
    normal = vt[-1] * (1.0 if vt[-1][2] >= 0 else -1.0)
    return Plane(normal, float(-normal @ centre), int(inl.sum()))


def remove_table(points: np.ndarray, plane: Plane, threshold: float) -> np.ndarray:
    """[N] bool: points more than `threshold` above the table (the table and anything under it go)."""
    return plane.signed_distance(points) > threshold


def away_from(points: np.ndarray, exclude: np.ndarray, margin: float) -> np.ndarray:
    """[N] bool: farther than `margin` (m) from every point of `exclude` [M, 3] (the hand: its FK
    particles or its mesh's vertices and surface samples; the object is what is left)."""
    from scipy.spatial import cKDTree

    if exclude is None or len(exclude) == 0 or len(points) == 0:
        return np.ones(len(points), dtype=bool)
    d = cKDTree(np.asarray(exclude, np.float64)).query(points, distance_upper_bound=margin)[0]
    return ~(d < margin)


def statistical_outliers(points: np.ndarray, k: int = 16, std_ratio: float = 2.0) -> np.ndarray:
    """[N] bool keep-mask: a point whose mean distance to its k nearest neighbours exceeds the
    cloud's mean of that quantity by more than std_ratio standard deviations is an outlier (a flying
    pixel at a depth edge, a wrong stereo match)."""
    from scipy.spatial import cKDTree

    n = len(points)
    if n <= k:
        return np.ones(n, dtype=bool)
    d, _ = cKDTree(points).query(points, k=k + 1)  # the first neighbour is the point itself
    mean_d = d[:, 1:].mean(1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def estimate_normals(points: np.ndarray, eyes: np.ndarray, k: int = 16) -> np.ndarray:
    """[N, 3] unit normals: the least-variance direction of each point's k nearest neighbours (PCA),
    flipped to face the camera that saw it (`eyes` [N, 3], its optical centre): a surface seen by a
    camera faces it, so the normal points out of the object."""
    from scipy.spatial import cKDTree

    k = min(k, len(points))
    _, nb = cKDTree(points).query(points, k=k)
    q = points[nb] - points[nb].mean(1, keepdims=True)  # [N, k, 3]
    cov = np.einsum("nki,nkj->nij", q, q)
    _, vec = np.linalg.eigh(cov)  # ascending eigenvalues
    nrm = vec[:, :, 0]
    flip = np.einsum("ni,ni->n", nrm, eyes - points) < 0
    nrm[flip] *= -1
    return nrm


def chamfer(x: np.ndarray, y: np.ndarray) -> float:
    """Symmetric Chamfer distance (m): mean nearest-neighbour distance x -> y plus y -> x, the
    definition of crosshand.learn.losses.chamfer (not squared)."""
    from scipy.spatial import cKDTree

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    return float(cKDTree(y).query(x)[0].mean() + cKDTree(x).query(y)[0].mean())


def main_clusters(points: np.ndarray, radius: float, min_fraction: float = 0.1, min_points: int = 1) -> np.ndarray:
    """[N] bool keep-mask: points of the connected components (points closer than `radius` are
    linked) holding at least `min_fraction` of the largest one and at least `min_points`. Table noise that survived the plane
    cut and stray returns form small islands; the object is one large component (or a few, when
    the hand hides its middle from every camera)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=bool)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label)
    return (size[label] >= min_fraction * size.max()) & (size[label] >= min_points)
