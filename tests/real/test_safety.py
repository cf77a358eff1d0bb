"""Safety: clamps, rate limits, the workspace box, the watchdog, Ctrl-C and the dry run."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from crosshand.core.frames import axis_angle_to_quat
from crosshand.real.drivers.base import Robot, RobotCommand, RobotState, RobotStopped
from crosshand.real.safety import SafeRobot, SafetyConfig, SafetyLimits, SafetyViolation, Watchdog

LOWER, UPPER = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
IDENTITY = np.array([0.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0])


class RecordingRobot(Robot):
    """A device double that records what reaches it (the safety layer's unit under test is above it)."""

    joint_names = ["a", "b"]

    def __init__(self):
        self.received, self.stops = [], 0

    def connect(self):
        pass

    def read_state(self):
        return RobotState(np.zeros(2), np.zeros(2), IDENTITY.copy(), time.monotonic())

    def send(self, command):
        self.received.append(command)

    def stop(self):
        self.stops += 1


def _cfg(**kw):
    base = dict(joint_margin=0.0, max_joint_velocity=2.0, max_joint_step=0.5, max_wrist_speed=0.1,
                max_wrist_step=0.02, max_wrist_rotation_step=0.1, workspace_lo=[-0.1, -0.1, 0.05],
                workspace_hi=[0.1, 0.1, 0.3])
    base.update(kw)
    return SafetyConfig(**base)


def test_joint_limits_and_rate_limits():
    lim = SafetyLimits(_cfg(joint_margin=0.1), LOWER, UPPER)
    prev = RobotCommand(np.array([0.0, 1.0]), IDENTITY)
    # dt = 0.1 s: step = min(0.5, 2.0 * 0.1) = 0.2 rad
    out = lim.clamp(RobotCommand(np.array([5.0, 1.05]), IDENTITY), prev, dt=0.1)
    np.testing.assert_allclose(out.command.qpos, [0.2, 1.05], atol=1e-15)
    assert out.notes and "joint limits" in out.notes[0]
    # many commands toward a far target converge to the margin-shrunk limit, never beyond
    q = prev
    for _ in range(20):
        q = lim.clamp(RobotCommand(np.array([5.0, -3.0]), IDENTITY), q, 0.1).command
    np.testing.assert_allclose(q.qpos, [0.9, 0.1], atol=1e-12)


def test_wrist_box_translation_and_rotation_steps():
    lim = SafetyLimits(_cfg(), LOWER, UPPER)
    prev = RobotCommand(np.zeros(2), IDENTITY)
    far = np.array([1.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0])  # 0.9 m past the box's x = 0.1
    out = lim.clamp(RobotCommand(np.zeros(2), far), prev, dt=0.1)
    # box clip to x = 0.1, then the step: min(0.02, 0.1 * 0.1) = 0.01 m along +x
    np.testing.assert_allclose(out.command.wrist[:3], [0.01, 0.0, 0.1], atol=1e-15)
    below = np.array([0.0, 0.0, -0.5, 1.0, 0.0, 0.0, 0.0])
    w = prev
    for _ in range(30):
        w = lim.clamp(RobotCommand(np.zeros(2), below), w, 0.1).command
    assert w.wrist[2] == pytest.approx(0.05)  # stops at the box floor (the table clearance)
    turn = np.concatenate([[0.0, 0.0, 0.1], axis_angle_to_quat(np.array([0.0, 0.0, 1.0]), 1.0)])
    out = lim.clamp(RobotCommand(np.zeros(2), turn), prev, dt=0.1)
    angle = 2 * np.arccos(abs(out.command.wrist[3]))
    assert angle == pytest.approx(0.1, abs=1e-12)


def test_bad_commands_are_refused_not_sent():
    r = RecordingRobot()
    safe = SafeRobot(r, _cfg(), LOWER, UPPER, dt=0.1)
    with pytest.raises(SafetyViolation, match="non-finite"):
        safe.send(RobotCommand(np.array([np.nan, 0.0]), IDENTITY))
    with pytest.raises(SafetyViolation, match="shapes"):
        safe.send(RobotCommand(np.zeros(3), IDENTITY))
    assert r.received == []


def test_dry_run_prints_and_sends_nothing():
    r, lines = RecordingRobot(), []
    safe = SafeRobot(r, _cfg(dry_run=True), LOWER, UPPER, dt=0.1, printer=lines.append)
    sent = safe.send(RobotCommand(np.array([0.1, 0.1]), IDENTITY))
    assert r.received == [] and len(lines) == 1 and lines[0].startswith("dry run: would send qpos [0.1, 0.1]")
    np.testing.assert_allclose(sent.qpos, [0.1, 0.1])


def test_stalled_perception_stops_the_robot():
    r, lines = RecordingRobot(), []
    safe = SafeRobot(r, _cfg(perception_timeout=0.2, command_timeout=10.0, watchdog_period=0.01), LOWER, UPPER,
                     dt=0.1, printer=lines.append)
    with safe.watchdog():
        safe.arm("perception")
        for _ in range(5):  # perception alive: frames every 0.05 s
            safe.heartbeat("perception")
            safe.send(RobotCommand(np.zeros(2), IDENTITY))
            time.sleep(0.05)
        assert r.stops == 0
        t0 = time.monotonic()
        while not safe.stopped and time.monotonic() - t0 < 5.0:  # perception stalls
            time.sleep(0.01)
    assert safe.stopped and r.stops == 1 and "perception" in safe.stop_reason
    assert any("watchdog: no perception" in s for s in lines)
    with pytest.raises(RobotStopped):
        safe.send(RobotCommand(np.zeros(2), IDENTITY))
    assert len(r.received) == 5


def test_watchdog_ignores_disarmed_channels_and_trips_once():
    now = [0.0]
    calls = []
    wd = Watchdog({"command": 1.0}, lambda ch, late: calls.append((ch, late)), clock=lambda: now[0])
    now[0] = 5.0
    assert wd.check() is None  # not armed: no stall
    wd.arm("command")
    now[0] = 5.9
    assert wd.check() is None
    now[0] = 6.5
    assert wd.check() == "command" and calls == [("command", 1.5)]
    now[0] = 9.0
    assert wd.check() is None and len(calls) == 1


def test_ctrl_c_stops_the_robot(tmp_path):
    """A process sending commands under stop_on_interrupt gets SIGINT: the robot is stopped in the
    handler and the process ends with KeyboardInterrupt's 130 after its cleanup."""
    script = tmp_path / "loop.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        import numpy as np
        sys.path.insert(0, {str(os.path.dirname(__file__))!r})
        from test_safety import RecordingRobot, LOWER, UPPER, IDENTITY, _cfg
        from crosshand.real.drivers.base import RobotCommand
        from crosshand.real.safety import SafeRobot, stop_on_interrupt
        r = RecordingRobot()
        safe = SafeRobot(r, _cfg(), LOWER, UPPER, dt=0.1)
        try:
            with stop_on_interrupt(safe):
                print("ready", flush=True)
                while True:
                    safe.send(RobotCommand(np.zeros(2), IDENTITY))
                    time.sleep(0.01)
        except KeyboardInterrupt:
            print(f"stopped {{r.stops}} {{safe.stop_reason}}", flush=True)
            sys.exit(130)
    """))
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert out.strip().startswith("stopped") and "Ctrl-C" in out and int(out.split()[1]) >= 1
