"""A small stand-in env implementing the crosshand.sim.envs protocol (sim/envs/base.py), for the generation
tests: milliseconds per step, no taichi or SAPIEN, deterministic per scene seed. Not a library
module on purpose (the library has the real envs).

The hand is a rigid cloud carried by the wrist; the object is a lattice "dough" on the table that
the hand flattens where it presses into it, by an amount set by the per-scene parameter
`plasticine.yield_stress` (so parameters drawn by the real profile change the data).

Section keys (envs.<task> in the generate config): n_object (No), dense (lattice points per
axis), sleep (s per step, for kill tests), fail_seeds (a batch holding one of these seeds raises a
SimulationError at step 2, as a blown-up solver does), nan_seeds (that scene's object turns NaN at
step 2).
"""
from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from crosshand.core.errors import ConfigError, SimulationError
from crosshand.sim.envs.base import ActionSequence, Env, EnvSpec, Observation

SECTION_KEYS = {"n_object": 24, "dense": 6, "sleep": 0.0, "fail_seeds": [], "nan_seeds": [], "preset": None}
PRIMS = {"Press": ("dx", "dz"), "Slide": ("dx", "dy")}
BOUNDS = {"dx": (-0.01, 0.01), "dy": (-0.01, 0.01), "dz": (-0.03, -0.01)}
N_HAND = 30


def check_section(task: str, hand: str, batch: int, section: dict) -> None:
    unknown = sorted(set(section) - set(SECTION_KEYS))
    if unknown:
        raise ConfigError(f"envs.{task}: unknown key(s) {unknown}; known: {sorted(SECTION_KEYS)}")


class _Solver:
    """Per-scene parameters with the solver's set_param / params interface."""

    def __init__(self, batch: int):
        self._p = {"plasticine.yield_stress": np.full(batch, 5e3), "floor.friction": np.full(batch, 0.5),
                   "gravity.direction": np.tile([0.0, 0.0, -1.0], (batch, 1))}

    def params(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self._p.items()}

    def set_param(self, name: str, values: Any) -> None:
        if name not in self._p:
            raise ConfigError(f"unknown parameter {name!r}; parameters: {sorted(self._p)}")
        self._p[name] = np.broadcast_to(np.asarray(values, np.float64), self._p[name].shape).copy()


