"""Safety, always on: every command to a robot passes through `SafeRobot`.

    robot = SafeRobot(driver, SafetyConfig(...), lower, upper)     # lower/upper: the hand's joint limits
    with robot.watchdog(), stop_on_interrupt(robot):
        robot.heartbeat("perception")           # after every perceived frame
        robot.send(RobotCommand(q, w))          # clamped, rate limited, or refused after a stop

Per command, relative to the previous command (the measured state before the first one):
  joints   clipped to [lower + margin, upper - margin]; the change per command clipped to
           min(max_joint_step, max_joint_velocity * dt), so a far target is approached, never jumped to;
  wrist    position clipped to the workspace box; its translation per command to
           min(max_wrist_step, max_wrist_speed * dt) (scaled along the same direction), its rotation
           per command to max_wrist_rotation_step (slerp toward the target by the allowed share);
  values   a NaN/inf or wrongly shaped command is refused (SafetyViolation), never sent.
Watchdog: a thread checks each armed channel ("command", "perception") for a heartbeat within its
timeout; a stall stops the robot (driver.stop(): hold position) and later sends raise RobotStopped.
The deploy loop arms both while a primitive executes (the robot moves) and disarms them while it
plans (the robot holds still).
Ctrl-C: `stop_on_interrupt` stops the robot in the signal handler, then raises KeyboardInterrupt.
Dry run: what would be sent is printed, nothing reaches the driver.
"""
from __future__ import annotations

import contextlib
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional

import numpy as np

from crosshand.core.errors import ConfigError, CrosshandError
from crosshand.core.frames import quat_normalize, quat_slerp
from crosshand.real.drivers.base import Robot, RobotCommand, RobotState, RobotStopped


class SafetyViolation(CrosshandError, ValueError):
    """A command that cannot be made safe (NaN, wrong shape)."""


