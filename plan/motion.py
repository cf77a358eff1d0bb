"""Sequences of motion primitives as a search space, and the hand motion they command.

A plan of horizon H is H primitives, each a choice k (index into `names`) and a parameter vector.
The search works in the unit cube: u in [0, 1]^P per step, mapped affinely onto the chosen
primitive's bounds, p = low + u (high - low) (Push's n_fingers rounded to an integer). Any u the
optimiser proposes is clipped to [0, 1] first, so every decoded parameter lies inside its bounds,
and every joint value of a primitive trajectory is a convex combination of values inside the
joint limits (robots/primitives.py): bounds and limits hold by construction, not by rejection.

Commanded motion. Primitive h runs `steps` control steps from the wrist where step h - 1 left it;
with `return_steps` > 0 it is followed by that many steps back along its own path (the primitive's
trajectory sampled from s = 1 down to s = 0), so every primitive of a plan starts from the same
pose and presses or pinches do not pile up. With `settle_steps` > 0 the hand is then held at the
last targets for that many steps: the drives lag a fast return (the XHand's wrist ended 56 mm behind
a 3-step return from a 45-degree yaw press, 2.4 mm behind the 10-step press itself) and a hand still
catching up moves the dough after the primitive has "ended" (docs/results.md, Table I, session 13).
The motion of S samples is

    q      [S, N + 1, dof]      row 0: the current joint state, rows 1..N: the N = H (steps +
    wrist  [S, N + 1, 4, 4]     return_steps + settle_steps) joint / wrist targets the env executes

and the particle action of step t is the paper's displacement field through the hand's FK:
    a_t = Phi(q_{t+1}, W_{t+1}) - Phi(q_t, W_t)        ([S, N, Ne, 3], `HandMotion.displacements`)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError

if TYPE_CHECKING:
    import torch

    from crosshand.robots.hand import Hand
    from crosshand.robots.primitives import Primitive

TASK_PRIMITIVES = {"plasticine": ("FingersPinch", "PalmPress", "ThumbPinch"), "push": ("Push",)}


@dataclass
class HandMotion:
    """S commanded hand motions of N control steps (see the module doc for the layout)."""

    q: np.ndarray                          # [S, N + 1, dof]
    wrist: np.ndarray                      # [S, N + 1, 4, 4] world frame
    choice: np.ndarray                     # [S, H] primitive index per plan step (into names)
    params: np.ndarray                     # [S, H, P] parameters in their bounds (padded with 0)
    names: tuple[str, ...]                 # the primitives the indices refer to
    steps_per_primitive: int               # control steps per plan step (steps + return_steps + settle_steps)
    hand_particles: Optional["torch.Tensor"] = None  # [S, N + 1, Ne, 3], filled by ActionSpace.particles

    @property
    def samples(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_steps(self) -> int:
        """N, the control steps (actions) of each motion."""
        return int(self.q.shape[1]) - 1

    def displacements(self) -> "torch.Tensor":
        """a_t = Phi(q_{t+1}) - Phi(q_t): [S, N, Ne, 3]."""
        if self.hand_particles is None:
            raise ValueError("HandMotion.hand_particles is not computed: call ActionSpace.particles(motion) first")
        return self.hand_particles[:, 1:] - self.hand_particles[:, :-1]

    def wrist_poses(self) -> np.ndarray:
        """[S, N + 1, 7] xyz + quaternion wxyz (the env's Action.wrist layout)."""
        from crosshand.core.frames import matrix_to_pose

        pos, quat = matrix_to_pose(self.wrist.reshape(-1, 4, 4))
        return np.concatenate([pos, quat], 1).reshape(self.wrist.shape[:2] + (7,))

    def primitives(self, s: int) -> list[tuple[str, dict[str, float]]]:
        """Sample s as [(primitive name, {parameter: value})] per plan step."""
        from crosshand.robots.description import PRIMITIVE_PARAMS

        out = []
        for h in range(self.choice.shape[1]):
            name = self.names[int(self.choice[s, h])]
            out.append((name, {k: float(v) for k, v in zip(PRIMITIVE_PARAMS[name], self.params[s, h])}))
        return out

    def prefix(self, n_primitives: int) -> "HandMotion":
        """The first n plan steps of every sample (what a replan executes before the next one)."""
        n = int(n_primitives)
        if not 1 <= n <= self.choice.shape[1]:
            raise ValueError(f"HandMotion.prefix: 1 <= n <= {self.choice.shape[1]} plan steps, got {n}")
        T1 = n * self.steps_per_primitive + 1
        hp = None if self.hand_particles is None else self.hand_particles[:, :T1]
        return HandMotion(self.q[:, :T1], self.wrist[:, :T1], self.choice[:, :n], self.params[:, :n], self.names,
                          self.steps_per_primitive, hp)

    def select(self, idx: Sequence[int] | np.ndarray) -> "HandMotion":
        idx = np.asarray(idx)
        hp = None if self.hand_particles is None else self.hand_particles[idx]
        return HandMotion(self.q[idx], self.wrist[idx], self.choice[idx], self.params[idx], self.names,
                          self.steps_per_primitive, hp)


def wrist_matrix(wrist: np.ndarray) -> np.ndarray:
    """A wrist pose as [4, 4] (given as [4, 4], or [7] xyz + quaternion wxyz)."""
    from crosshand.core.frames import pose_to_matrix

    W = np.asarray(wrist, np.float64)
    return pose_to_matrix(W[:3], W[3:]) if W.shape == (7,) else W


@dataclass
class ActionSpaceConfig:
    primitives: list[str] = field(default_factory=list)  # empty: the task's primitives the hand has
    horizon: int = 1                # H primitives per plan
    steps: int = 10                 # control steps of one primitive
    return_steps: int = 0           # steps back along the primitive's path after it (0: stay)
    settle_steps: int = 0           # steps holding the last targets after that, for the drives to catch up

    def validate(self) -> None:
        if self.horizon < 1 or self.steps < 2 or self.return_steps < 0 or self.settle_steps < 0:
            raise ConfigError(f"action space: horizon >= 1, steps >= 2, return_steps >= 0 and settle_steps >= 0 "
                              f"needed, got {self.horizon}, {self.steps}, {self.return_steps}, {self.settle_steps}")


class ActionSpace:
    """The primitives of one hand and task as a search space over H plan steps (module doc)."""

    def __init__(self, hand: "Hand", task: str, config: ActionSpaceConfig, device: str = "cpu"):
        config.validate()
        if task not in TASK_PRIMITIVES:
            raise ConfigError(f"action space: unknown task {task!r}; known: {', '.join(TASK_PRIMITIVES)}")
        prims = hand.primitives()
        wanted = list(config.primitives) or [n for n in TASK_PRIMITIVES[task] if n in prims]
        missing = [n for n in wanted if n not in prims or n not in TASK_PRIMITIVES[task]]
        if missing or not wanted:
            raise ConfigError(f"action space: primitives {missing or '(none)'} not available for hand {hand.uid} in "
                              f"task {task}; available: {[n for n in TASK_PRIMITIVES[task] if n in prims]}")
        self.hand, self.task, self.config = hand, task, config
        self.names: tuple[str, ...] = tuple(wanted)
        self.prims: list["Primitive"] = [prims[n] for n in self.names]
        self.param_dim = max(p.dim for p in self.prims)
        self.horizon = config.horizon
        # [K, P] bounds per primitive, padded with a zero-width range (its u has no effect)
        self.low = np.zeros((len(self.prims), self.param_dim))
        self.high = np.zeros((len(self.prims), self.param_dim))
        self.active = np.zeros((len(self.prims), self.param_dim), bool)
        for k, p in enumerate(self.prims):
            self.low[k, :p.dim], self.high[k, :p.dim], self.active[k, :p.dim] = p.low, p.high, True
        self.device = device
        self._kin = None

    @property
    def steps_per_primitive(self) -> int:
        return self.config.steps + self.config.return_steps + self.config.settle_steps

    @property
    def n_steps(self) -> int:
        return self.horizon * self.steps_per_primitive

    def kinematics(self):
        if self._kin is None:
            self._kin = self.hand.kinematics(self.device)
        return self._kin

    # ---- unit cube <-> parameters ----------------------------------------------------------------
    def to_params(self, choice: np.ndarray, u: np.ndarray) -> np.ndarray:
        """choice [S, H] int, u [S, H, P] -> parameters [S, H, P] inside the chosen bounds."""
        choice = np.asarray(choice, np.int64)
        u = np.clip(np.asarray(u, np.float64), 0.0, 1.0)
        lo, hi = self.low[choice], self.high[choice]
        p = lo + u * (hi - lo)
        for k, prim in enumerate(self.prims):
            if prim.name == "Push":  # integer finger counts: round inside [ceil(lo), floor(hi)]
                j = prim.param_names.index("n_fingers")
                m = choice == k
                p[..., j][m] = np.clip(np.rint(p[..., j][m]), np.ceil(prim.low[j]), np.floor(prim.high[j]))
        return p

    def to_unit(self, choice: np.ndarray, params: np.ndarray) -> np.ndarray:
        """The inverse map (zero-width bounds give u = 0.5)."""
        lo, hi = self.low[np.asarray(choice)], self.high[np.asarray(choice)]
        span = hi - lo
        return np.where(span > 0, (np.asarray(params) - lo) / np.where(span > 0, span, 1.0), 0.5)

    # ---- the commanded motion -------------------------------------------------------------------
    def motion(self, choice: np.ndarray, u: np.ndarray, q_now: np.ndarray, wrist_now: np.ndarray) -> HandMotion:
        """S plans -> HandMotion from the current joints q_now [dof] and wrist pose wrist_now
        ([4, 4] or [7] xyz + wxyz), where each primitive starts from the wrist the last one left."""
        choice = np.asarray(choice, np.int64)
        S, H = choice.shape
        if H != self.horizon:
            raise ValueError(f"plans have {H} steps, the action space's horizon is {self.horizon}")
        params = self.to_params(choice, u)
        W_now = wrist_matrix(wrist_now)
        T, R, K = self.config.steps, self.config.return_steps, self.config.settle_steps
        n = T + R + K
        q = np.zeros((S, 1 + H * n, self.hand.dof))
        W = np.zeros((S, 1 + H * n, 4, 4))
        q[:, 0] = np.asarray(q_now, np.float64)
        W[:, 0] = W_now
        start = np.broadcast_to(W_now, (S, 4, 4)).copy()  # each sample's wrist where its next primitive starts
        for h in range(H):
            rows = slice(1 + h * n, 1 + (h + 1) * n)
            for k, prim in enumerate(self.prims):
                m = np.nonzero(choice[:, h] == k)[0]
                if len(m) == 0:
                    continue
                tr = prim.trajectory(params[m, h, :prim.dim], T, start_wrist=start[m])  # [m, T, ...]
                qk, Wk = tr.q, tr.wrist
                if R > 0:  # back along the path: s = (R-1)/R ... 0 of a trajectory of R + 1 samples
                    back = prim.trajectory(params[m, h, :prim.dim], R + 1, start_wrist=start[m])
                    qk = np.concatenate([qk, back.q[:, -2::-1]], 1)
                    Wk = np.concatenate([Wk, back.wrist[:, -2::-1]], 1)
                if K > 0:  # held at the last targets while the drives catch up
                    qk = np.concatenate([qk, np.repeat(qk[:, -1:], K, 1)], 1)
                    Wk = np.concatenate([Wk, np.repeat(Wk[:, -1:], K, 1)], 1)
                q[m, rows] = qk
                W[m, rows] = Wk
            start = W[:, 1 + (h + 1) * n - 1].copy()
        return HandMotion(q=q, wrist=W, choice=choice, params=params, names=self.names,
                          steps_per_primitive=n)

    def still(self, q_now: np.ndarray, wrist_now: np.ndarray) -> HandMotion:
        """The plan of doing nothing (S = 1): the hand held at q_now / wrist_now for as many control
        steps as a plan has, so a prediction of it is the dynamics' own reference for "no action"."""
        W_now = wrist_matrix(wrist_now)
        N1 = 1 + self.n_steps
        q = np.broadcast_to(np.asarray(q_now, np.float64), (1, N1, self.hand.dof)).copy()
        W = np.broadcast_to(W_now, (1, N1, 4, 4)).copy()
        return HandMotion(q=q, wrist=W, choice=np.zeros((1, self.horizon), np.int64),
                          params=np.zeros((1, self.horizon, self.param_dim)), names=self.names,
                          steps_per_primitive=self.steps_per_primitive)

    def particles(self, motion: HandMotion, chunk: int = 4096) -> HandMotion:
        """Fill motion.hand_particles = Phi(q, W) [S, N + 1, Ne, 3] (float32, on self.device)."""
        import torch

        kin = self.kinematics()
        S, N1 = motion.q.shape[:2]
        q = torch.as_tensor(motion.q.reshape(S * N1, -1), dtype=kin.dtype, device=kin.device)
        W = torch.as_tensor(motion.wrist.reshape(S * N1, 4, 4), dtype=kin.dtype, device=kin.device)
        with torch.no_grad():
            X = torch.cat([kin.particles(q[i:i + chunk], W[i:i + chunk]) for i in range(0, S * N1, chunk)])
        motion.hand_particles = X.reshape(S, N1, X.shape[1], 3)
        return motion

    def uniform(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n random plans: choices uniform over the primitives, u uniform in the unit cube."""
        return (rng.integers(len(self.prims), size=(n, self.horizon)),
                rng.uniform(0.0, 1.0, size=(n, self.horizon, self.param_dim)))
