"""Calibrated pinhole depth cameras: intrinsics, extrinsics, projection and pixel rays (numpy).

Conventions (OpenCV / RealSense, stated once):
- Camera frame: x right, y down, z forward (the optical axis). Depth is z in the camera frame
  (what a depth camera reports per pixel), not the range along the ray.
- Intrinsics K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels; pixel (row v, col u) covers
  [u, u+1) x [v, v+1), its centre is (u + 0.5, v + 0.5). Projection: u = fx x / z + cx.
- Extrinsics T_world_cam [4, 4]: x_world = T_world_cam @ x_cam (camera to world), as stored in
  episode files under extra/camera_extrinsics. A pose is given either as a look-at (eye, target,
  world up) or as position + quaternion wxyz of the camera frame in the world (crosshand.core.frames).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.core.frames import pose_to_matrix


@dataclass
class Intrinsics:
    """Pinhole intrinsics. Defaults: a RealSense D435 depth stream at 640 x 480 (87 deg horizontal
    field of view -> fx = 320 / tan(43.5 deg) = 337 px)."""
    width: int = 640  # px
    height: int = 480  # px
    fx: float = 337.0  # px
    fy: float = 337.0  # px
    cx: Optional[float] = None  # px; None: width / 2
    cy: Optional[float] = None  # px; None: height / 2

    def validate(self, where: str = "camera.intrinsics") -> None:
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"{where}: image size must be positive, got {self.width} x {self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ConfigError(f"{where}: fx and fy must be > 0 px, got {self.fx}, {self.fy}")

    def matrix(self) -> np.ndarray:
        cx = self.width / 2 if self.cx is None else self.cx
        cy = self.height / 2 if self.cy is None else self.cy
        return np.array([[self.fx, 0.0, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])


@dataclass
class CameraPose:
    """Camera placement in the world: a look-at (eye + target) or position + quat (wxyz).

    Look-at: z_cam points from eye to target; x_cam = z_cam x up (right in the image); y_cam =
    z_cam x x_cam (down in the image). `up` must not be parallel to the viewing direction."""
    eye: Optional[list[float]] = None  # m
    target: Optional[list[float]] = None  # m
    up: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    position: Optional[list[float]] = None  # m
    quat: Optional[list[float]] = None  # wxyz, camera frame (OpenCV axes) in the world

    def validate(self, where: str = "camera.pose") -> None:
        look_at = self.eye is not None or self.target is not None
        explicit = self.position is not None or self.quat is not None
        if look_at == explicit:
            raise ConfigError(f"{where}: give either eye + target (look-at) or position + quat, not "
                              f"{'both' if look_at else 'neither'}")
        names = ("eye", "target") if look_at else ("position", "quat")
        for name, n in zip(names, (3, 3) if look_at else (3, 4)):
            v = getattr(self, name)
            if v is None or len(v) != n or not all(math.isfinite(float(x)) for x in v):
                raise ConfigError(f"{where}.{name}: expected {n} finite numbers, got {v}")
        if look_at:
            d = np.subtract(self.target, self.eye)
            if np.linalg.norm(d) < 1e-9:
                raise ConfigError(f"{where}: eye and target coincide ({self.eye})")
            if np.linalg.norm(np.cross(d, self.up)) < 1e-9 * np.linalg.norm(d) * max(np.linalg.norm(self.up), 1e-30):
                raise ConfigError(f"{where}: up {self.up} is parallel to the viewing direction {d.tolist()}")
        elif np.linalg.norm(self.quat) < 1e-9:
            raise ConfigError(f"{where}.quat: zero quaternion")

    def matrix(self) -> np.ndarray:
        """T_world_cam [4, 4]."""
        if self.position is not None:
            return pose_to_matrix(np.asarray(self.position, float), np.asarray(self.quat, float))
        eye = np.asarray(self.eye, float)
        z = np.asarray(self.target, float) - eye
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(self.up, float))
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        T = np.eye(4)
        T[:3, :3] = np.stack([x, y, z], axis=1)
        T[:3, 3] = eye
        return T


@dataclass
class DepthCameraConfig:
    name: str = "cam"
    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    pose: CameraPose = field(default_factory=lambda: CameraPose(eye=[0.4, 0.0, 0.3], target=[0.0, 0.0, 0.0]))
    near: float = 0.1  # m: closer points are not measured (D435 minimum depth ~0.1-0.3 m)
    far: float = 3.0  # m: farther points are not measured

    def validate(self, where: str = "camera") -> None:
        self.intrinsics.validate(f"{where}.intrinsics")
        self.pose.validate(f"{where}.pose")
        if not 0 < self.near < self.far:
            raise ConfigError(f"{where}: need 0 < near < far [m], got near={self.near}, far={self.far}")


class PinholeCamera:
    """A calibrated camera at run time: K [3, 3] and T_world_cam [4, 4] as arrays."""

    def __init__(self, K: np.ndarray, T_world_cam: np.ndarray, width: int, height: int, near: float = 0.1,
                 far: float = 3.0, name: str = "cam"):
        self.K = np.asarray(K, dtype=np.float64)
        self.T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        self.width, self.height, self.near, self.far, self.name = int(width), int(height), float(near), float(far), name
        R = self.T_world_cam[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ConfigError(f"camera {name}: T_world_cam rotation is not a proper rotation matrix")

    @classmethod
    def from_config(cls, cfg: DepthCameraConfig) -> "PinholeCamera":
        cfg.validate(f"camera {cfg.name}")
        i = cfg.intrinsics
        return cls(i.matrix(), cfg.pose.matrix(), i.width, i.height, cfg.near, cfg.far, cfg.name)

    def moved(self, T_delta_world: np.ndarray) -> "PinholeCamera":
        """This camera displaced by a world-frame rigid transform (T_world_cam' = T_delta @ T_world_cam)."""
        return PinholeCamera(self.K, np.asarray(T_delta_world) @ self.T_world_cam, self.width, self.height,
                             self.near, self.far, self.name)

    @property
    def eye(self) -> np.ndarray:
        return self.T_world_cam[:3, 3]

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points [N, 3] -> camera frame [N, 3]."""
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        return (np.asarray(points, dtype=np.float64) - t) @ R

    def to_world(self, points_cam: np.ndarray) -> np.ndarray:
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        return np.asarray(points_cam, dtype=np.float64) @ R.T + t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points [N, 3] -> (pixel coordinates [N, 2] as (u, v), depth z [N] in m)."""
        pc = self.to_camera(points)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.K[0, 0] * pc[:, 0] / z + self.K[0, 2]
            v = self.K[1, 1] * pc[:, 1] / z + self.K[1, 2]
        return np.stack([u, v], axis=1), z

    def pixel_directions_cam(self, pix: np.ndarray) -> np.ndarray:
        """Flat pixel indices [M] (row * width + col) -> ray directions through the pixel centres in
        the camera frame with z = 1 [M, 3] (so depth z scales them to points)."""
        pix = np.asarray(pix, dtype=np.int64)
        u = pix % self.width + 0.5
        v = pix // self.width + 0.5
        return np.stack([(u - self.K[0, 2]) / self.K[0, 0], (v - self.K[1, 2]) / self.K[1, 1], np.ones(len(pix))], 1)

    def backproject(self, pix: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Flat pixel indices [M] + depth z [M] -> world points [M, 3]."""
        return self.to_world(self.pixel_directions_cam(pix) * np.asarray(depth, dtype=np.float64)[:, None])

    def pixel_rays_world(self, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Origins [M, 3] and unit directions [M, 3] (world) of the rays through the pixel centres."""
        d = self.pixel_directions_cam(pix)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        dw = d @ self.T_world_cam[:3, :3].T
        return np.broadcast_to(self.eye, dw.shape).copy(), dw
