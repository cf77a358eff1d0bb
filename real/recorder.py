"""A capture (multi-view depth images + hand meshes or robot joint states, per frame) -> one h5
episode of domain `real` (crosshand.core.io), so measurements feed co-training and diagnosis.

    capture = Capture(rig=rig, embodiment="ability", task="plasticine")
    capture.add(t, depths, qpos=q, wrist_pose=w, action_qpos=target_q, action_wrist=target_w)   # robot
    capture.add(t, depths, hand_vertices=V)                                                       # human
    ep = build_episode(capture, RecorderConfig(n_object_particles=300))
    write_episode(episode_path(root, "ability", "plasticine", 0), ep)

What goes where (docs/h5_schema.md, "Measured data"):
  object/particles   perceived per frame (crosshand.real.perception.object), the hand's returns
                     removed first (its mesh's pixels; for an estimated human mesh also within
                     hand_margin of it): FPS of the reconstructed surface, re-drawn every frame, so
                     has_correspondence = false
  hand/particles     robot: FK of the measured joints and wrist (the robots registry's particles and
                     link ids); human: the mesh tracker's particles (correspondences across frames)
  hand/qpos          robot: measured joints; human: no joints ([T, 0]) unless the capture has them
  hand/wrist_pose    robot: measured; human: the rigid part of the hand's motion, the Kabsch fit of
                     frame t's particles to frame 0's, applied to a frame at the first frame's centroid
  action/*           the commands sent (kind `target` / `pose`); without commands (a human
                     demonstration) the next frame's measured state, the natural absolute target
  contact            not measured: all false, params {"contact": "unknown"}
  extra/             camera_intrinsics, camera_extrinsics (static); time [T] (capture clock, s);
                     object_visible [T, No] (all true: perceived particles are samples of the
                     reconstruction, never padding); depth [T, n_cam, H, W] float32 m if store_depth;
                     qvel [T, dof] when measured
dt is the mean frame interval of the capture clock; intervals deviating more than `dt_tolerance`
from it are refused (the schema has one dt; resample the capture first).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.real.perception.object import ObjectPerceptionConfig, perceive_object
from crosshand.real.perception.rig import RigConfig


@dataclass
class RecorderConfig:
    n_object_particles: int = 300
    n_hand_particles: int = 600            # human meshes; a robot hand uses its description's count
    object: ObjectPerceptionConfig = field(default_factory=ObjectPerceptionConfig)
    store_depth: bool = False             # keep the raw depth images in extra/depth
    dt_tolerance: float = 0.2             # relative deviation of a frame interval from the mean dt
    seed: int = 0


@dataclass
class CaptureFrame:
    time: float                                   # s, capture clock
    depths: list[np.ndarray]                      # per camera [H, W] m (0: no return)
    qpos: Optional[np.ndarray] = None             # [dof] measured hand joints (robot)
    qvel: Optional[np.ndarray] = None             # [dof]
    wrist_pose: Optional[np.ndarray] = None       # [7] measured wrist pose (robot arm's flange + mount)
    hand_vertices: Optional[np.ndarray] = None    # [V, 3] world: an estimated hand mesh (human)
    action_qpos: Optional[np.ndarray] = None      # [dof] joint targets sent after this frame
    action_wrist: Optional[np.ndarray] = None     # [7] wrist target sent after this frame


@dataclass
class Capture:
    rig: RigConfig
    embodiment: str                               # robots registry uid, or "human"
    task: str
    frames: list[CaptureFrame] = field(default_factory=list)
    hand_faces: Optional[np.ndarray] = None       # [F, 3] topology of the hand meshes (human)
    hand_vertex_labels: Optional[np.ndarray] = None  # [V] segment per vertex (optional)
    hand_label_names: Optional[list[str]] = None
    joint_names: Optional[list[str]] = None       # human with joints: their names
    params: dict = field(default_factory=dict)    # anything known about the object (JSON-able)

    def add(self, time: float, depths: Sequence[np.ndarray], **kw) -> None:
        self.frames.append(CaptureFrame(float(time), [np.asarray(d, np.float32) for d in depths], **kw))


def _dt(times: np.ndarray, tol: float) -> float:
    if len(times) < 2:
        raise ConfigError(f"a capture needs at least 2 frames, got {len(times)}")
    steps = np.diff(times)
    if not np.all(steps > 0):
        raise ConfigError("capture frame times must increase strictly")
    dt = float(steps.mean())
    worst = float(np.max(np.abs(steps - dt)) / dt)
    if worst > tol:
        raise ConfigError(f"capture frame intervals deviate up to {worst:.0%} from their mean {dt:.4g} s "
                          f"(dt_tolerance {tol:.0%}): resample the capture to a fixed rate first")
    return dt


def _kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising sum |R a_i + t - b_i|^2 (proper rotation)."""
    ca, cb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


