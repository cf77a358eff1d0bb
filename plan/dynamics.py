"""Dynamics for planning: (state, S commanded hand motions) -> predicted object particles [S, No, 3].

    Dynamics protocol:  dynamics(state: PlanState, motion: HandMotion) -> torch.Tensor [S, No, 3]

`WorldModelDynamics` rolls a learned particle world model out under the motions' FK displacement
fields (all S samples as one batch of S scenes per model step); `SimulatorDynamics` executes the
motions in the project's simulator from the observed env state (the oracle baseline), `env.batch`
samples at a time. Both return the object particles after the motion's last control step.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Optional, Protocol, runtime_checkable

import numpy as np
import torch

from crosshand.core.errors import ConfigError

if TYPE_CHECKING:
    from crosshand.learn.model.particle_model import ParticleWorldModel
    from crosshand.plan.motion import HandMotion


@dataclass
class PlanState:
    """What a replan starts from."""

    object_particles: np.ndarray         # [No, 3] m
    qpos: np.ndarray                     # [dof] joint state (or the last joint targets)
    wrist: np.ndarray                    # [4, 4] or [7] wrist pose the next primitive starts from
    env_state: Optional[Any] = None      # sim.envs EnvState of one scene (SimulatorDynamics needs it)
    object_history: Optional[np.ndarray] = None  # [No, k, 3] m: the last k observed object displacements,
                                                 # newest first (models with history; zeros when None)

    @staticmethod
    def from_env(env: Any, scene: int = 0) -> "PlanState":
        """Scene `scene` of a sim env: observed object particles, the last joint / wrist targets
        (where the env's next primitive starts, as env.primitive_actions does) and its state."""
        obs = env.observe()
        st = env.get_state()
        return PlanState(object_particles=np.asarray(obs.object_particles[scene], np.float64),
                         qpos=np.asarray(st.target_qpos[scene], np.float64),
                         wrist=np.asarray(st.target_wrist[scene], np.float64),
                         env_state=scene_state(st, scene) if st.batch > 1 else st)


@runtime_checkable
class Dynamics(Protocol):
    def __call__(self, state: PlanState, motion: "HandMotion") -> torch.Tensor: ...


class WorldModelDynamics:
    """A ParticleWorldModel as dynamics (a checkpoint: `from_checkpoint`).

    The S samples become S scenes of one ParticleBatch per model step: the observed object copied S
    times, each sample's hand particles Phi(q_0) and displacement fields a_t (motion.py); clusters
    of the hierarchical stage are chosen once on the observed object and shared (every sample
    starts from the same object). `chunk` samples per batch bound the memory.

    Hand particles that stay away from the object are left out of the graph (`prune_margin`): a
    hand particle acts only through hand -> object relations, which exist where its next position
    is within radius_hand of an object particle. Kept: the particles of a sample that come within
    radius_hand + prune_margin of the observed object's bounding box at some step of the motion,
    so the prediction is unchanged while the object moves less than prune_margin (most of a
    hand's 600 particles are its back and far fingers; None keeps every particle).

    `hand_points` > 0 keeps that many of the hand's particles, chosen by farthest point sampling on
    the motion's first frame and the same ones in every frame, as a model trained on episodes
    reduced that way saw them (learn/sweep/reduce.py keep_hand_points; a sweep's `hand_points`).
    The model sums messages over its relations, so a hand ten times denser than in training pushes
    harder than any hand it learned from; 0 keeps every particle. `from_checkpoint` takes the count
    the checkpoint recorded at training time (its dataset's `hand_points`; checkpoint_hand_points)."""

    def __init__(self, model: "ParticleWorldModel", device: str | torch.device = "cpu", chunk: int = 300,
                 prune_margin: Optional[float] = 0.03, hand_points: int = 0):
        if hand_points < 0:
            raise ConfigError(f"hand_points must be >= 0 (0: every hand particle), got {hand_points}")
        self.model = model.to(device).eval()
        self.device = torch.device(device)
        self.chunk = int(chunk)
        self.prune_margin = prune_margin
        self.hand_points = int(hand_points)

    @staticmethod
    def from_checkpoint(path: str, device: str = "cpu", chunk: int = 300,
                        prune_margin: Optional[float] = 0.03, hand_points: Optional[int] = None) -> "WorldModelDynamics":
        """The checkpoint's model with the hand particles it was trained on: `hand_points` None takes
        the checkpoint's record (0 for a checkpoint older than the record); a value is checked
        against the record (checkpoint_hand_points)."""
        from crosshand.learn.checkpoint import load_world_model, read_checkpoint

        payload = read_checkpoint(path)
        n = checkpoint_hand_points(payload, hand_points, str(path))
        return WorldModelDynamics(load_world_model(path, device, payload), device, chunk, prune_margin, n)

    def reduced_hand(self, hand: torch.Tensor) -> torch.Tensor:
        """Hand particles [S, N + 1, Ne, 3] -> [S, N + 1, hand_points, 3] (class doc). Every sample
        starts from the same joints and wrist, so one FPS of sample 0's first frame serves all."""
        if not self.hand_points or hand.shape[2] <= self.hand_points:
            return hand
        from crosshand.learn.sweep.reduce import hand_point_indices

        keep = hand_point_indices(hand[0, 0].cpu().numpy(), self.hand_points)
        return hand[:, :, torch.as_tensor(keep, device=hand.device)]

    def kept_hand_particles(self, obj: torch.Tensor, hand: torch.Tensor) -> torch.Tensor:
        """[S, Ne] bool: the hand particles that can touch the object during the motion (class doc)."""
        if self.prune_margin is None:
            return torch.ones(hand.shape[0], hand.shape[2], dtype=torch.bool, device=hand.device)
        grow = self.model.cfg.radius_hand + float(self.prune_margin)
        lo, hi = obj.min(0).values - grow, obj.max(0).values + grow
        near = ((hand >= lo) & (hand <= hi)).all(-1).any(1)  # [S, Ne]
        near[:, 0] |= ~near.any(1)  # a sample far from everything keeps one particle (no relation)
        return near

    @torch.no_grad()
    def __call__(self, state: PlanState, motion: "HandMotion") -> torch.Tensor:
        from crosshand.learn.model.batch import ParticleBatch
        from crosshand.learn.model.clusters import clusters_torch

        if motion.hand_particles is None:
            raise ValueError("WorldModelDynamics needs motion.hand_particles (ActionSpace.particles)")
        cfg = self.model.cfg
        obj = torch.as_tensor(np.asarray(state.object_particles), dtype=torch.float32, device=self.device)
        No = obj.shape[0]
        hist = None
        if cfg.history:
            hist = torch.zeros(No, cfg.history, 3, device=self.device)
            if state.object_history is not None:
                h = torch.as_tensor(np.asarray(state.object_history), dtype=torch.float32, device=self.device)
                hist[:, :min(cfg.history, h.shape[1])] = h[:, :cfg.history]
        hand_all = self.reduced_hand(motion.hand_particles.to(self.device, torch.float32))  # [S, N + 1, Ne, 3]
        if self.prune_margin is None:  # the model's own batched candidate rollout
            return torch.cat([self.model.rollout_samples(obj, hand_all[s0, 0], _steps(hand_all[s0:s0 + self.chunk]),
                                                         hist)[:, -1]
                              for s0 in range(0, motion.samples, self.chunk)])
        one = torch.zeros(No, dtype=torch.long, device=self.device)
        cluster = clusters_torch(obj, one, 1, cfg.n_clusters) if cfg.hierarchical else None
        out = []
        for s0 in range(0, motion.samples, self.chunk):
            hand = hand_all[s0:s0 + self.chunk]
            S, N1 = hand.shape[:2]
            keep = self.kept_hand_particles(obj, hand)  # [S, Ne]
            # The ragged selection is the one host sync of a chunk (the kept count); the model steps
            # after it stay on the device (output_size: repeat_interleave needs no second sync)
            Ne = hand.shape[2]
            flat = keep.flatten().nonzero().squeeze(1)  # [K] kept (sample, particle) pairs, sample-major
            K = int(flat.shape[0])
            disps = _steps(hand).permute(1, 0, 2, 3).reshape(N1 - 1, S * Ne, 3)[:, flat]  # [N, K, 3]
            # the S samples as S scenes of different hand-particle counts (ParticleBatch is ragged)
            b = ParticleBatch(
                obj_pos=obj.repeat(S, 1), obj_batch=torch.arange(S, device=self.device).repeat_interleave(No),
                hand_pos=hand[:, 0].reshape(S * Ne, 3)[flat], hand_disp=torch.zeros(K, 3, device=self.device),
                hand_batch=torch.arange(S, device=self.device).repeat_interleave(keep.sum(1), output_size=K),
                num_graphs=S,
                obj_hist=None if hist is None else hist.repeat(S, 1, 1),
                obj_cluster=None if cluster is None else cluster.repeat(S))
            pred = self.model.rollout(b, disps)  # [N, S No, 3]
            out.append(pred[-1].reshape(S, No, 3))
        return torch.cat(out)


def checkpoint_hand_points(payload: dict, configured: Optional[int] = None, source: str = "checkpoint") -> int:
    """The hand particles to keep when planning with a checkpoint (its payload): the count its training
    recorded (dataset["hand_points"], 0: every particle), which a configured value must equal, or,
    for a checkpoint written before the record existed, the configured value (None: 0)."""
    recorded = (payload.get("dataset") or {}).get("hand_points")
    if recorded is None:
        return int(configured or 0)
    recorded = int(recorded)
    if configured is not None and int(configured) != recorded:
        said = f"{recorded} of each hand's particles" if recorded else "every hand particle (no reduction)"
        raise ConfigError(f"hand_points={configured} but {source} was trained on {said} (its recorded "
                          f"hand_points={recorded}): leave hand_points out of the plan config (the checkpoint's "
                          f"value is used) or set it to {recorded}")
    return recorded


def _steps(hand: torch.Tensor) -> torch.Tensor:
    """Hand particles [S, N + 1, Ne, 3] -> displacement fields a_t [S, N, Ne, 3]."""
    return hand[:, 1:] - hand[:, :-1]


def scene_state(state: Any, b: int) -> Any:
    """Scene b of an EnvState as a 1-scene state."""
    return tile_state(state, b, 1)


def tile_state(state: Any, b: int, n: int) -> Any:
    """An EnvState of n copies of scene b (every per-scene array repeated along its scene axis)."""
    import dataclasses

    B = state.batch

    def rep(a: Any) -> Any:
        a = np.asarray(a)
        return np.repeat(a[b:b + 1], n, axis=0) if a.ndim >= 1 and a.shape[0] == B else a.copy()

    def rep_fields(obj: Any) -> Any:
        if obj is None:
            return None
        kw = {f.name: (rep(getattr(obj, f.name)) if isinstance(getattr(obj, f.name), np.ndarray) else getattr(obj, f.name))
              for f in dataclasses.fields(obj)}
        return type(obj)(**kw)

    obj_pts = np.asarray(state.object_points)
    return dataclasses.replace(
        state, articulation=[state.articulation[b]] * n, target_qpos=rep(state.target_qpos),
        target_wrist=rep(state.target_wrist), contact=rep(state.contact),
        object_points=rep(obj_pts) if state.mpm is not None else obj_pts.copy(),
        mpm=rep_fields(state.mpm), coupling=rep_fields(state.coupling),
        params={k: rep(v) for k, v in state.params.items()}, box=rep_fields(state.box),
        seeds=None if state.seeds is None else rep(state.seeds))


class SimulatorDynamics:
    """The simulator as dynamics (oracle): each sample's actions executed from `state.env_state` in
    a sim env of `env.batch` scenes (its scenes all reset to the observed scene, then stepped with
    one sample each). Slow on a CPU (an MPM step per control step); exact by definition."""

    def __init__(self, env: Any, on_chunk: Optional[Any] = None):
        self.env = env
        self.on_chunk = on_chunk

    def __call__(self, state: PlanState, motion: "HandMotion") -> torch.Tensor:
        from crosshand.sim.envs.base import Action

        if state.env_state is None:
            raise ConfigError("SimulatorDynamics needs PlanState.env_state (PlanState.from_env)")
        if state.env_state.batch != 1:
            raise ConfigError(f"SimulatorDynamics: the plan state holds {state.env_state.batch} scenes, expected 1")
        B = self.env.B
        wrist7 = motion.wrist_poses()  # [S, N + 1, 7]
        tiled = tile_state(state.env_state, 0, B)
        out = []
        for s0 in range(0, motion.samples, B):
            idx = np.arange(s0, min(s0 + B, motion.samples))
            rows = np.concatenate([idx, np.full(B - len(idx), idx[-1])])  # pad the last chunk
            self.env.set_state(tiled)
            obs = None
            for t in range(1, motion.n_steps + 1):
                obs = self.env.step(Action(motion.q[rows, t], wrist7[rows, t]))
            out.append(np.asarray(obs.object_particles)[:len(idx)])
            if self.on_chunk is not None:
                self.on_chunk(len(idx))
        return torch.as_tensor(np.concatenate(out), dtype=torch.float32)
