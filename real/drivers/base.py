"""One robot interface and one camera interface, shared by the simulator and the hardware.

    robot.connect()
    s = robot.read_state()            # RobotState: hand qpos/qvel [dof], wrist pose [7] (world), time
    robot.send(RobotCommand(q, w))    # joint targets [dof] + wrist target pose [7]
    robot.stop()                      # halt now: hold where it is; later sends are refused
    robot.close()

    cam.connect(); depth = cam.read_depth(); cam.close()     # [H, W] float32 m, 0 = no return

A hardware robot is an arm carrying a hand (`ArmHandRobot`): the arm moves the wrist (ArmDriver:
wrist pose in the world), the hand its joints (HandDriver: joint targets in the hand's URDF joint
order and units, rad). Joint names and order are those of the robots registry's hand. Every
driver imports its vendor SDK in `connect`, never at module load.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Optional

import numpy as np

from crosshand.core.errors import CrosshandError


class DriverError(CrosshandError, RuntimeError):
    """A device is missing, refused a command or reported a fault."""


class RobotStopped(DriverError):
    """A command was sent after stop() (the watchdog or Ctrl-C halted the robot)."""


@dataclass
class RobotState:
    qpos: np.ndarray                 # [dof] measured hand joints (rad or m)
    qvel: np.ndarray                 # [dof]
    wrist_pose: np.ndarray           # [7] world xyz (m) + wxyz
    time: float                      # s, the driver's clock
    arm_q: Optional[np.ndarray] = None  # [7] arm joints (rad) where there is an arm


@dataclass
class RobotCommand:
    qpos: np.ndarray                 # [dof] hand joint targets
    wrist: np.ndarray                # [7] wrist target, world xyz + wxyz


class Robot(abc.ABC):
    joint_names: list[str]

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def read_state(self) -> RobotState: ...

    @abc.abstractmethod
    def send(self, command: RobotCommand) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None:
        """Halt motion now (hold the current position). Must be safe to call from another thread,
        twice, or before connect."""

    def close(self) -> None:
        """Release the device (after stop)."""


class HandDriver(abc.ABC):
    joint_names: list[str]

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def read_joints(self) -> tuple[np.ndarray, np.ndarray]:
        """(qpos [dof], qvel [dof]) in URDF joint order, rad and rad/s."""

    @abc.abstractmethod
    def send_joint_targets(self, q: np.ndarray) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    def close(self) -> None: ...


class ArmDriver(abc.ABC):
    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def read_wrist_pose(self) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """(wrist pose [7] world, arm joints [n] or None)."""

    @abc.abstractmethod
    def send_wrist_pose(self, pose: np.ndarray) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    def close(self) -> None: ...


class Camera(abc.ABC):
    name: str

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def read_depth(self) -> np.ndarray:
        """[H, W] float32 depth z in m (0: no return), the calibration's size."""

    def close(self) -> None: ...


class ArmHandRobot(Robot):
    """An arm moving the wrist and a hand on it, as one Robot."""

    def __init__(self, arm: ArmDriver, hand: HandDriver):
        import time

        self.arm, self.hand = arm, hand
        self.joint_names = list(hand.joint_names)
        self._clock = time.monotonic
        self._stopped = False

    def connect(self) -> None:
        self.arm.connect()
        self.hand.connect()

    def read_state(self) -> RobotState:
        q, qd = self.hand.read_joints()
        w, arm_q = self.arm.read_wrist_pose()
        return RobotState(np.asarray(q, float), np.asarray(qd, float), np.asarray(w, float), self._clock(), arm_q)

    def send(self, command: RobotCommand) -> None:
        if self._stopped:
            raise RobotStopped("robot stopped: no more commands until it is reconnected")
        self.arm.send_wrist_pose(np.asarray(command.wrist, float))
        self.hand.send_joint_targets(np.asarray(command.qpos, float))

    def stop(self) -> None:
        self._stopped = True
        errors = []
        for dev in (self.arm, self.hand):  # both, even if the first fails
            try:
                dev.stop()
            except Exception as e:  # a failing stop must not keep the other device moving
                errors.append(f"{type(dev).__name__}: {e}")
        if errors:
            raise DriverError("stop failed on " + "; ".join(errors))

    def close(self) -> None:
        self.arm.close()
        self.hand.close()