class StandinEnv(Env):
    def __init__(self, task: str, hand: str, batch: int, section: dict):
        check_section(task, hand, batch, section)
        o = {**SECTION_KEYS, **section}
        self.o = o
        self.B = batch
        self.hand = SimpleNamespace(uid=hand)
        self.solver = _Solver(batch)
        self.spec = EnvSpec(task=task, embodiment=hand, batch=batch, dt=0.05, physics_dt=0.05,
                            link_names=["palm", "finger"], joint_names=["j0", "j1"],
                            hand_link_ids=(np.arange(N_HAND) % 2).astype(np.int32), n_object_particles=o["n_object"])
        g = np.linspace(-0.0125, 0.0125, o["dense"])
        self._lattice = np.stack(np.meshgrid(g, g, g + 0.0125 + 0.0025), -1).reshape(-1, 3)
        self._object_index = np.linspace(0, len(self._lattice) - 1, o["n_object"]).astype(int)  # spread, fixed
        self._hand_base = np.random.default_rng(123).uniform([-0.015, -0.015, 0.0], [0.015, 0.015, 0.01], (N_HAND, 3))

    # ---- protocol ----
    def reset(self, seed: int | Sequence[int] | None = None) -> Observation:
        seeds = [int(seed) + b for b in range(self.B)] if np.ndim(seed) == 0 else [int(s) for s in seed]
        self.seeds = seeds
        self.x = np.zeros((self.B, len(self._lattice), 3))
        self.wrist = np.zeros((self.B, 7))
        for b, s in enumerate(seeds):
            rng = np.random.default_rng(s)
            self.x[b] = self._lattice + [*rng.uniform(-0.01, 0.01, 2), 0.0]
            self.wrist[b] = [*self.x[b, :, :2].mean(0), 0.035, 1.0, 0.0, 0.0, 0.0]
        self.q = np.zeros((self.B, 2))
        self.steps = 0
        return self.observe()

    def step(self, action: Any) -> Observation:
        if self.o["sleep"]:
            time.sleep(self.o["sleep"])
        self.steps += 1
        if self.steps == 2 and any(s in self.o["fail_seeds"] for s in self.seeds):
            bad = next(b for b, s in enumerate(self.seeds) if s in self.o["fail_seeds"])
            raise SimulationError(f"scene {bad}: non-finite velocity v detected at substep 40")
        self.q = np.asarray(action.qpos, np.float64).copy()
        self.wrist = np.asarray(action.wrist, np.float64).copy()
        bottom = self.wrist[:, 2]  # the hand cloud's lowest point is at the wrist height
        soft = 5e3 / self.solver._p["plasticine.yield_stress"]  # softer dough flattens more
        for b in range(self.B):
            under = np.linalg.norm(self.x[b, :, :2] - self.wrist[b, :2], axis=1) < 0.015
            excess = np.clip(self.x[b, :, 2] - bottom[b], 0.0, None) * under
            self.x[b, :, 2] -= np.minimum(1.0, soft[b]) * excess
        obs = self.observe()
        if self.steps == 2:
            for b, s in enumerate(self.seeds):
                if s in self.o["nan_seeds"]:
                    obs.object_particles[b, 0, 0] = np.nan
        return obs

    def observe(self) -> Observation:
        hand = self._hand_base[None] + self.wrist[:, None, :3]
        contact = np.stack([self.x[:, :, 2].max(1) >= self.wrist[:, 2], np.zeros(self.B, bool)], 1)
        return Observation(hand_particles=hand.astype(np.float32),
                           object_particles=self.x[:, self._object_index].astype(np.float32),
                           qpos=self.q.astype(np.float32), qvel=np.zeros((self.B, 2), np.float32),
                           wrist_pose=self.wrist.astype(np.float32), contact=contact, time=self.steps * 0.05,
                           step=self.steps)

    def dough_particles(self, b: int) -> np.ndarray:
        return self.x[b].copy()

    def get_state(self) -> Any:
        raise NotImplementedError("the stand-in env keeps no typed state")

    def set_state(self, state: Any) -> None:
        raise NotImplementedError("the stand-in env keeps no typed state")

    # ---- primitives ----
    def primitive_names(self) -> list[str]:
        return list(PRIMS)

    def sample_primitive(self, name: str, rng: np.random.Generator) -> list[dict[str, float]]:
        return [{k: float(rng.uniform(*BOUNDS[k])) for k in PRIMS[name]} for _ in range(self.B)]

    def primitive_actions(self, name: str, params: Sequence[dict[str, float]], n_steps: int) -> ActionSequence:
        s = np.linspace(0.0, 1.0, n_steps)[:, None]
        q = np.zeros((n_steps, self.B, 2), np.float32)
        w = np.repeat(self.wrist[None], n_steps, 0)
        for b, p in enumerate(params):
            d = np.array([p.get("dx", 0.0), p.get("dy", 0.0), p.get("dz", 0.0)])
            w[:, b, :3] = self.wrist[b, :3] + s * d
            q[:, b] = s * [0.3, 0.1]
        return ActionSequence(q, w.astype(np.float32))


def make_standin_env(task: str, hand: str, batch: int, section: dict, arch: str = "cpu") -> StandinEnv:
    return StandinEnv(task, hand, batch, section)


def test_standin_env_follows_the_protocol():
    env = StandinEnv("plasticine", "toy", 2, {})
    obs = env.reset([1, 2])
    assert obs.object_particles.shape == (2, 24, 3) and obs.hand_particles.shape == (2, N_HAND, 3)
    rng = np.random.default_rng(0)
    p = env.sample_primitive("Press", rng)
    seq = env.primitive_actions("Press", p, 5)
    assert len(seq) == 5 and seq.qpos.shape == (5, 2, 2)
    z0 = obs.object_particles[..., 2].mean()
    for t in range(5):
        obs = env.step(seq[t])
    assert obs.object_particles[..., 2].mean() < z0 - 1e-3  # pressing flattens the dough
