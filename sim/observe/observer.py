"""Multi-view depth observation of an object: what a calibrated RGB-D rig measures of a particle body.

Per frame and camera (the TRUE camera: nominal extrinsics moved by the episode's calibration
error, if any):
  1. depth of the object's surface per pixel: the union of balls of radius `surface_radius` around
     the object particles (crosshand.sim.observe.spheres): a point behind another part is never seen;
  2. hand occlusion: the pixel is dropped where the hand is nearer along the same ray (its link
     meshes by ray casting, crosshand.sim.observe.mesh_rays; or its particles as balls);
  3. sensor errors (crosshand.sim.observe.noise): depth noise sigma(z) = a + b z^2, bias, outliers, dropout;
  4. back-projection with the NOMINAL calibration into the world frame (so an extrinsic error
     shows up as a rigid misplacement of that camera's points, as on a real rig), cropped to the
     workspace box.
The views are fused (concatenated), thinned to one random point per voxel (multi-view overlap
would otherwise weight the parts seen by several cameras), and resampled to a fixed `count`:
a random subset when there are more points, all points plus random repeats (marked not `real`)
when there are fewer, then shuffled. Point i of one frame has nothing to do with point i of the
next: there are no correspondences.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.core.frames import axis_angle_to_quat, quat_to_matrix
from crosshand.sim.observe.camera import CameraPose, DepthCameraConfig, Intrinsics, PinholeCamera
from crosshand.sim.observe.noise import DepthNoise
from crosshand.sim.observe.spheres import render_spheres

OCCLUSION_MODES = ("mesh", "particles", "none")


def ring_cameras(n: int = 4, distance: float = 0.55, elevation_deg: float = 40.0,
                 target: Sequence[float] = (0.0, 0.0, 0.02), azimuth0_deg: float = 45.0,
                 intrinsics: Optional[Intrinsics] = None) -> list[DepthCameraConfig]:
    """n cameras evenly spaced in azimuth on a sphere around `target`, all looking at it."""
    cams = []
    for k in range(n):
        az = math.radians(azimuth0_deg + 360.0 * k / n)
        el = math.radians(elevation_deg)
        eye = [target[0] + distance * math.cos(el) * math.cos(az), target[1] + distance * math.cos(el) * math.sin(az),
               target[2] + distance * math.sin(el)]
        cams.append(DepthCameraConfig(name=f"cam{k}", intrinsics=intrinsics or Intrinsics(),
                                      pose=CameraPose(eye=[round(x, 6) for x in eye], target=list(target))))
    return cams


@dataclass
class ObserverConfig:
    cameras: list[DepthCameraConfig] = field(default_factory=ring_cameras)
    surface_radius: float = 0.003  # m: ball radius of an object particle (about half the particle spacing)
    hand_occlusion: str = "mesh"  # mesh (link meshes) | particles (hand particles as balls) | none
    hand_particle_radius: float = 0.005  # m, for hand_occlusion = particles
    noise: DepthNoise = field(default_factory=DepthNoise)
    count: int = 300  # points per frame after resampling (No)
    voxel: float = 0.002  # m: keep one point per voxel of this size before resampling; 0: off
    workspace_lo: list[float] = field(default_factory=lambda: [-0.3, -0.3, 0.001])  # m: crop box (drops the table)
    workspace_hi: list[float] = field(default_factory=lambda: [0.3, 0.3, 0.4])  # m
    warp_device: str = "cpu"  # where hand-mesh rays are cast

    def validate(self, where: str = "observe") -> None:
        if not self.cameras:
            raise ConfigError(f"{where}.cameras: at least one camera is needed")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ConfigError(f"{where}.cameras: names must be unique, got {names}")
        for i, c in enumerate(self.cameras):
            c.validate(f"{where}.cameras[{i}] ({c.name})")
        if not self.surface_radius > 0:
            raise ConfigError(f"{where}.surface_radius must be > 0 m, got {self.surface_radius}")
        if self.hand_occlusion not in OCCLUSION_MODES:
            raise ConfigError(f"{where}.hand_occlusion {self.hand_occlusion!r}: choose one of {', '.join(OCCLUSION_MODES)}")
        if not self.hand_particle_radius > 0:
            raise ConfigError(f"{where}.hand_particle_radius must be > 0 m, got {self.hand_particle_radius}")
        if self.count < 1:
            raise ConfigError(f"{where}.count must be >= 1, got {self.count}")
        if self.voxel < 0:
            raise ConfigError(f"{where}.voxel must be >= 0 m, got {self.voxel}")
        if len(self.workspace_lo) != 3 or len(self.workspace_hi) != 3 or not np.all(
                np.less(self.workspace_lo, self.workspace_hi)):
            raise ConfigError(f"{where}: workspace_lo < workspace_hi needs 3 numbers each, got "
                              f"{self.workspace_lo}, {self.workspace_hi}")
        self.noise.validate(f"{where}.noise")


@dataclass
class FrameObservation:
    points: np.ndarray  # [count, 3] float32 world, m
    real: np.ndarray  # [count] bool: a measured point (False: a repeat padding the cloud to count)
    n_measured: int  # points after fusion and voxel thinning, before resampling
    per_camera: np.ndarray  # [n_cam] int: points each camera contributed (after cropping)


def extrinsic_offset(translation: Sequence[float], rotvec: Sequence[float]) -> np.ndarray:
    """World-frame rigid transform [4, 4] from a translation (m) and a rotation vector (rad)."""
    T = np.eye(4)
    rv = np.asarray(rotvec, dtype=np.float64)
    angle = float(np.linalg.norm(rv))
    if angle > 0:
        T[:3, :3] = quat_to_matrix(axis_angle_to_quat(rv / angle, angle))
    T[:3, 3] = translation
    return T


class DepthObserver:
    """Observes particle scenes through the configured rig. Cameras are built once."""

    def __init__(self, cfg: ObserverConfig):
        cfg.validate()
        self.cfg = cfg
        self.cameras = [PinholeCamera.from_config(c) for c in cfg.cameras]

    @property
    def intrinsics(self) -> np.ndarray:
        """[n_cam, 3, 3] nominal K of every camera (for extra/camera_intrinsics)."""
        return np.stack([c.K for c in self.cameras])

    @property
    def extrinsics(self) -> np.ndarray:
        """[n_cam, 4, 4] nominal T_world_cam (for extra/camera_extrinsics)."""
        return np.stack([c.T_world_cam for c in self.cameras])

    def visible_depth(self, cam: PinholeCamera, object_points: np.ndarray,
                      hand_mesh: Optional[tuple[np.ndarray, np.ndarray]] = None,
                      hand_points: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free (pixels [M], depths [M]) of the object surface that `cam` sees past the hand."""
        cfg = self.cfg
        obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
        if cfg.hand_occlusion == "particles" and hand_points is not None and len(hand_points):
            hp = np.asarray(hand_points, dtype=np.float64).reshape(-1, 3)
            radii = np.concatenate([np.full(len(obj), cfg.surface_radius), np.full(len(hp), cfg.hand_particle_radius)])
            hits = render_spheres(cam, np.concatenate([obj, hp]), radii)
            on_object = hits.index < len(obj)
            return hits.pix[on_object], hits.depth[on_object]
        hits = render_spheres(cam, obj, cfg.surface_radius)
        pix, depth = hits.pix, hits.depth
        if cfg.hand_occlusion == "mesh" and hand_mesh is not None and len(pix):
            from crosshand.sim.observe.mesh_rays import mesh_depth

            z_hand = mesh_depth(cam, pix, hand_mesh[0], hand_mesh[1], device=cfg.warp_device)
            front = depth < z_hand
            pix, depth = pix[front], depth[front]
        return pix, depth

    def observe(self, object_points: np.ndarray, rng: np.random.Generator,
                hand_mesh: Optional[tuple[np.ndarray, np.ndarray]] = None,
                hand_points: Optional[np.ndarray] = None,
                camera_offsets: Optional[Sequence[np.ndarray]] = None,
                noise: Optional[DepthNoise] = None) -> FrameObservation:
        """One frame: object particles [N, 3] (world), the hand as a mesh (vertices [V, 3] world,
        faces [F, 3]) and/or particles [Ne, 3]; camera_offsets: per camera a world-frame [4, 4]
        calibration error (true = offset @ nominal); noise overrides cfg.noise (per-episode draws)."""
        cfg = self.cfg
        noise = noise or cfg.noise
        lo, hi = np.asarray(cfg.workspace_lo), np.asarray(cfg.workspace_hi)
        clouds, per_camera = [], []
        for k, nominal in enumerate(self.cameras):
            true_cam = nominal if camera_offsets is None else nominal.moved(camera_offsets[k])
            pix, depth = self.visible_depth(true_cam, object_points, hand_mesh, hand_points)
            z, kept = noise.apply(depth, rng)
            kept &= (z > nominal.near) & (z < nominal.far)
            pts = nominal.backproject(pix[kept], z[kept])
            pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
            clouds.append(pts)
            per_camera.append(len(pts))
        cloud = np.concatenate(clouds) if clouds else np.zeros((0, 3))
        cloud = voxel_thin(cloud, cfg.voxel, rng)
        points, real = resample(cloud, cfg.count, rng)
        return FrameObservation(points.astype(np.float32), real, len(cloud), np.asarray(per_camera, dtype=np.int64))


def voxel_thin(points: np.ndarray, voxel: float, rng: np.random.Generator) -> np.ndarray:
    """One randomly chosen point per occupied voxel of size `voxel` (0: unchanged)."""
    if voxel <= 0 or len(points) == 0:
        return points
    perm = rng.permutation(len(points))
    keys = np.floor(points[perm] / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[perm[np.sort(first)]]


def resample(points: np.ndarray, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A cloud of exactly `count` points in random order, and which are measured (not repeats).

    More points than count: a uniform random subset. Fewer: all of them plus uniform random repeats.
    None at all (the object fully hidden): `count` NaN-free zeros, none real; the caller fills
    them (e.g. with the previous frame's cloud)."""
    n = len(points)
    if n == 0:
        return np.zeros((count, 3)), np.zeros(count, dtype=bool)
    if n >= count:
        idx = rng.choice(n, size=count, replace=False)
        real = np.ones(count, dtype=bool)
    else:
        idx = np.concatenate([np.arange(n), rng.integers(0, n, size=count - n)])
        real = np.arange(count) < n
        perm = rng.permutation(count)
        idx, real = idx[perm], real[perm]
    return points[idx], real