def _robot_hand(capture: Capture):
    from crosshand.robots.registry import get_hand

    hand = get_hand(capture.embodiment)
    q = np.stack([np.asarray(f.qpos, np.float64) for f in capture.frames])
    w = np.stack([np.asarray(f.wrist_pose, np.float64) for f in capture.frames])
    if q.shape[1] != hand.dof:
        raise ConfigError(f"capture qpos has {q.shape[1]} joints, hand {hand.uid} has {hand.dof} ({hand.joint_names})")
    import torch

    kin = hand.kinematics("cpu", "float64")
    with torch.no_grad():
        X = kin.particles(torch.as_tensor(q), torch.as_tensor(w)).numpy()
    from crosshand.sim.observe.hand_mesh import HandMesh

    mesh = HandMesh(hand)
    meshes = [mesh.posed(q[t], w[t]) for t in range(len(q))]  # the hand's pixels are cleared by its FK mesh
    return (X, np.asarray(hand.particles().link_ids, np.int32), list(hand.link_names), list(hand.joint_names), q, w,
            [None] * len(q), meshes)


def _human_hand(capture: Capture, cfg: RecorderConfig):
    from crosshand.core.frames import matrix_to_quat
    from crosshand.real.perception.hand import HandParticleTracker

    if capture.hand_faces is None:
        raise ConfigError("a capture with hand meshes needs hand_faces (the meshes' shared topology)")
    V = np.stack([np.asarray(f.hand_vertices, np.float64) for f in capture.frames])
    tracker = HandParticleTracker.from_first_frame(V[0], capture.hand_faces, cfg.n_hand_particles, cfg.seed,
                                                   capture.hand_vertex_labels, capture.hand_label_names)
    X = tracker.particles(V)
    c0 = X[0].mean(0)
    wrist = np.zeros((len(X), 7))
    for t in range(len(X)):
        R, tr = _kabsch(X[0], X[t])
        wrist[t, :3] = R @ c0 + tr
        wrist[t, 3:] = matrix_to_quat(R)
    measured = [f.qpos is not None for f in capture.frames]
    if any(measured) and not all(measured):
        raise ConfigError("qpos is given for some frames of the capture and not others")
    q = np.stack([np.asarray(f.qpos, np.float64) for f in capture.frames]) if all(measured) else np.zeros((len(X), 0))
    names = capture.joint_names or [f"q{i}" for i in range(q.shape[1])]
    if len(names) != q.shape[1]:
        raise ConfigError(f"capture.joint_names lists {len(names)} joints, qpos has {q.shape[1]}")
    # where the hand is: its mesh clears its pixels; an estimated mesh is off by up to ~1 cm, so its
    # vertices and dense surface samples also remove the returns within hand_margin of it
    dense = HandParticleTracker.from_first_frame(V[0], capture.hand_faces, 10 * cfg.n_hand_particles, cfg.seed + 1)
    hand_points = np.concatenate([V, dense.particles(V)], axis=1)
    meshes = [(V[t], capture.hand_faces) for t in range(len(V))]
    return X, tracker.link_ids, tracker.link_names, names, q, wrist, hand_points, meshes


