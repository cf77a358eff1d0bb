"""The simulator as a robot and a camera rig: the project's env (crosshand.sim.envs: SAPIEN hand
coupled to MPM plasticine) behind the same Robot / Camera interfaces as the hardware, so the
deploy loop, safety and recorder run unchanged on it.

- SimRobot: `send` is one control step of the env toward the command (env.step: the PD targets
  ramp over its physics steps), `read_state` the env's measured joints and wrist. The simulated
  clock is the env's time; a command takes `env.spec.dt` of it.
- SimCamera: a calibrated camera of the rig rendering the env's current scene (all of the dough's
  MPM particles as balls, the table, the hand's link meshes posed by FK) with the depth sensor's
  errors (sim_render). Its calibration is the rig file's, as for a real camera.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from crosshand.real.drivers.base import Camera, Robot, RobotCommand, RobotState, RobotStopped
from crosshand.real.drivers.sim_render import SimDepthConfig, render_depth


class SimRobot(Robot):
    def __init__(self, env, seed: int = 0, scene: int = 0, start_state=None):
        """start_state: an EnvState to start from instead of env.reset(seed) (e.g. a saved reset,
        which skips the dough's settling)."""
        self.env = env
        self.seed = int(seed)
        self.scene = int(scene)
        self.start_state = start_state
        self.joint_names = list(env.spec.joint_names)
        self._stopped = False
        self._connected = False
        self.commands_sent = 0

    def connect(self) -> None:
        if not self._connected:
            if self.start_state is not None:
                self.env.set_state(self.start_state)
            else:
                self.env.reset(self.seed)
            self._connected = True
        self._stopped = False

    def read_state(self) -> RobotState:
        obs = self.env.observe()
        b = self.scene
        return RobotState(obs.qpos[b].astype(np.float64), obs.qvel[b].astype(np.float64),
                          obs.wrist_pose[b].astype(np.float64), float(obs.time))

    def send(self, command: RobotCommand) -> None:
        if self._stopped:
            raise RobotStopped("simulated robot stopped: no more commands until connect()")
        from crosshand.sim.envs.base import Action

        B = self.env.spec.batch
        q = np.tile(np.asarray(command.qpos, np.float64), (B, 1))
        w = np.tile(np.asarray(command.wrist, np.float64), (B, 1))
        self.env.step(Action(q, w))
        self.commands_sent += 1

    def stop(self) -> None:
        """Refuse further commands. The simulated world advances only when a command is sent, so
        the hand holds where it is by itself; nothing touches the env here, which makes stop safe
        from the watchdog's thread while the loop's thread is inside the env."""
        self._stopped = True

    @property
    def stopped(self) -> bool:
        return self._stopped


class SimCamera(Camera):
    def __init__(self, env, camera, render: Optional[SimDepthConfig] = None, seed: int = 0, scene: int = 0,
                 hand_occlusion: bool = True):
        """camera: a crosshand.sim.observe.PinholeCamera (from the rig file)."""
        self.env, self.cam, self.scene = env, camera, int(scene)
        self.name = camera.name
        self.render = render or SimDepthConfig()
        self.rng = np.random.default_rng(seed)
        self.hand_occlusion = hand_occlusion
        self._hand_mesh = None

    def connect(self) -> None:
        if self.hand_occlusion and self._hand_mesh is None:
            from crosshand.sim.observe.hand_mesh import HandMesh

            self._hand_mesh = HandMesh(self.env.hand)

    def object_points(self) -> np.ndarray:
        """All of the object's particles now (the plasticine's MPM particles; otherwise the env's
        observed object particles)."""
        if hasattr(self.env, "dough_particles"):
            return self.env.dough_particles(self.scene)
        return self.env.observe().object_particles[self.scene]

    def read_depth(self) -> np.ndarray:
        mesh = None
        if self._hand_mesh is not None:
            obs = self.env.observe()
            mesh = self._hand_mesh.posed(obs.qpos[self.scene], obs.wrist_pose[self.scene])
        return render_depth(self.cam, self.object_points(), self.render, self.rng, hand_mesh=mesh)
