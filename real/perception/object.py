"""Object perception: multi-view depth images -> the object's particles (the paper's Sec. II-B).

    est = perceive_object(depths, rig.pinhole_cameras(), ObjectPerceptionConfig(count=300), rig)
    est.points          # [count, 3] float32 world, m: farthest point samples of the surface

Recipe: back-project every camera's depth into the world and fuse (cloud.fuse_depth) -> crop to
the rig's workspace box (a robot hand's pixels cleared first, by its FK mesh) -> find the table by
RANSAC and drop it and everything under it -> drop the returns near given hand points ->
statistical outlier removal -> (given the previous frame's estimate) its points that no camera
sees now carried over (memory.py) -> connected clusters -> normals by PCA, oriented to the camera
that saw each point -> the bottom face closed on the table inside the object's footprint -> Poisson
surface (grid, or open3d's octree) -> dense surface samples above the table -> farthest point
sampling to `count`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.real.perception import cloud as C
from crosshand.real.perception import surface as S


@dataclass
class ObjectPerceptionConfig:
    count: int = 300                      # No: particles of the world model
    hand_margin: float = 0.008            # m: points this close to the given hand points are the hand
    hand_tolerance: float = 0.005         # m: with a hand mesh, returns no deeper than its depth + this are the hand
    hand_dilation: float = 0.003          # m: ... or than the mesh's depth this far beside them (the real hand
                                          # off its posed mesh: joint-state latency, calibration; cloud.hand_pixels)
    plane_threshold: float = 0.003        # m: RANSAC inlier band of the table; points this close are table
    plane_iterations: int = 200
    outlier_k: int = 16                   # neighbours of the statistical outlier test
    outlier_std: float = 2.0              # ... and its threshold in standard deviations
    cluster_radius: float = 0.005         # m: points closer than this belong to one cluster
    cluster_min_fraction: float = 0.1     # clusters smaller than this share of the largest are dropped
    cluster_min_points: int = 30          # ... and clusters of fewer points (islands of table noise)
    normal_k: int = 16                    # neighbours of the PCA normal
    close_bottom: bool = True             # add the table inside the footprint as the object's bottom face
    method: str = "grid"                  # grid (numpy, always there) | open3d (optional extra)
    sample: str = "surface"               # surface (the paper: FPS of the surface) | volume (FPS of the
                                          # interior, like the simulator's MPM particles; grid method only)
    volume_inset: float = 0.0             # m: sample = volume keeps points at least this deep inside the
                                          # surface: a particle stands for the material around it, so its
                                          # centre sits half a particle spacing inside the boundary
    grid_spacing: float = 0.002           # m: the grid method's cell h
    open3d_depth: int = 7                 # octree depth of open3d's Poisson
    open3d_density_quantile: float = 0.02  # open3d: drop mesh vertices of the lowest density share
    open3d_samples: int = 20000           # open3d: area-uniform samples of the mesh before FPS
    trim: float = 0.004                   # m: surface samples farther than this from the cloud are dropped
    min_points: int = 50                  # fewer object points than this after cleaning: an error
    seed: int = 0                         # RANSAC, sampling and the FPS start
    memory: bool = True                   # given the previous frame's estimate, carry its points that no
                                          # camera sees now (hidden behind the hand; memory.py)
    memory_tolerance: float = 0.006       # m: a return within this of a remembered point's depth, or
                                          # deeper, is evidence about it (two readings' noise; memory.py)

    def validate(self, where: str = "perception.object") -> None:
        if self.count < 1:
            raise ConfigError(f"{where}.count must be >= 1, got {self.count}")
        if self.sample not in ("surface", "volume"):
            raise ConfigError(f"{where}.sample {self.sample!r}: choose surface or volume")
        if self.sample == "volume" and self.method != "grid":
            raise ConfigError(f"{where}: sample = volume needs method = grid (its indicator grid gives the interior)")
        if self.method not in S.METHODS:
            raise ConfigError(f"{where}.method {self.method!r}: choose one of {', '.join(S.METHODS)}")
        for name in ("plane_threshold", "grid_spacing", "trim", "outlier_std", "cluster_radius", "hand_margin",
                     "hand_tolerance", "memory_tolerance"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{where}.{name} must be > 0, got {getattr(self, name)}")
        if self.outlier_k < 2 or self.normal_k < 3 or self.plane_iterations < 1:
            raise ConfigError(f"{where}: outlier_k >= 2, normal_k >= 3 and plane_iterations >= 1 are needed")
        if self.hand_dilation < 0:
            raise ConfigError(f"{where}.hand_dilation must be >= 0 m, got {self.hand_dilation}")
        if self.volume_inset < 0:
            raise ConfigError(f"{where}.volume_inset must be >= 0 m, got {self.volume_inset}")
        if not 0 <= self.open3d_density_quantile < 1:
            raise ConfigError(f"{where}.open3d_density_quantile must lie in [0, 1), got {self.open3d_density_quantile}")


@dataclass
class ObjectEstimate:
    points: np.ndarray                    # [count, 3] float32 world, m
    cloud: np.ndarray                     # [n, 3] the cleaned measured object points (before reconstruction),
                                          # remembered ones included
    cloud_camera: np.ndarray              # [n] int: the camera that measured each cloud point
    surface: np.ndarray                   # [m, 3] the dense surface samples FPS chose from
    table: C.Plane                        # the table plane found
    counts: dict[str, int] = field(default_factory=dict)  # points left after each stage


def perceive_object(depths: Sequence[np.ndarray], cameras: Sequence, cfg: ObjectPerceptionConfig,
                    workspace_lo: Sequence[float], workspace_hi: Sequence[float],
                    hand_points: Optional[np.ndarray] = None, hand_mesh=None,
                    previous: Optional["ObjectEstimate"] = None) -> ObjectEstimate:
    """Depth images (one per camera, [H, W] m) -> ObjectEstimate. See the module doc.
    hand_mesh (vertices [V, 3] world, faces [F, 3]), a robot hand posed by FK: its pixels are
    cleared per camera (cloud.mask_hand_pixels). hand_points [M, 3] (e.g. an estimated human hand
    mesh's vertices and surface samples, spaced well under hand_margin): returns within hand_margin
    of them are removed. previous: the estimate of the frame before (with cfg.memory: what no camera
    sees now is carried from its cloud; memory.py)."""
    cfg.validate()
    rng = np.random.default_rng(cfg.seed)
    fused = C.fuse_depth(depths, cameras, workspace_lo, workspace_hi, hand_mesh, cfg.hand_tolerance,
                         cfg.hand_dilation)
    counts = {"fused": int(sum(fused.returns))}
    pts, cam = fused.points, fused.camera
    counts["cropped"] = len(pts)  # in the workspace (and not the hand's, with a hand mesh)
    plane = C.fit_table_plane(pts, cfg.plane_threshold, rng, cfg.plane_iterations)
    above = C.remove_table(pts, plane, cfg.plane_threshold)
    pts, cam = pts[above], cam[above]
    counts["above_table"] = len(pts)
    off_hand = C.away_from(pts, hand_points, cfg.hand_margin)
    pts, cam = pts[off_hand], cam[off_hand]
    counts["off_hand"] = len(pts)
    inl = C.statistical_outliers(pts, cfg.outlier_k, cfg.outlier_std)
    pts, cam = pts[inl], cam[inl]
    counts["inliers"] = len(pts)
    if previous is not None and cfg.memory and len(previous.cloud):
        from crosshand.real.perception.memory import carried

        keep = carried(previous.cloud, depths, cameras, cfg.memory_tolerance, hand_mesh)
        keep &= plane.signed_distance(previous.cloud) > cfg.plane_threshold  # above this frame's table
        pts = np.concatenate([pts, previous.cloud[keep]])
        cam = np.concatenate([cam, previous.cloud_camera[keep]])
        counts["carried"] = int(keep.sum())
    main = C.main_clusters(pts, cfg.cluster_radius, cfg.cluster_min_fraction, cfg.cluster_min_points)
    pts, cam = pts[main], cam[main]
    counts["clustered"] = len(pts)
    if len(pts) < cfg.min_points:
        raise ConfigError(f"object perception: {len(pts)} object points after cleaning (returns {counts['fused']}, "
                          f"in the workspace {counts['cropped']}, above the table {counts['above_table']}, "
                          f"outlier-free {counts['inliers']}), "
                          f"fewer than min_points = {cfg.min_points}: is the object in the workspace and in view?")
    eyes = np.stack([c.eye for c in cameras])[cam]
    normals = C.estimate_normals(pts, eyes, cfg.normal_k)
    oriented_pts, oriented_n = pts, normals
    table_z_of = (lambda xy: -(plane.offset + xy @ plane.normal[:2]) / plane.normal[2])
    if cfg.close_bottom:
        spacing = float(np.median(_nn_distance(pts)))
        bottom = S.table_footprint(pts, 0.0, max(spacing, 1e-4))
        bottom[:, 2] = table_z_of(bottom[:, :2])
        oriented_pts = np.concatenate([pts, bottom])
        oriented_n = np.concatenate([normals, np.tile(-plane.normal, (len(bottom), 1))])
        counts["bottom"] = len(bottom)
    if cfg.method == "open3d":
        surf = S.poisson_open3d(oriented_pts, oriented_n, cfg.open3d_depth, cfg.open3d_samples,
                                cfg.open3d_density_quantile, cfg.seed)
    else:
        grid = S.poisson_grid(oriented_pts, oriented_n, cfg.grid_spacing)
        surf = grid.surface_samples()
    # keep the supported surface: near a measured (or bottom) point, and not under the table
    from scipy.spatial import cKDTree

    near = cKDTree(oriented_pts).query(surf, distance_upper_bound=cfg.trim)[0] < cfg.trim
    surf = surf[near & (plane.signed_distance(surf) >= -0.5 * cfg.plane_threshold)]
    if cfg.sample == "volume":
        # interior nodes (chi > iso) at least volume_inset inside the surface and above the table
        inner = grid.interior_samples()
        inner = inner[plane.signed_distance(inner) >= cfg.volume_inset]
        if cfg.volume_inset > 0 and len(inner):
            depth = cKDTree(grid.surface_samples()).query(inner)[0]
            inner = inner[depth >= cfg.volume_inset]
        surf = inner
    counts["surface"] = len(surf)
    idx = S.farthest_points(surf, cfg.count, start=int(rng.integers(len(surf))) if len(surf) else 0)
    return ObjectEstimate(surf[idx].astype(np.float32), pts, cam, surf, plane, counts)


def _nn_distance(points: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree

    return cKDTree(points).query(points, k=2)[0][:, 1]
