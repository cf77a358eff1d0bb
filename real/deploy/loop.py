"""The deployment loop: perceive -> plan -> safety -> execute -> record, K replans.

    summary = run_deploy(load_deploy_config("configs/real/sim_tiny.yaml"), Path("runs/deploy/sim_tiny"))

Backends share everything but the devices:
  sim       the project's env is the world (SimRobot: one env control step per command) and the rig's
            cameras render it (SimCamera: depth images with the sensor's noise); scene 0 is the robot.
  hardware  ArmHandRobot(xArm, Ability Hand | XHand) and one RealSense per camera of the rig file.
Per replan: every camera's depth -> perceived object particles (the hand's pixels cleared by its
FK mesh) -> MPC.replan from the perceived object (planner.dynamics = checkpoint: a world model)
or from the simulator's own state (planner.dynamics = simulator: the env as its own model, the
oracle; the env is borrowed and its state restored) -> the first `execute` primitives, every
command through SafeRobot (limits, watchdog, Ctrl-C) -> after each command the robot state and the
cameras are read again and perceived (the episode's frames, one per control step).
Writes into the run folder: config.yaml (resolved), episodes/<hand>/<task>/...-000000.h5 (domain
real: the run as training / diagnosis data), renders/*.png, summary.json (Chamfer to the target per
frame, plan costs, timings, how the run ended). A stop (watchdog, Ctrl-C, a device error) still
writes what was recorded.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.real.deploy.config import DeployConfig
from crosshand.real.drivers.base import Robot, RobotCommand, RobotStopped
from crosshand.real.perception.cloud import chamfer
from crosshand.real.perception.object import perceive_object
from crosshand.real.recorder import Capture, RecorderConfig, build_episode
from crosshand.real.safety import SafeRobot, stop_on_interrupt


class BorrowedEnvDynamics:
    """SimulatorDynamics on the env that is also the robot's world: the world's state is saved
    before the rollouts and restored after, so planning never moves the robot."""

    def __init__(self, env: Any):
        from crosshand.plan.dynamics import SimulatorDynamics

        self.env = env
        self.inner = SimulatorDynamics(env)

    def __call__(self, state, motion):
        saved = self.env.get_state()
        try:
            return self.inner(state, motion)
        finally:
            self.env.set_state(saved)


class Devices:
    """The robot, the cameras and (sim) the env of one run; close() closes the env if it owns it."""

    def __init__(self, robot: Robot, cameras: list, hand: Any, dt: float, env: Any = None, owns_env: bool = True):
        self.robot, self.cameras, self.hand, self.dt, self.env = robot, cameras, hand, dt, env
        self.owns_env = owns_env

    def connect(self) -> None:
        self.robot.connect()
        for c in self.cameras:
            c.connect()

    def close(self) -> None:
        for c in self.cameras:
            c.close()
        self.robot.close()
        if self.env is not None and self.owns_env:
            self.env.close()


def build_sim_env(cfg: DeployConfig):
    """The sim backend's world: the env preset with the deploy's hand (taichi initialised here)."""
    from crosshand.sim import backend
    from crosshand.sim.envs import load_env_config, make_env

    backend.init("cpu" if cfg.device == "cpu" else "auto")
    env_cfg = load_env_config(cfg.sim.env, [f"hand={cfg.hand}", *cfg.sim.overrides])
    if env_cfg.task != cfg.task:
        raise ConfigError(f"sim.env {cfg.sim.env} is a {env_cfg.task} env, the deploy task is {cfg.task}")
    return make_env(env_cfg)


def sim_devices(cfg: DeployConfig, rig, env, owns_env: bool = True, start_state=None) -> Devices:
    """SimRobot + one SimCamera per camera of the rig, on `env` (reset by the robot's connect, or
    set to start_state)."""
    from crosshand.real.drivers.sim_backend import SimCamera, SimRobot

    robot = SimRobot(env, seed=cfg.sim.seed, start_state=start_state)
    cameras = [SimCamera(env, c, cfg.sim.render, seed=cfg.sim.seed + 1000 + k, hand_occlusion=cfg.sim.hand_occlusion)
               for k, c in enumerate(rig.pinhole_cameras())]
    return Devices(robot, cameras, env.hand, float(env.spec.dt), env, owns_env)


def build_devices(cfg: DeployConfig, rig) -> Devices:
    if cfg.backend == "sim":
        return sim_devices(cfg, rig, build_sim_env(cfg))
    from crosshand.real.drivers.base import ArmHandRobot
    from crosshand.real.drivers.realsense import RealSenseCamera
    from crosshand.real.drivers.xarm import XArmDriver
    from crosshand.robots.registry import get_hand

    hand = get_hand(cfg.hand)
    h = cfg.hardware
    if h.hand_driver == "ability":
        from crosshand.real.drivers.ability_hand import AbilityHandDriver

        hand_driver = AbilityHandDriver(h.ability, hand.joint_names)
    else:
        from crosshand.real.drivers.xhand import XHandDriver

        hand_driver = XHandDriver(h.xhand, hand.joint_names)
    robot = ArmHandRobot(XArmDriver(h.arm), hand_driver)
    cameras = [RealSenseCamera(c, fps=h.camera_fps) for c in rig.cameras]
    return Devices(robot, cameras, hand, h.control_dt)


def _planner(cfg: DeployConfig, devices: Devices, target: np.ndarray):
    from crosshand.plan import MPC, ActionSpace, ChamferCost, PlanSearch, SinkhornEMDCost, TablePenalty

    space = ActionSpace(devices.hand, cfg.task, cfg.planner.action_space, device=cfg.device)
    sampler = PlanSearch(len(space.names), space.horizon, space.param_dim, cfg.planner.search, active=space.active)
    if cfg.planner.dynamics == "simulator":
        dynamics = BorrowedEnvDynamics(devices.env)
    else:
        from crosshand.plan import WorldModelDynamics

        dynamics = WorldModelDynamics.from_checkpoint(cfg.planner.checkpoint, cfg.device)
    cost = ChamferCost() if cfg.planner.cost == "chamfer" else SinkhornEMDCost()
    penalties = [TablePenalty(weight=cfg.planner.table_penalty)] if cfg.planner.table_penalty > 0 else []
    return MPC(dynamics, cost, sampler, space, target, penalties=penalties)


def _hold(cfg: DeployConfig, mpc: Any, state: Any, plan: Any, observed: np.ndarray) -> tuple[Optional[float], bool]:
    """The planner's hold rule (crosshand.plan.closed_loop.should_hold): (the reference cost, whether to
    send nothing). The reference: the same dynamics' prediction of holding still for the plan's
    length, or the perceived object's cost."""
    if not cfg.planner.hold_if_worse:
        return None, False
    from crosshand.plan.closed_loop import observed_cost, should_hold

    reference = mpc.predict_still(state) if cfg.planner.hold_reference == "still" else observed_cost(mpc, observed)
    return reference, should_hold(plan.task_cost, reference, cfg.planner.hold_margin)