@dataclass
class SafetyConfig:
    joint_margin: float = 0.02             # rad: keep this far inside the hand's joint limits
    max_joint_velocity: float = 3.0        # rad/s
    max_joint_step: float = 0.3            # rad per command
    max_wrist_speed: float = 0.15          # m/s
    max_wrist_step: float = 0.02           # m per command
    max_wrist_rotation_step: float = 0.2   # rad per command
    workspace_lo: list[float] = field(default_factory=lambda: [-0.25, -0.25, 0.005])  # m: wrist box, world
    workspace_hi: list[float] = field(default_factory=lambda: [0.25, 0.25, 0.35])
    command_timeout: float = 1.0           # s: commands stalled this long while executing -> stop
    perception_timeout: float = 5.0        # s: no perceived frame this long -> stop
    watchdog_period: float = 0.02          # s between watchdog checks
    dry_run: bool = False                  # print what would be sent, send nothing

    def validate(self, where: str = "safety") -> None:
        for name in ("max_joint_velocity", "max_joint_step", "max_wrist_speed", "max_wrist_step",
                     "max_wrist_rotation_step", "command_timeout", "perception_timeout", "watchdog_period"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{where}.{name} must be > 0, got {getattr(self, name)}")
        if self.joint_margin < 0:
            raise ConfigError(f"{where}.joint_margin must be >= 0 rad, got {self.joint_margin}")
        lo, hi = np.asarray(self.workspace_lo, float), np.asarray(self.workspace_hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ConfigError(f"{where}: workspace_lo < workspace_hi needs 3 numbers each, got "
                              f"{self.workspace_lo}, {self.workspace_hi}")


@dataclass
class Clamped:
    command: RobotCommand
    notes: list[str]                       # what was limited (empty: sent as asked)


def _rotation_angle(qa: np.ndarray, qb: np.ndarray) -> float:
    return float(2.0 * np.arccos(np.clip(abs(float(np.dot(qa, qb))), 0.0, 1.0)))


class SafetyLimits:
    """The pure clamping of commands (no threads, no device)."""

    def __init__(self, cfg: SafetyConfig, lower: np.ndarray, upper: np.ndarray):
        cfg.validate()
        self.cfg = cfg
        self.lower = np.asarray(lower, float) + cfg.joint_margin
        self.upper = np.asarray(upper, float) - cfg.joint_margin
        if np.any(self.lower > self.upper):
            raise ConfigError(f"safety.joint_margin {cfg.joint_margin} rad leaves no range for some joints")

    def clamp(self, cmd: RobotCommand, previous: RobotCommand, dt: float) -> Clamped:
        q = np.asarray(cmd.qpos, float)
        w = np.asarray(cmd.wrist, float)
        if q.shape != self.lower.shape or w.shape != (7,):
            raise SafetyViolation(f"command shapes qpos {q.shape}, wrist {w.shape}; expected {self.lower.shape}, (7,)")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(w))) or np.linalg.norm(w[3:]) < 1e-9:
            raise SafetyViolation(f"refusing a non-finite command (qpos {q.tolist()}, wrist {w.tolist()})")
        c = self.cfg
        notes = []
        q_lim = np.clip(q, self.lower, self.upper)
        if np.any(q_lim != q):
            notes.append(f"joint limits on {int(np.sum(q_lim != q))} joints")
        step = min(c.max_joint_step, c.max_joint_velocity * dt)
        dq = q_lim - np.asarray(previous.qpos, float)
        dq_lim = np.clip(dq, -step, step)
        if np.any(dq_lim != dq):
            notes.append(f"joint step {np.abs(dq).max():.3f} > {step:.3f} rad")
        q_out = np.asarray(previous.qpos, float) + dq_lim
        p = np.clip(w[:3], c.workspace_lo, c.workspace_hi)
        if np.any(p != w[:3]):
            notes.append("wrist outside the workspace box")
        p_prev = np.asarray(previous.wrist[:3], float)
        d = p - p_prev
        dist = float(np.linalg.norm(d))
        max_d = min(c.max_wrist_step, c.max_wrist_speed * dt)
        if dist > max_d:
            p = p_prev + d * (max_d / dist)
            notes.append(f"wrist step {dist * 1e3:.1f} > {max_d * 1e3:.1f} mm")
        q_prev = quat_normalize(np.asarray(previous.wrist[3:], float))
        q_new = quat_normalize(w[3:])
        if np.dot(q_prev, q_new) < 0:
            q_new = -q_new
        angle = _rotation_angle(q_prev, q_new)
        if angle > c.max_wrist_rotation_step:
            q_new = quat_slerp(q_prev, q_new, c.max_wrist_rotation_step / angle)
            notes.append(f"wrist rotation {angle:.3f} > {c.max_wrist_rotation_step:.3f} rad")
        return Clamped(RobotCommand(q_out, np.concatenate([p, quat_normalize(q_new)])), notes)


class Watchdog:
    """Heartbeat channels with timeouts, checked by a daemon thread; a stall calls `on_stall`."""

    def __init__(self, timeouts: dict[str, float], on_stall: Callable[[str, float], None], period: float = 0.02,
                 clock: Callable[[], float] = time.monotonic):
        self.timeouts = dict(timeouts)
        self.on_stall, self.period, self.clock = on_stall, period, clock
        self._last: dict[str, float] = {}
        self._armed: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.tripped: Optional[str] = None

    def beat(self, channel: str) -> None:
        with self._lock:
            self._last[channel] = self.clock()

    def arm(self, channel: str) -> None:
        with self._lock:
            self._last[channel] = self.clock()
            self._armed.add(channel)

    def disarm(self, channel: str) -> None:
        with self._lock:
            self._armed.discard(channel)

    def check(self) -> Optional[str]:
        """The first armed channel past its timeout (and trip on it), or None."""
        now = self.clock()
        with self._lock:
            for ch in sorted(self._armed):
                late = now - self._last.get(ch, now)
                if late > self.timeouts[ch] and self.tripped is None:
                    self.tripped = ch
                    stalled = (ch, late)
                    break
            else:
                return None
        self.on_stall(*stalled)
        return stalled[0]

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if self.check() is not None:
                return

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="crosshand-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None


