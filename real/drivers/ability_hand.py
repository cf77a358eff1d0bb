"""PSYONIC Ability Hand over a serial port (pyserial, imported in connect): position control in
the URDF's joint order and units (rad), state from the hand's replies (ability_protocol).

The hand answers every command with one reply (the variant chosen here: 2 = positions, currents
and velocities). connect() sends a zero-duty command (motors unpowered, no motion) to obtain the
first state; stop() commands the last measured positions (the hand holds where it is) and refuses
further targets. UART and byte stuffing must be enabled on the hand (PSYONIC app, developer mode).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from crosshand.real.drivers import ability_protocol as P
from crosshand.real.drivers.base import DriverError, HandDriver, RobotStopped

# motor order of the protocol -> the ability URDF's joints (thumb_q1 is the rotator, negative angles)
DEFAULT_MOTOR_JOINTS = ["index_q1", "middle_q1", "ring_q1", "pinky_q1", "thumb_q2", "thumb_q1"]


@dataclass
class AbilityHandConfig:
    port: str = "/dev/ttyUSB0"            # a device path, or any pyserial URL
    baudrate: int = 460800
    timeout: float = 0.05                 # s: waiting for one reply
    reply_variant: int = 2
    motor_joints: list[str] = field(default_factory=lambda: list(DEFAULT_MOTOR_JOINTS))


class AbilityHandDriver(HandDriver):
    def __init__(self, cfg: AbilityHandConfig, joint_names: list[str],
                 serial_factory: Optional[Callable[..., object]] = None):
        """joint_names: the hand description's actuated joints (the order of q). serial_factory:
        builds the port (default: serial.serial_for_url); a simulated hand in tests."""
        missing = sorted(set(cfg.motor_joints) ^ set(joint_names))
        if len(cfg.motor_joints) != P.N_MOTORS or missing:
            raise DriverError(f"ability hand: motor_joints must name the 6 joints {joint_names} once each, "
                              f"got {cfg.motor_joints}")
        self.cfg = cfg
        self.joint_names = list(joint_names)
        self._motor_of_joint = np.array([cfg.motor_joints.index(j) for j in joint_names])
        self._factory = serial_factory
        self._port = None
        self._unstuffer = P.Unstuffer()
        self._last: Optional[P.HandReply] = None
        self._stopped = False

    # ---- units -------------------------------------------------------------------------------
    def motors_from_q(self, q: np.ndarray) -> np.ndarray:
        """Joint targets [dof] rad (URDF order) -> motor angles [6] deg (protocol order)."""
        deg = np.zeros(P.N_MOTORS)
        deg[self._motor_of_joint] = np.degrees(np.asarray(q, float))
        return deg

    def q_from_motors(self, deg: np.ndarray) -> np.ndarray:
        return np.radians(np.asarray(deg, float)[self._motor_of_joint])

    # ---- device ------------------------------------------------------------------------------
    def connect(self) -> None:
        if self._factory is None:
            try:
                import serial
            except ImportError:
                raise DriverError("the Ability Hand driver needs pyserial (pip install pyserial)") from None
            self._factory = serial.serial_for_url
        try:
            self._port = self._factory(self.cfg.port, baudrate=self.cfg.baudrate, timeout=self.cfg.timeout)
        except Exception as e:  # pyserial raises SerialException, OSError, ValueError
            raise DriverError(f"ability hand: cannot open {self.cfg.port}: {e}") from None
        self._stopped = False
        self._exchange(P.encode_command("duty", np.zeros(P.N_MOTORS), self.cfg.reply_variant))
        if self._last is None:
            raise DriverError(f"ability hand on {self.cfg.port}: no reply to the first command (UART and byte "
                              f"stuffing enabled? baud rate {self.cfg.baudrate}?)")

    def _exchange(self, frame: bytes) -> None:
        if self._port is None:
            raise DriverError("ability hand: not connected")
        self._port.write(frame)
        data = self._port.read(2 * (P.REPLY_LENGTHS[self.cfg.reply_variant] + 1) + 4)
        for f in self._unstuffer.feed(bytes(data)):
            try:
                self._last = P.parse_reply(f)
            except P.ProtocolError:
                continue  # a corrupted or foreign frame: the next reply replaces it

    def read_joints(self) -> tuple[np.ndarray, np.ndarray]:
        if self._last is None:
            raise DriverError("ability hand: no state received yet (connect first)")
        vel = self._last.velocity if self._last.velocity is not None else np.zeros(P.N_MOTORS)
        return self.q_from_motors(self._last.position), self.q_from_motors(vel)

    def send_joint_targets(self, q: np.ndarray) -> None:
        if self._stopped:
            raise RobotStopped("ability hand stopped")
        self._exchange(P.encode_command("position", self.motors_from_q(q), self.cfg.reply_variant))

    def stop(self) -> None:
        self._stopped = True
        if self._port is None:
            return
        if self._last is not None:
            self._exchange(P.encode_command("position", self._last.position, self.cfg.reply_variant))
        else:
            self._exchange(P.encode_command("duty", np.zeros(P.N_MOTORS), self.cfg.reply_variant))

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None
