"""The environment protocol and its typed data: actions, observations, state, static spec.

An environment holds B scenes advanced together (one batched MPM solver for the plasticine task,
B SAPIEN scenes, one per scene). Every array carries the scene axis B first.

    env = make_env(config)                   # crosshand.sim.envs.make_env (plasticine | push)
    obs = env.reset(seed)                    # Observation, B scenes (seed int: scene b gets seed + b)
    obs = env.step(Action(qpos=[B, dof], wrist=[B, 7]))   # one control step (spec.dt seconds)
    state = env.get_state(); ...; env.set_state(state)     # exact enough to replay
    names = env.primitive_names()                          # e.g. FingersPinch, PalmPress, ThumbPinch
    p = env.sample_primitive("PalmPress", rng)             # [B] parameter dicts inside the bounds
    seq = env.primitive_actions("PalmPress", p, n_steps)   # ActionSequence [T, B, ...]

Observations are in the particle representation of the paper:
  hand_particles    [B, Ne, 3]  FK of the MEASURED joint state and wrist pose (crosshand.robots.kinematics),
                                link of particle i: spec.hand_link_ids[i] (into spec.link_names)
  object_particles  [B, No, 3]  plasticine: a fixed subset of MPM particles chosen once per reset by
                                farthest point sampling (the same material points every frame);
                                box: fixed points on the box surface moved with its pose
  qpos, qvel        [B, dof]    measured actuated joints, order spec.joint_names
  wrist_pose        [B, 7]      measured wrist pose, xyz [m] + quaternion wxyz
  contact           [B, L]      per link (spec.link_names): touching the object at the end of the
                                control step. Plasticine: a particle within the contact distance
                                (dx / 2) of the link's collider surface, or the material's reaction
                                on the link above coupling.contact_force (0.05 N)
                                (crosshand.sim.coupling.contact); push: PhysX reports a link-box
                                contact with a non-zero impulse

An action is one control step's PD target: joint targets [B, dof] (clipped to the hand's effective
limits) and the wrist target pose [B, 7]. Within the control step the env ramps the drive targets
linearly from the previous action to this one over its physics steps (config
`interpolate_targets`), so a primitive's trajectory moves the hand smoothly.
"""
from __future__ import annotations

import abc
import os
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.sim.coupling.state import CouplingState

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand
    from crosshand.robots.sapien_hand import ArticulationState
    from crosshand.sim.mpm.state import MPMState

ENV_STATE_VERSION = 1


def _f32(a: Any, shape: tuple, what: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float32)
    if arr.shape != shape:
        raise ConfigError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what}: NaN or inf in {what}")
    return arr


@dataclass
class Action:
    """One control step for B scenes: joint PD targets and the wrist target pose."""

    qpos: np.ndarray   # [B, dof] joint targets (rad or m), order EnvSpec.joint_names
    wrist: np.ndarray  # [B, 7] wrist target, xyz [m] + quaternion wxyz, world frame

    def checked(self, batch: int, dof: int) -> "Action":
        """A float32 copy with the shapes and values checked (ConfigError naming the field)."""
        q = np.asarray(self.qpos, np.float64)
        w = np.asarray(self.wrist, np.float64)
        if q.ndim == 1 and batch == 1:
            q = q[None]
        if w.ndim == 1 and batch == 1:
            w = w[None]
        q = _f32(q, (batch, dof), "Action.qpos")
        w = _f32(w, (batch, 7), "Action.wrist")
        n = np.linalg.norm(w[:, 3:], axis=1)
        if np.any(n < 1e-6):
            raise ConfigError(f"Action.wrist: zero quaternion in scene {int(np.argmin(n))}")
        w = w.copy()
        w[:, 3:] /= n[:, None]
        return Action(q, w)

    def scene(self, b: int) -> "Action":
        return Action(np.asarray(self.qpos)[b:b + 1], np.asarray(self.wrist)[b:b + 1])


@dataclass
class ActionSequence:
    """T control steps for B scenes (what a primitive produces)."""

    qpos: np.ndarray   # [T, B, dof]
    wrist: np.ndarray  # [T, B, 7]

    def __len__(self) -> int:
        return int(np.shape(self.qpos)[0])

    def __getitem__(self, t: int) -> Action:
        return Action(np.asarray(self.qpos)[t], np.asarray(self.wrist)[t])

    def scene(self, b: int) -> "ActionSequence":
        return ActionSequence(np.asarray(self.qpos)[:, b:b + 1], np.asarray(self.wrist)[:, b:b + 1])

    @staticmethod
    def concatenate(parts: Sequence["ActionSequence"]) -> "ActionSequence":
        return ActionSequence(np.concatenate([p.qpos for p in parts]), np.concatenate([p.wrist for p in parts]))


