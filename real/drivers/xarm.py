"""UFACTORY xArm (7-DoF) carrying the hand: the wrist pose in the world <-> the arm's TCP pose, over
xarm-python-sdk (`xarm.wrapper.XArmAPI`, imported in connect).

Frames: T_world_wrist = T_world_base @ T_base_flange @ T_flange_wrist, with T_world_base the arm's
base in the world (from the rig's calibration) and T_flange_wrist the hand's mount (flange to the
hand description's wrist frame). The SDK reports and takes the flange pose as
[x, y, z (mm), roll, pitch, yaw (rad)], rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes X, Y, Z).
Commands stream in servo mode (mode 1: `set_servo_cartesian`, the target reached within the
controller's next cycles); stop() sets the arm's state 4 (stop), after which it needs a new
connect().
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from crosshand.core.frames import matrix_to_pose, pose_to_matrix
from crosshand.real.drivers.base import ArmDriver, DriverError, RobotStopped


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    r, p, y = np.asarray(rpy, float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """The inverse of rpy_to_matrix (pitch in [-pi/2, pi/2]; at the gimbal lock roll = 0)."""
    R = np.asarray(R, float)
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    if abs(R[2, 0]) < 1 - 1e-9:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    else:
        roll = 0.0
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def flange_to_matrix(pose_mm_rpy: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(pose_mm_rpy[3:6])
    T[:3, 3] = np.asarray(pose_mm_rpy[:3], float) / 1000.0
    return T


def matrix_to_flange(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3] * 1000.0, matrix_to_rpy(T[:3, :3])])


@dataclass
class XArmConfig:
    ip: str = "192.168.1.208"
    base_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # world, xyz + wxyz
    mount_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # flange -> wrist
    speed: float = 50.0                   # mm/s, the controller's own limit for the servo moves


class XArmDriver(ArmDriver):
    def __init__(self, cfg: XArmConfig, api_factory=None):
        self.cfg = cfg
        self.T_world_base = pose_to_matrix(np.asarray(cfg.base_pose[:3], float), np.asarray(cfg.base_pose[3:], float))
        self.T_flange_wrist = pose_to_matrix(np.asarray(cfg.mount_pose[:3], float), np.asarray(cfg.mount_pose[3:], float))
        self._factory = api_factory
        self._arm = None
        self._stopped = False

    def wrist_from_flange(self, flange: np.ndarray) -> np.ndarray:
        p, q = matrix_to_pose(self.T_world_base @ flange_to_matrix(flange) @ self.T_flange_wrist)
        return np.concatenate([p, q])

    def flange_from_wrist(self, wrist: np.ndarray) -> np.ndarray:
        W = pose_to_matrix(np.asarray(wrist[:3], float), np.asarray(wrist[3:], float))
        return matrix_to_flange(np.linalg.inv(self.T_world_base) @ W @ np.linalg.inv(self.T_flange_wrist))

    def connect(self) -> None:
        if self._factory is None:
            try:
                from xarm.wrapper import XArmAPI
            except ImportError:
                raise DriverError("the xArm driver needs xarm-python-sdk (pip install xarm-python-sdk)") from None
            self._factory = XArmAPI
        arm = self._factory(self.cfg.ip, is_radian=True)
        arm.motion_enable(enable=True)
        arm.set_mode(1)  # servo motion: stream Cartesian targets
        arm.set_state(0)
        self._arm = arm
        self._stopped = False

    def _checked(self, what: str, result):
        code, value = (result if isinstance(result, tuple) else (result, None))
        if code != 0:
            raise DriverError(f"xArm {self.cfg.ip}: {what} returned error code {code}")
        return value

    def read_wrist_pose(self) -> tuple[np.ndarray, Optional[np.ndarray]]:
        if self._arm is None:
            raise DriverError("xArm: not connected")
        flange = np.asarray(self._checked("get_position", self._arm.get_position(is_radian=True)), float)
        joints = np.asarray(self._checked("get_servo_angle", self._arm.get_servo_angle(is_radian=True)), float)
        return self.wrist_from_flange(flange), joints

    def send_wrist_pose(self, pose: np.ndarray) -> None:
        if self._stopped:
            raise RobotStopped("xArm stopped")
        if self._arm is None:
            raise DriverError("xArm: not connected")
        self._checked("set_servo_cartesian",
                      self._arm.set_servo_cartesian(self.flange_from_wrist(pose).tolist(), speed=self.cfg.speed,
                                                    is_radian=True))

    def stop(self) -> None:
        self._stopped = True
        if self._arm is not None:
            self._arm.set_state(4)

    def close(self) -> None:
        if self._arm is not None:
            self._arm.disconnect()
            self._arm = None