class SafeRobot(Robot):
    """A Robot whose every command is clamped (SafetyLimits), watched (Watchdog) and logged."""

    def __init__(self, robot: Robot, cfg: SafetyConfig, lower: np.ndarray, upper: np.ndarray, dt: float,
                 printer: Callable[[str], None] = print):
        self.robot = robot
        self.cfg = cfg
        self.limits = SafetyLimits(cfg, lower, upper)
        self.dt = float(dt)
        self.joint_names = list(robot.joint_names)
        self.print = printer
        self._previous: Optional[RobotCommand] = None
        self._stopped = threading.Event()
        self.stop_reason: Optional[str] = None
        self.clamp_log: list[list[str]] = []
        self.sent: list[RobotCommand] = []
        self._watchdog = Watchdog({"command": cfg.command_timeout, "perception": cfg.perception_timeout},
                                  self._stall, cfg.watchdog_period)

    # ---- Robot -------------------------------------------------------------------------------
    def connect(self) -> None:
        self.robot.connect()

    def read_state(self) -> RobotState:
        return self.robot.read_state()

    def send(self, command: RobotCommand) -> RobotCommand:
        """Clamp and send (dry run: print only); returns what was (or would be) sent."""
        if self._stopped.is_set():
            raise RobotStopped(f"robot stopped ({self.stop_reason}): no more commands")
        if self._previous is None:
            s = self.robot.read_state()
            self._previous = RobotCommand(np.asarray(s.qpos, float), np.asarray(s.wrist_pose, float))
        out = self.limits.clamp(command, self._previous, self.dt)
        self.clamp_log.append(out.notes)
        if self.cfg.dry_run:
            self.print(f"dry run: would send qpos {np.round(out.command.qpos, 4).tolist()} wrist "
                       f"{np.round(out.command.wrist, 4).tolist()}" + (f" (limited: {'; '.join(out.notes)})"
                                                                      if out.notes else ""))
        else:
            self.robot.send(out.command)
        self._previous = out.command
        self.sent.append(out.command)
        self._watchdog.beat("command")
        return out.command

    def stop(self, reason: str = "stop requested") -> None:
        if not self._stopped.is_set():
            self.stop_reason = reason
        self._stopped.set()
        self.robot.stop()

    def close(self) -> None:
        self._watchdog.stop()
        self.robot.close()

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    # ---- watchdog ----------------------------------------------------------------------------
    def _stall(self, channel: str, late: float) -> None:
        self.print(f"watchdog: no {channel} for {late:.2f} s (timeout "
                   f"{self._watchdog.timeouts[channel]:.2f} s): stopping the robot")
        self.stop(f"watchdog: {channel} stalled {late:.2f} s")

    def heartbeat(self, channel: str) -> None:
        self._watchdog.beat(channel)

    def arm(self, channel: str) -> None:
        self._watchdog.arm(channel)

    def disarm(self, channel: str) -> None:
        self._watchdog.disarm(channel)

    @contextlib.contextmanager
    def watchdog(self) -> Iterator["SafeRobot"]:
        self._watchdog.start()
        try:
            yield self
        finally:
            self._watchdog.stop()


@contextlib.contextmanager
def stop_on_interrupt(robot: Robot) -> Iterator[None]:
    """Ctrl-C (SIGINT) stops the robot at once, in the handler, then raises KeyboardInterrupt.
    Outside the main thread (where signals cannot be caught) it only stops on the exception."""
    def handler(signum, frame):
        try:
            robot.stop("Ctrl-C") if isinstance(robot, SafeRobot) else robot.stop()
        finally:
            raise KeyboardInterrupt

    previous = None
    main = threading.current_thread() is threading.main_thread()
    if main:
        previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    except KeyboardInterrupt:
        robot.stop("Ctrl-C") if isinstance(robot, SafeRobot) else robot.stop()
        raise
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