def _render(path: Path, perceived: np.ndarray, target: np.ndarray, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8, 4))
    for i, (elev, azim) in enumerate(((25, -60), (0, -90))):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.scatter(*target.T, s=4, c="tab:red", alpha=0.4, label="target")
        ax.scatter(*perceived.T, s=4, c="tab:blue", label="perceived")
        ax.view_init(elev, azim)
        ax.set_xlabel("x [m]")
        ax.set_zlabel("z [m]")
        lo, hi = np.minimum(perceived.min(0), target.min(0)), np.maximum(perceived.max(0), target.max(0))
        c, r = (lo + hi) / 2, float((hi - lo).max()) / 2 + 1e-3
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(max(c[2] - r, lo[2] - 1e-3), c[2] + r)
    fig.axes[0].legend(loc="upper left", fontsize=7)
    fig.suptitle(title, fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _render_curve(path: Path, chamfers: list[float], replan_frames: list[int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(np.arange(len(chamfers)), np.asarray(chamfers) * 1e3, "o-", ms=3)
    for f in replan_frames:
        ax.axvline(f, color="0.8", lw=0.8)
    ax.set_xlabel("frame (control step)")
    ax.set_ylabel("Chamfer to target [mm]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_deploy(cfg: DeployConfig, out: Path, log: Callable[[str], None] = print,
               devices: Optional[Devices] = None) -> dict:
    """Run the loop (see the module doc); returns the summary that is also written to summary.json.
    `devices` replaces the ones the config would build (a test injects a stalling camera)."""
    from crosshand.core.atomic import write_bytes_atomic
    from crosshand.core.config import config_to_yaml, save_config
    from crosshand.core.io import episode_path, write_episode
    from crosshand.plan import PlanState
    from crosshand.real.deploy.targets import build_target
    from crosshand.real.perception.rig import load_rig

    cfg.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    rig = load_rig(cfg.rig)
    cams = rig.pinhole_cameras()
    t_start = time.perf_counter()
    devices = devices or build_devices(cfg, rig)
    hand = devices.hand
    safe = SafeRobot(devices.robot, cfg.safety, hand.lower, hand.upper, devices.dt, printer=log)
    from crosshand.sim.observe.hand_mesh import HandMesh

    hand_mesh = HandMesh(hand)  # the robot hand's link meshes: its pixels are cleared before fusing
    capture = Capture(rig=rig, embodiment=hand.uid, task=cfg.task,
                      params={"deploy": {"backend": cfg.backend, "dynamics": cfg.planner.dynamics}})
    objects: list[np.ndarray] = []
    previous = None  # the latest ObjectEstimate (perception's memory)
    chamfers: list[float] = []
    truths: list[np.ndarray] = []
    replans: list[dict] = []
    replan_frames: list[int] = []
    timing = {"perceive_s": 0.0, "plan_s": 0.0, "execute_s": 0.0}
    ended, target = "completed", None
    pending_action: Optional[RobotCommand] = None

    def perceive() -> None:
        """Read the robot and every camera, perceive the object, append a frame."""
        nonlocal previous
        t0 = time.perf_counter()
        s = safe.read_state()
        depths = [c.read_depth() for c in devices.cameras]
        # the previous estimate: what the hand hides from every camera now is carried from it
        est = perceive_object(depths, cams, cfg.perception, rig.workspace_lo, rig.workspace_hi,
                              hand_mesh=hand_mesh.posed(s.qpos, s.wrist_pose), previous=previous)
        previous = est
        safe.heartbeat("perception")
        if capture.frames and pending_action is not None:
            capture.frames[-1].action_qpos = pending_action.qpos
            capture.frames[-1].action_wrist = pending_action.wrist
        capture.add(s.time, depths if cfg.store_depth else [], qpos=s.qpos, qvel=s.qvel, wrist_pose=s.wrist_pose)
        objects.append(est.points.astype(np.float64))
        if devices.env is not None:  # the simulator's own particles: tells perception errors from physics
            truths.append(np.asarray(devices.env.observe().object_particles[0], np.float64))
        if target is not None:
            chamfers.append(chamfer(est.points, target))
        timing["perceive_s"] += time.perf_counter() - t0

    try:
        devices.connect()
        with safe.watchdog(), stop_on_interrupt(safe):
            perceive()
            target = build_target(cfg.target, objects[0], rig.table_z, cfg.perception.count)
            chamfers.append(chamfer(objects[0], target))
            log(f"frame 0: Chamfer to the target {chamfers[0] * 1e3:.2f} mm")
            mpc = _planner(cfg, devices, target)
            for k in range(cfg.steps):
                if cfg.goal_chamfer > 0 and chamfers[-1] <= cfg.goal_chamfer:
                    ended = "goal reached"
                    break
                t0 = time.perf_counter()
                last = safe.sent[-1] if safe.sent else None
                s = safe.read_state()
                if cfg.planner.dynamics == "simulator":
                    state = PlanState.from_env(devices.env)
                    state.object_particles = objects[-1]  # what the cameras see; the rollouts start from env_state
                else:
                    state = PlanState(object_particles=objects[-1], qpos=last.qpos if last else s.qpos,
                                      wrist=last.wrist if last else s.wrist_pose)
                plan = mpc.replan(state, executed=cfg.planner.execute)
                reference, held = _hold(cfg, mpc, state, plan, objects[-1])
                timing["plan_s"] += time.perf_counter() - t0
                qs, ws = plan.actions(cfg.planner.execute)
                replan_frames.append(len(objects) - 1)
                replans.append({"frame": len(objects) - 1, "primitives": plan.primitives[:cfg.planner.execute],
                                "predicted_cost": plan.cost, "predicted_task_cost": plan.task_cost,
                                "reference_cost": reference, "held": held,
                                "seconds": plan.seconds, "evaluations": plan.evaluations})
                log(f"replan {k + 1}/{cfg.steps}: {plan.primitives[0][0]} "
                    f"{ {n: round(v, 4) for n, v in plan.primitives[0][1].items()} } predicted cost "
                    f"{plan.cost * 1e3:.2f} mm ({plan.seconds:.1f} s)"
                    + (f"; held: not predicted to beat {cfg.planner.hold_reference} ({reference * 1e3:.2f} mm)"
                       if held else ""))
                if held:  # the robot stays; the next replan starts from the same perceived object
                    continue
                t1 = time.perf_counter()
                # while the robot moves, commands and perception must keep coming (the watchdog);
                # while it plans, it holds still and neither is watched
                safe.arm("command")
                safe.arm("perception")
                for t in range(len(qs)):
                    pending_action = safe.send(RobotCommand(qs[t], ws[t]))
                    perceive()
                safe.disarm("command")
                safe.disarm("perception")
                timing["execute_s"] += time.perf_counter() - t1
                log(f"  after {len(qs)} commands: Chamfer to the target {chamfers[-1] * 1e3:.2f} mm")
                if cfg.renders:
                    _render(out / "renders" / f"replan_{k:02d}.png", objects[-1], target,
                            f"after replan {k + 1}: Chamfer {chamfers[-1] * 1e3:.2f} mm")
    except RobotStopped as e:
        ended = f"stopped: {safe.stop_reason or e}"
    except KeyboardInterrupt:
        ended = "interrupted (Ctrl-C): robot stopped"
    finally:
        if safe.stopped and ended == "completed":
            ended = f"stopped: {safe.stop_reason}"
        try:
            if not safe.stopped:
                safe.stop("end of run")
        finally:
            devices.close()
    log(f"run {ended}")
    summary: dict[str, Any] = {
        "ended": ended, "backend": cfg.backend, "hand": hand.uid, "task": cfg.task, "frames": len(objects),
        "chamfer_m": chamfers, "initial_chamfer_m": chamfers[0] if chamfers else None,
        "final_chamfer_m": chamfers[-1] if chamfers else None, "replans": replans,
        "clamped_commands": int(sum(1 for n in safe.clamp_log if n)), "commands": len(safe.sent),
        "held_replans": sum(1 for r in replans if r["held"]),
        "clamp_notes": sorted({note.split(" ")[0] + " " + note.split(" ")[1] for n in safe.clamp_log for note in n}),
        "dry_run": cfg.safety.dry_run, "seconds": {**timing, "total_s": time.perf_counter() - t_start},
    }
    if truths and target is not None:
        summary["sim_truth_chamfer_m"] = [chamfer(x, target) for x in truths]
    if len(objects) >= 2:
        rec = RecorderConfig(n_object_particles=cfg.perception.count, object=cfg.perception,
                             store_depth=cfg.store_depth, dt_tolerance=0.5 if cfg.backend == "hardware" else 0.2)
        if cfg.backend == "sim":
            for i, f in enumerate(capture.frames):  # the simulated clock is exact: one dt per frame
                f.time = i * devices.dt
        ep = build_episode(capture, rec, config_to_yaml(cfg), objects=objects)
        path = write_episode(episode_path(out / "episodes", hand.uid, cfg.task, 0), ep)
        summary["episode"] = str(path.relative_to(out))
    if cfg.renders and chamfers:
        _render_curve(out / "renders" / "chamfer.png", chamfers, replan_frames)
    if target is not None:
        import io

        buf = io.BytesIO()
        np.save(buf, target)
        write_bytes_atomic(out / "target.npy", buf.getvalue())
    write_bytes_atomic(out / "summary.json", (json.dumps(summary, indent=1, default=float) + "\n").encode())
    return summary
