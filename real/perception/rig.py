"""A camera rig's calibration file (`configs/real/<rig>.yaml`): per camera its intrinsics, lens
distortion and extrinsics, plus the workspace box and the table height of that rig.

    rig = load_rig("configs/real/sim_ring4.yaml")
    cams = rig.pinhole_cameras()          # crosshand.sim.observe.PinholeCamera per camera

Conventions are those of crosshand.sim.observe.camera (OpenCV axes: x right, y down, z forward;
depth = z in the camera frame; K in pixels; T_world_cam maps camera to world, x_w = T @ x_c).
Depth images are float metres with 0 where the sensor returned nothing; a device that reports
integer units (a RealSense: 1 mm) is scaled by the camera's `depth_scale` in its driver.
The file is written by `save_rig` (atomic) from a calibration (crosshand.real.perception.charuco)
or from a simulated rig (`rig_from_observer`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from crosshand.core.errors import ConfigError


@dataclass
class CameraCalibration:
    """One calibrated depth camera (the depth stream's intrinsics; RealSense aligns colour to it)."""
    name: str = "cam"
    serial: str = ""                      # device serial number (hardware); "" in simulation
    width: int = 640                      # px
    height: int = 480                     # px
    K: list[list[float]] = field(default_factory=lambda: [[337.0, 0.0, 320.0], [0.0, 337.0, 240.0], [0.0, 0.0, 1.0]])
    dist: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0, 0.0])  # OpenCV k1 k2 p1 p2 k3
    T_world_cam: list[list[float]] = field(default_factory=lambda: np.eye(4).tolist())
    depth_scale: float = 0.001            # m per raw depth unit of the device (RealSense z16: 1 mm)
    near: float = 0.1                     # m: closer returns are discarded
    far: float = 3.0                      # m: farther returns are discarded

    def validate(self, where: str = "camera") -> None:
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"{where}: image size must be positive, got {self.width} x {self.height}")
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ConfigError(f"{where}.K: expected a finite 3 x 3 matrix, got shape {K.shape}")
        if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0 or K[2, 0] != 0:
            raise ConfigError(f"{where}.K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K.tolist()}")
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ConfigError(f"{where}.T_world_cam: expected a finite 4 x 4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
            raise ConfigError(f"{where}.T_world_cam: the rotation part is not a proper rotation (R^T R = I, det +1) "
                              f"or the last row is not [0, 0, 0, 1]")
        if len(self.dist) not in (4, 5, 8, 12, 14) or not all(math.isfinite(float(d)) for d in self.dist):
            raise ConfigError(f"{where}.dist: expected 4, 5, 8, 12 or 14 finite OpenCV coefficients, got {self.dist}")
        if not self.depth_scale > 0:
            raise ConfigError(f"{where}.depth_scale must be > 0 m per unit, got {self.depth_scale}")
        if not 0 < self.near < self.far:
            raise ConfigError(f"{where}: need 0 < near < far [m], got near={self.near}, far={self.far}")

    @property
    def K_array(self) -> np.ndarray:
        return np.asarray(self.K, dtype=np.float64)

    @property
    def T_array(self) -> np.ndarray:
        return np.asarray(self.T_world_cam, dtype=np.float64)


@dataclass
class RigConfig:
    """A rig: its cameras, the workspace box the object lives in and the table height."""
    name: str = "rig"
    cameras: list[CameraCalibration] = field(default_factory=list)
    workspace_lo: list[float] = field(default_factory=lambda: [-0.15, -0.15, -0.01])  # m, world
    workspace_hi: list[float] = field(default_factory=lambda: [0.15, 0.15, 0.25])  # m, world
    table_z: float = 0.0                  # m: nominal table height (RANSAC refines it per frame)

    def validate(self, where: str = "rig") -> None:
        if not self.cameras:
            raise ConfigError(f"{where}.cameras: a rig needs at least one camera")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ConfigError(f"{where}.cameras: names must be unique, got {names}")
        for i, c in enumerate(self.cameras):
            c.validate(f"{where}.cameras[{i}] ({c.name})")
        lo, hi = np.asarray(self.workspace_lo, float), np.asarray(self.workspace_hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ConfigError(f"{where}: workspace_lo < workspace_hi needs 3 numbers each, got "
                              f"{self.workspace_lo}, {self.workspace_hi}")
        if not lo[2] <= self.table_z <= hi[2]:
            raise ConfigError(f"{where}.table_z = {self.table_z} m lies outside the workspace's z range "
                              f"[{lo[2]}, {hi[2]}]")

    def pinhole_cameras(self) -> list:
        """The cameras as crosshand.sim.observe.PinholeCamera (K, T_world_cam, size, near, far)."""
        from crosshand.sim.observe.camera import PinholeCamera

        return [PinholeCamera(c.K_array, c.T_array, c.width, c.height, c.near, c.far, c.name) for c in self.cameras]

    @property
    def intrinsics(self) -> np.ndarray:
        """[n_cam, 3, 3] (for extra/camera_intrinsics)."""
        return np.stack([c.K_array for c in self.cameras])

    @property
    def extrinsics(self) -> np.ndarray:
        """[n_cam, 4, 4] camera to world (for extra/camera_extrinsics)."""
        return np.stack([c.T_array for c in self.cameras])


def load_rig(path: str | Path, overrides: Sequence[str] = ()) -> RigConfig:
    """A rig calibration file (+ dotted overrides), validated."""
    from crosshand.core.config import load_config

    return load_config(RigConfig, path, overrides)


def save_rig(rig: RigConfig, path: str | Path) -> Path:
    """Write the rig (validated first) as YAML, atomically."""
    from crosshand.core.config import save_config

    rig.validate()
    return save_config(rig, path)


def rig_from_observer(cameras: Sequence, name: str = "sim", workspace_lo: Sequence[float] = (-0.15, -0.15, -0.01),
                      workspace_hi: Sequence[float] = (0.15, 0.15, 0.25)) -> RigConfig:
    """A rig from crosshand.sim.observe DepthCameraConfigs (e.g. `ring_cameras(4)`): the simulated
    rig's exact calibration, so simulated depth images go through the same pipeline as real ones."""
    from crosshand.sim.observe.camera import PinholeCamera

    cams = []
    for c in cameras:
        pc = PinholeCamera.from_config(c)
        cams.append(CameraCalibration(name=c.name, width=pc.width, height=pc.height, K=pc.K.tolist(),
                                      T_world_cam=pc.T_world_cam.tolist(), near=pc.near, far=pc.far))
    rig = RigConfig(name=name, cameras=cams, workspace_lo=list(workspace_lo), workspace_hi=list(workspace_hi))
    rig.validate()
    return rig
