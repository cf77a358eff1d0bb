"""Hardware drivers against simulated devices (a simulated Ability Hand on the serial port, fake
xArm / XHand SDK objects), the frame conversions, and lazy vendor imports."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from crosshand.core.frames import axis_angle_to_quat
from crosshand.real.drivers import ability_protocol as P
from crosshand.real.drivers.ability_hand import AbilityHandConfig, AbilityHandDriver
from crosshand.real.drivers.base import ArmHandRobot, DriverError, RobotCommand, RobotStopped
from crosshand.real.drivers.xarm import (XArmConfig, XArmDriver, matrix_to_rpy, rpy_to_matrix)
from crosshand.real.drivers.xhand import XHandConfig, XHandDriver

ABILITY_JOINTS = ["thumb_q1", "thumb_q2", "index_q1", "middle_q1", "ring_q1", "pinky_q1"]


class SimulatedAbilityHand:
    """A serial port with an Ability Hand behind it: motors go to position targets at once, every
    command is answered with one reply of the commanded variant."""

    def __init__(self, *args, **kwargs):
        self.deg = np.array([5.0, 6.0, 7.0, 8.0, 9.0, -10.0])
        self.out = b""
        self.commands: list[bytes] = []
        self.unstuff = P.Unstuffer()

    def write(self, data: bytes) -> None:
        for body in self.unstuff.feed(data):
            self.commands.append(body)
            mode, variant = body[1] & 0xF0, body[1] & 0x0F
            raw = np.frombuffer(body[2:14], "<i2").astype(float)
            if mode == 0x10:
                self.deg = raw / P.POSITION_UNITS_PER_DEG
            self.out += P.encode_reply(variant, self.deg, np.zeros(6), np.zeros(6))

    def read(self, n: int) -> bytes:
        data, self.out = self.out[:n], self.out[n:]
        return data

    def close(self) -> None:
        pass


def test_ability_hand_driver_moves_reads_and_holds_on_stop():
    device = SimulatedAbilityHand()
    hand = AbilityHandDriver(AbilityHandConfig(port="sim"), ABILITY_JOINTS, serial_factory=lambda *a, **k: device)
    hand.connect()
    assert device.commands[0][1] & 0xF0 == 0x40  # the first command is zero duty (no motion)
    q0, _ = hand.read_joints()
    # URDF order [thumb_q1 (rotator), thumb_q2 (flexor), index, middle, ring, pinky] from motor order
    np.testing.assert_allclose(q0, np.radians([-10.0, 9.0, 5.0, 6.0, 7.0, 8.0]), atol=np.radians(150 / 32767))
    target = np.array([-0.5, 0.4, 0.3, 0.2, 0.1, 0.05])
    hand.send_joint_targets(target)
    q, _ = hand.read_joints()
    # two int16 truncations of 150 / 32767 deg each
    np.testing.assert_allclose(q, target, atol=2 * np.radians(150 / 32767))
    hand.stop()
    last = device.commands[-1]
    assert last[1] & 0xF0 == 0x10  # stop holds: a position command at the measured angles
    np.testing.assert_allclose(np.frombuffer(last[2:14], "<i2") / P.POSITION_UNITS_PER_DEG, device.deg, atol=2 * 150 / 32767)
    with pytest.raises(RobotStopped):
        hand.send_joint_targets(target)


def test_ability_hand_without_replies_is_a_clear_error():
    class Silent(SimulatedAbilityHand):
        def read(self, n):
            return b""

    hand = AbilityHandDriver(AbilityHandConfig(port="sim"), ABILITY_JOINTS, serial_factory=lambda *a, **k: Silent())
    with pytest.raises(DriverError, match="no reply"):
        hand.connect()
    with pytest.raises(DriverError, match="motor_joints"):
        AbilityHandDriver(AbilityHandConfig(motor_joints=["x"] * 6), ABILITY_JOINTS)


def test_xarm_rpy_and_frames_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-12)
    # yaw alone is a rotation about z by yaw
    np.testing.assert_allclose(rpy_to_matrix([0, 0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    q = axis_angle_to_quat(np.array([0.0, 1.0, 0.0]), np.pi / 2)
    arm = XArmDriver(XArmConfig(base_pose=[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], mount_pose=[0, 0, 0.05, *q]))
    wrist = np.array([0.1, 0.2, 0.3, *axis_angle_to_quat(np.array([1.0, 0.0, 0.0]), 0.3)])
    back = arm.wrist_from_flange(arm.flange_from_wrist(wrist))
    np.testing.assert_allclose(back[:3], wrist[:3], atol=1e-12)
    assert abs(abs(back[3:] @ wrist[3:]) - 1) < 1e-12


class FakeXArm:
    def __init__(self, ip, is_radian):
        self.calls = []
        self.pose = [300.0, 0.0, 200.0, np.pi, 0.0, 0.0]

    def __getattr__(self, name):
        def call(*a, **k):
            self.calls.append((name, a, k))
            if name == "get_position":
                return 0, list(self.pose)
            if name == "get_servo_angle":
                return 0, [0.0] * 7
            if name == "set_servo_cartesian":
                self.pose = list(a[0])
                return 0 if a[0][2] > 0 else 9  # the fake controller refuses targets below its base
            return 0
        return call


def test_xarm_driver_streams_servo_targets_and_stops():
    arm = XArmDriver(XArmConfig(), api_factory=FakeXArm)
    arm.connect()
    assert [c[0] for c in arm._arm.calls[:3]] == ["motion_enable", "set_mode", "set_state"]
    w, joints = arm.read_wrist_pose()
    np.testing.assert_allclose(w[:3], [0.3, 0.0, 0.2], atol=1e-12)  # mm -> m
    arm.send_wrist_pose(np.array([0.3, 0.1, 0.25, 0.0, 1.0, 0.0, 0.0]))
    np.testing.assert_allclose(arm.read_wrist_pose()[0][:3], [0.3, 0.1, 0.25], atol=1e-12)
    with pytest.raises(DriverError, match="error code 9"):
        arm.send_wrist_pose(np.array([0.3, 0.1, -0.1, 0.0, 1.0, 0.0, 0.0]))
    arm.stop()
    assert arm._arm.calls[-1][0] == "set_state" and arm._arm.calls[-1][1] == (4,)
    with pytest.raises(RobotStopped):
        arm.send_wrist_pose(np.array([0.3, 0.1, 0.25, 0.0, 1.0, 0.0, 0.0]))


def test_arm_hand_robot_stops_both_even_if_one_fails():
    class Boom(XArmDriver):
        def stop(self):
            raise RuntimeError("arm e-stop line open")

    device = SimulatedAbilityHand()
    hand = AbilityHandDriver(AbilityHandConfig(port="sim"), ABILITY_JOINTS, serial_factory=lambda *a, **k: device)
    robot = ArmHandRobot(Boom(XArmConfig(), api_factory=FakeXArm), hand)
    robot.connect()
    s = robot.read_state()
    assert s.qpos.shape == (6,) and s.wrist_pose.shape == (7,) and s.arm_q.shape == (7,)
    with pytest.raises(DriverError, match="arm e-stop"):
        robot.stop()
    assert device.commands[-1][1] & 0xF0 == 0x10  # the hand still got its hold command
    with pytest.raises(RobotStopped):
        robot.send(RobotCommand(np.zeros(6), s.wrist_pose))


def test_missing_vendor_sdks_are_clear_errors(monkeypatch):
    monkeypatch.setitem(sys.modules, "xhand_controller", None)  # import of it raises ImportError
    hand = XHandDriver(XHandConfig(), [f"j{i}" for i in range(12)])
    with pytest.raises(DriverError, match="vendor SDK `xhand_controller`"):
        hand.connect()
    monkeypatch.setitem(sys.modules, "xarm", None)
    with pytest.raises(DriverError, match="xarm-python-sdk"):
        XArmDriver(XArmConfig()).connect()
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    from crosshand.real.drivers.realsense import RealSenseCamera
    from crosshand.real.perception.rig import CameraCalibration

    with pytest.raises(DriverError, match="pyrealsense2"):
        RealSenseCamera(CameraCalibration()).connect()


def test_no_vendor_package_is_imported_at_module_load():
    code = ("import sys, pkgutil, importlib, crosshand.real\n"
            "for m in pkgutil.walk_packages(crosshand.real.__path__, 'crosshand.real.'):\n"
            "    importlib.import_module(m.name)\n"
            "bad = [n for n in ('serial', 'xarm', 'pyrealsense2', 'xhand_controller', 'open3d', 'cv2', 'taichi', 'sapien')\n"
            "       if n in sys.modules]\n"
            "print(bad); sys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ))
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.hardware
def test_ability_hand_on_the_bench():
    """A real hand on CROSSHAND_ABILITY_PORT: connect, read a plausible state, stop."""
    port = os.environ.get("CROSSHAND_ABILITY_PORT", "/dev/ttyUSB0")
    hand = AbilityHandDriver(AbilityHandConfig(port=port), ABILITY_JOINTS)
    hand.connect()
    q, _ = hand.read_joints()
    assert np.all(np.abs(q) < np.radians(160))
    hand.stop()
    hand.close()


class FakeXHandSDK:
    """The shape of the vendor's `xhand_control` module as its examples use it: a controller with
    open_serial / send_command / read_state, and a HandCommand_t of 12 finger commands."""

    class _Err:
        def __init__(self, code=0):
            self.error_code, self.error_message = code, "" if code == 0 else "bus error"

    class _Finger:
        def __init__(self):
            self.id = self.kp = self.ki = self.kd = self.tor_max = self.mode = 0
            self.position = 0.0

    class HandCommand_t:
        def __init__(self):
            self.finger_command = [FakeXHandSDK._Finger() for _ in range(12)]

    class XHandControl:
        def __init__(self):
            self.motors = np.linspace(0.0, 1.1, 12)  # the hand's joint angles, motor order, rad
            self.sent = []

        def open_serial(self, port, baud):
            return FakeXHandSDK._Err(0 if port.startswith("/dev/") else 1)

        def send_command(self, hand_id, cmd):
            self.sent.append([f.position for f in cmd.finger_command])
            self.motors = np.array(self.sent[-1])
            return FakeXHandSDK._Err()

        def read_state(self, hand_id, force_update):
            state = type("S", (), {})()
            state.finger_state = [type("F", (), {"position": float(p)})() for p in self.motors]
            return FakeXHandSDK._Err(), state

        def close_device(self):
            pass


def test_xhand_driver_maps_joints_and_holds_on_stop():
    joints = [f"j{i}" for i in range(12)]
    motors = joints[6:] + joints[:6]  # a wiring where motor i drives joint (i + 6) % 12
    hand = XHandDriver(XHandConfig(motor_joints=motors), joints, sdk=FakeXHandSDK)
    hand.connect()
    q, _ = hand.read_joints()
    np.testing.assert_array_equal(q, np.roll(np.linspace(0.0, 1.1, 12), -6))
    target = np.arange(12) * 0.1
    hand.send_joint_targets(target)
    dev = hand._device
    np.testing.assert_allclose(dev.sent[-1], np.roll(target, 6))  # motor order on the bus
    assert all(f.mode == 3 for f in hand._command.finger_command)  # position control
    q, _ = hand.read_joints()
    hand.stop()
    np.testing.assert_allclose(dev.sent[-1], np.roll(q, 6))  # stop holds the measured joints
    with pytest.raises(RobotStopped):
        hand.send_joint_targets(target)
    bad = XHandDriver(XHandConfig(port="COM9"), joints, sdk=FakeXHandSDK)
    with pytest.raises(DriverError, match="open_serial"):
        bad.connect()