@dataclass
class Observation:
    """What the env shows after reset / a step (see the module doc for every field)."""

    hand_particles: np.ndarray    # [B, Ne, 3] float32, m
    object_particles: np.ndarray  # [B, No, 3] float32, m
    qpos: np.ndarray              # [B, dof] float32
    qvel: np.ndarray              # [B, dof] float32
    wrist_pose: np.ndarray        # [B, 7] float32, xyz + wxyz
    contact: np.ndarray           # [B, L] bool
    time: float = 0.0             # simulated time since reset [s]
    step: int = 0                 # control steps since reset

    @property
    def batch(self) -> int:
        return int(self.qpos.shape[0])

    def scene(self, b: int) -> "Observation":
        """Scene b alone (B = 1)."""
        kw = {f.name: (getattr(self, f.name)[b:b + 1] if isinstance(getattr(self, f.name), np.ndarray)
                       else getattr(self, f.name)) for f in fields(self)}
        return Observation(**kw)


@dataclass
class EnvSpec:
    """Static description of an env: what the h5 writer and the learners need besides the frames."""

    task: str                       # "plasticine" | "push"
    embodiment: str                 # hand uid
    batch: int                      # B
    dt: float                       # control step = frame interval [s]
    physics_dt: float               # SAPIEN step = coupling interval [s]
    link_names: list[str]           # hand links; contact columns and hand_link_ids index this list
    joint_names: list[str]          # actuated joints, order of qpos and Action.qpos
    hand_link_ids: np.ndarray       # [Ne] int32
    n_object_particles: int         # No
    has_correspondence: bool = True  # object particle i is the same material point in every frame

    @property
    def n_hand_particles(self) -> int:
        return int(len(self.hand_link_ids))

    @property
    def dof(self) -> int:
        return len(self.joint_names)


@dataclass
class RigidBodyState:
    """Poses and velocities of one rigid body in B scenes (the box of the push task)."""

    pose: np.ndarray              # [B, 7] xyz + wxyz
    linear_velocity: np.ndarray   # [B, 3] m/s (centre of mass)
    angular_velocity: np.ndarray  # [B, 3] rad/s


