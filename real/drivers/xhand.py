"""Robotera XHand (12 DoF) over its vendor SDK (`xhand_controller`, a wheel shipped with the hand;
imported in connect, with a clear error when it is absent).

Calls as in the SDK's examples: `xhand_control.XHandControl()`, `open_serial(port, baud)` (RS485),
a `HandCommand_t` whose `finger_command[i]` carries id, kp, ki, kd, position (rad), tor_max and
mode (3: position control), `send_command(hand_id, command)` and
`read_state(hand_id, force_update) -> (error, state)` with `state.finger_state[i].position` (rad).
Motor i is the i-th entry of `motor_joints` (default: the xhand description's joint order).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from crosshand.real.drivers.base import DriverError, HandDriver, RobotStopped

N_MOTORS = 12


@dataclass
class XHandConfig:
    port: str = "/dev/ttyUSB0"
    baudrate: int = 3000000
    hand_id: int = 0
    kp: float = 100.0
    kd: float = 0.0
    tor_max: float = 300.0               # the SDK's torque limit units
    motor_joints: Optional[list[str]] = None  # None: the description's joint order


def _sdk():
    try:
        from xhand_controller import xhand_control
    except ImportError:
        raise DriverError("the XHand driver needs the vendor SDK `xhand_controller` (the wheel that ships with "
                          "the hand: pip install xhand_controller-<version>-<python>-linux_x86_64.whl)") from None
    return xhand_control


class XHandDriver(HandDriver):
    def __init__(self, cfg: XHandConfig, joint_names: list[str], sdk=None):
        self.cfg = cfg
        self.joint_names = list(joint_names)
        motors = cfg.motor_joints or list(joint_names)
        if len(motors) != N_MOTORS or sorted(motors) != sorted(joint_names):
            raise DriverError(f"xhand: motor_joints must name the 12 joints {joint_names} once each, got {motors}")
        self._motor_of_joint = np.array([motors.index(j) for j in joint_names])
        self._sdk = sdk
        self._device = None
        self._command = None
        self._last_q: Optional[np.ndarray] = None
        self._stopped = False

    def connect(self) -> None:
        sdk = self._sdk or _sdk()
        self._sdk = sdk
        device = sdk.XHandControl()
        err = device.open_serial(self.cfg.port, self.cfg.baudrate)
        if getattr(err, "error_code", 0) != 0:
            raise DriverError(f"xhand: open_serial({self.cfg.port}) failed: {getattr(err, 'error_message', err)}")
        cmd = sdk.HandCommand_t()
        for i in range(N_MOTORS):
            f = cmd.finger_command[i]
            f.id, f.kp, f.ki, f.kd, f.tor_max, f.mode = i, self.cfg.kp, 0, self.cfg.kd, self.cfg.tor_max, 3
        self._device, self._command = device, cmd
        self._stopped = False
        q, _ = self.read_joints()
        self._last_q = q

    def read_joints(self) -> tuple[np.ndarray, np.ndarray]:
        if self._device is None:
            raise DriverError("xhand: not connected")
        err, state = self._device.read_state(self.cfg.hand_id, True)
        if getattr(err, "error_code", 0) != 0:
            raise DriverError(f"xhand: read_state failed: {getattr(err, 'error_message', err)}")
        motors = np.array([state.finger_state[i].position for i in range(N_MOTORS)], float)
        q = motors[self._motor_of_joint]
        self._last_q = q
        return q, np.zeros_like(q)  # the SDK's state has no joint velocity

    def send_joint_targets(self, q: np.ndarray) -> None:
        if self._stopped:
            raise RobotStopped("xhand stopped")
        if self._device is None:
            raise DriverError("xhand: not connected")
        motors = np.zeros(N_MOTORS)
        motors[self._motor_of_joint] = np.asarray(q, float)
        for i in range(N_MOTORS):
            self._command.finger_command[i].position = float(motors[i])
        err = self._device.send_command(self.cfg.hand_id, self._command)
        if getattr(err, "error_code", 0) != 0:
            raise DriverError(f"xhand: send_command failed: {getattr(err, 'error_message', err)}")

    def stop(self) -> None:
        """Hold the last measured joints."""
        was = self._stopped
        self._stopped = True
        if self._device is not None and self._last_q is not None and not was:
            self._stopped = False
            try:
                self.send_joint_targets(self._last_q)
            finally:
                self._stopped = True

    def close(self) -> None:
        if self._device is not None:
            self._device.close_device()
            self._device = None