def build_episode(capture: Capture, cfg: RecorderConfig, config_yaml: str = "",
                  objects: Optional[Sequence[np.ndarray]] = None):
    """The capture as an Episode of domain `real` (see the module doc); perception runs per frame
    unless `objects` gives each frame's perceived particles [No, 3] already (the deploy loop's)."""
    from crosshand.core.io import Episode, EpisodeMeta
    from crosshand.core.progress import progress_bar

    capture.rig.validate()
    frames = capture.frames
    times = np.array([f.time for f in frames])
    dt = _dt(times, cfg.dt_tolerance)
    has_mesh = [f.hand_vertices is not None for f in frames]
    has_robot = [f.qpos is not None and f.wrist_pose is not None for f in frames]
    if all(has_mesh):
        X, link_ids, link_names, joint_names, q, w, hand_points, meshes = _human_hand(capture, cfg)
    elif all(has_robot):
        X, link_ids, link_names, joint_names, q, w, hand_points, meshes = _robot_hand(capture)
    else:
        raise ConfigError("every capture frame needs either hand_vertices (a hand mesh) or qpos + wrist_pose "
                          "(a robot), the same kind in all frames")
    cams = capture.rig.pinhole_cameras()
    ocfg = ObjectPerceptionConfig(**{**vars(cfg.object), "count": cfg.n_object_particles, "seed": cfg.seed})
    if objects is not None:
        if len(objects) != len(frames) or any(np.shape(o) != (cfg.n_object_particles, 3) for o in objects):
            raise ConfigError(f"build_episode: objects must be {len(frames)} arrays [{cfg.n_object_particles}, 3]")
        frames_to_perceive: list = []
    else:
        frames_to_perceive = list(enumerate(frames))
        objects = []
    with progress_bar(transient=True) as bar:
        task = bar.add_task("perceiving frames", total=len(frames_to_perceive))
        for t, f in frames_to_perceive:
            if len(f.depths) != len(cams):
                raise ConfigError(f"frame at t = {f.time} s has {len(f.depths)} depth images, the rig "
                                  f"{capture.rig.name} has {len(cams)} cameras")
            objects.append(perceive_object(f.depths, cams, ocfg, capture.rig.workspace_lo,
                                           capture.rig.workspace_hi, hand_points[t], meshes[t]).points)
            bar.advance(task)
    T = len(frames)
    sent_q = [f.action_qpos is not None for f in frames[:-1]]
    sent_w = [f.action_wrist is not None for f in frames[:-1]]
    aq = (np.stack([np.asarray(f.action_qpos, np.float64) for f in frames[:-1]]) if all(sent_q) and q.shape[1]
          else q[1:])
    aw = np.stack([np.asarray(f.action_wrist, np.float64) for f in frames[:-1]]) if all(sent_w) else w[1:]
    extra = {"time": times, "object_visible": np.ones((T, cfg.n_object_particles), bool)}
    if cfg.store_depth:
        extra["depth"] = np.stack([np.stack(f.depths) for f in frames]).astype(np.float32)
    if all(f.qvel is not None for f in frames):
        extra["qvel"] = np.stack([np.asarray(f.qvel, np.float32) for f in frames])
    params = {"contact": "unknown", **capture.params}
    meta = EpisodeMeta(dt=dt, domain="real", embodiment=capture.embodiment, task=capture.task,
                       link_names=list(link_names), joint_names=list(joint_names), seed=cfg.seed,
                       config=config_yaml, params=params, has_correspondence=False,
                       qpos_action="target", wrist_action="pose")
    return Episode(meta=meta, hand_particles=X.astype(np.float32), hand_link_ids=np.asarray(link_ids, np.int32),
                   hand_qpos=q.astype(np.float32), wrist_pose=w.astype(np.float32),
                   object_particles=np.stack(objects).astype(np.float32), action_qpos=aq.astype(np.float32),
                   action_wrist=aw.astype(np.float32), contact=np.zeros((T, len(link_names)), bool), extra=extra,
                   extra_static={"camera_intrinsics": capture.rig.intrinsics,
                                 "camera_extrinsics": capture.rig.extrinsics})