@dataclass
class EnvState:
    """Everything that changes in an env, typed. set_state(get_state()) then the same actions gives
    the same observations (to float32 / PhysX solver tolerance)."""

    task: str
    step: int                                   # control steps since reset
    time: float                                 # s since reset
    articulation: list["ArticulationState"]     # per scene: wrist + joints, positions, velocities, drive targets
    target_qpos: np.ndarray                     # [B, dof] the last action's joint targets (ramp start)
    target_wrist: np.ndarray                    # [B, 7] the last action's wrist target (ramp start)
    contact: np.ndarray                         # [B, L] bool, contact flags of the last observation
    object_points: np.ndarray                   # plasticine: [B, No] int64 MPM particle indices (FPS
                                                # subset); push: [No, 3] float32 box-frame surface points
    mpm: Optional["MPMState"] = None            # plasticine
    coupling: Optional[CouplingState] = None    # plasticine
    params: dict[str, np.ndarray] = field(default_factory=dict)  # solver parameters "<inst>.<param>" and the
                                                # env's own "env.<name>" (HandEnv.env_params) -> [B] / [B, k]
    box: Optional[RigidBodyState] = None        # push
    seeds: Optional[np.ndarray] = None          # [B] int64 seeds of the last reset

    @property
    def batch(self) -> int:
        return len(self.articulation)

    # ---- npz round trip -------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """One npz (numpy arrays only, no pickle), written atomically."""
        arrays: dict[str, np.ndarray] = {
            "version": np.int64(ENV_STATE_VERSION), "task": np.array(self.task), "step": np.int64(self.step),
            "time": np.float64(self.time), "contact": self.contact, "object_points": self.object_points,
            "target_qpos": self.target_qpos, "target_wrist": self.target_wrist, "n_scenes": np.int64(self.batch)}
        if self.seeds is not None:
            arrays["seeds"] = np.asarray(self.seeds, np.int64)
        for b, a in enumerate(self.articulation):
            for k, v in a.to_arrays().items():
                arrays[f"articulation/{b}/{k}"] = np.asarray(v)
        if self.mpm is not None:
            for f in fields(self.mpm):
                arrays[f"mpm/{f.name}"] = np.asarray(getattr(self.mpm, f.name))
        if self.coupling is not None:
            for f in fields(self.coupling):
                arrays[f"coupling/{f.name}"] = np.asarray(getattr(self.coupling, f.name))
        if self.box is not None:
            for f in fields(self.box):
                arrays[f"box/{f.name}"] = getattr(self.box, f.name)
        for k, v in self.params.items():
            arrays[f"params/{k}"] = np.asarray(v)
        from crosshand.core.atomic import atomic_path

        p = Path(path)
        with atomic_path(p) as tmp:  # a kill leaves the old file (or none) and a recognisable temp file
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        return p

    @staticmethod
    def load(path: str | os.PathLike) -> "EnvState":
        from crosshand.robots.sapien_hand import ArticulationState
        from crosshand.sim.mpm.state import MPMState

        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise SchemaError(f"env state file not found: {p}") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise SchemaError(f"{p}: not a readable env state npz ({e})") from None
        version = int(d["version"]) if "version" in d else None
        if version != ENV_STATE_VERSION:
            raise SchemaError(f"{p}: env state version {version}, this code reads {ENV_STATE_VERSION}")

        def group(prefix: str) -> dict[str, np.ndarray]:
            return {k[len(prefix):]: v for k, v in d.items() if k.startswith(prefix)}

        try:
            arts = [ArticulationState.from_arrays(group(f"articulation/{b}/")) for b in range(int(d["n_scenes"]))]
            mpm = group("mpm/")
            coup = group("coupling/")
            box = group("box/")
            return EnvState(
                task=str(d["task"]), step=int(d["step"]), time=float(d["time"]), articulation=arts,
                target_qpos=d["target_qpos"], target_wrist=d["target_wrist"],
                contact=d["contact"].astype(bool), object_points=d["object_points"],
                mpm=MPMState(**{k: (float(v) if k == "time" else int(v) if k == "substep" else v)
                                for k, v in mpm.items()}) if mpm else None,
                coupling=CouplingState(coup["force"], coup["torque"], coup["contact"].astype(bool),
                                       coup.get("gap")) if coup else None,
                params=group("params/"),
                box=RigidBodyState(**box) if box else None,
                seeds=d.get("seeds"))
        except KeyError as e:
            raise SchemaError(f"{p}: env state lacks {e}") from None


class Env(abc.ABC):
    """B scenes of one task with one hand. Subclasses: crosshand.sim.envs.plasticine.PlasticineEnv,
    crosshand.sim.envs.push.PushEnv (both built on crosshand.sim.envs.hand_env.HandEnv)."""

    spec: EnvSpec
    hand: "Hand"

    @abc.abstractmethod
    def reset(self, seed: int | Sequence[int] | None = None) -> Observation:
        """New episode in every scene; seed int -> scene b uses seed + b (so scene b of a B-scene env
        equals a 1-scene env reset with seed + b); a sequence gives one seed per scene."""

    @abc.abstractmethod
    def step(self, action: Action) -> Observation:
        """Advance one control step (spec.dt) toward the action's targets."""

    @abc.abstractmethod
    def observe(self) -> Observation:
        """The current observation (what the last reset/step returned)."""

    @abc.abstractmethod
    def get_state(self) -> EnvState: ...

    @abc.abstractmethod
    def set_state(self, state: EnvState) -> None: ...

    # ---- primitive level (the generator and the planners use these) -----------------------------
    @abc.abstractmethod
    def primitive_names(self) -> list[str]:
        """Primitives of this task that the hand supports."""

    @abc.abstractmethod
    def sample_primitive(self, name: str, rng: np.random.Generator) -> list[dict[str, float]]:
        """One parameter dict per scene, uniform inside the primitive's bounds."""

    @abc.abstractmethod
    def primitive_actions(self, name: str, params: Sequence[dict[str, float]], n_steps: int) -> ActionSequence:
        """The actions [n_steps, B, ...] that execute the primitive from the current state. Pure: it
        reads the current targets and never changes the env's state."""

    def rollout(self, actions: ActionSequence) -> list[Observation]:
        """Step through a sequence; the observations after each step ([T])."""
        return [self.step(actions[t]) for t in range(len(actions))]

    def close(self) -> None:
        """Free what the env holds (SAPIEN scenes, the solver's compiled engine goes back to its pool)."""
