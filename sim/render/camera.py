"""A look-at camera on a sphere around a target, in the world frame (z up, SI units).

The eye sits at `target + distance * (cos(el) cos(az), cos(el) sin(az), sin(el))`: azimuth is
measured in the xy-plane from +x towards +y, elevation upwards from the xy-plane. The camera looks
at the target with world z as "up"; its right axis is (-sin az, cos az, 0), which stays defined
even when looking straight down (elevation 90 deg).

Pixels: column u grows to the right, row v grows downwards, pixel (row, col) covers
[col, col+1) x [row, row+1), so the optical axis hits the image at (width/2, height/2).
Perspective: u = W/2 + f x_c / z_c, v = H/2 - f y_c / z_c with f = (H/2) / tan(fov/2) (square
pixels; fov is vertical). Orthographic: f / z_c is replaced by H / ortho_height.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from crosshand.core.errors import ConfigError


@dataclass
class CameraConfig:
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, look-at point
    azimuth_deg: float = 45.0  # from +x towards +y
    elevation_deg: float = 30.0  # above the xy-plane
    distance: float = 1.0  # m, eye to target
    fov_deg: float = 40.0  # vertical field of view (perspective)
    ortho_height: float | None = None  # m; set for an orthographic view of this height
    width: int = 640  # px
    height: int = 480  # px
    near: float = 1e-3  # m; points closer than this (or behind the eye) are not drawn

    def validate(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"camera: image size must be positive, got {self.width}x{self.height}")
        if not self.distance > 0:
            raise ConfigError(f"camera.distance must be > 0 m, got {self.distance}")
        if self.ortho_height is None and not 0 < self.fov_deg < 180:
            raise ConfigError(f"camera.fov_deg must be in (0, 180), got {self.fov_deg}")
        if self.ortho_height is not None and not self.ortho_height > 0:
            raise ConfigError(f"camera.ortho_height must be > 0 m, got {self.ortho_height}")
        if len(self.target) != 3 or not all(math.isfinite(float(t)) for t in self.target):
            raise ConfigError(f"camera.target must be 3 finite numbers, got {self.target}")

    @property
    def eye(self) -> np.ndarray:
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        offset = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return np.asarray(self.target, dtype=np.float64) + self.distance * offset

    def rotation(self) -> np.ndarray:
        """[3, 3] world -> camera rotation; rows are the camera's right, up and forward axes."""
        az = math.radians(self.azimuth_deg)
        forward = np.asarray(self.target, dtype=np.float64) - self.eye
        forward /= np.linalg.norm(forward)
        right = np.array([-math.sin(az), math.cos(az), 0.0])
        up = np.cross(right, forward)
        return np.stack([right, up, forward])

    @property
    def focal_px(self) -> float:
        """Perspective focal length in pixels (vertical fov)."""
        return 0.5 * self.height / math.tan(math.radians(self.fov_deg) / 2)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points [N, 3] -> camera coordinates [N, 3] (right, up, depth along the view)."""
        R = self.rotation()
        return (np.asarray(points, dtype=np.float64) - self.eye) @ R.T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points [N, 3] -> (continuous pixel coordinates uv [N, 2] (col, row), depth [N] in m)."""
        self.validate()
        pc = self.to_camera(points)
        depth = pc[:, 2]
        if self.ortho_height is None:
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = self.focal_px / depth
        else:
            scale = np.full_like(depth, self.height / self.ortho_height)
        u = 0.5 * self.width + scale * pc[:, 0]
        v = 0.5 * self.height - scale * pc[:, 1]
        return np.stack([u, v], axis=1), depth

    def pixels_per_metre(self, depth: float | np.ndarray | None = None) -> float | np.ndarray:
        """Image scale at a depth (default: at the target), for sizing discs in metres."""
        if self.ortho_height is not None:
            return self.height / self.ortho_height
        return self.focal_px / (self.distance if depth is None else depth)
