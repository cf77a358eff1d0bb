"""What both tasks share: B SAPIEN scenes with a table and one hand each, control steps that ramp
the drive targets over the physics steps, observations from FK of the measured joints, typed
state, and the hand's motion primitives.

A subclass adds its object: `_reset_objects`, `_physics_step`, `_object_particles`,
`_contact_flags`, `_start_wrist`, `_get_object_state` / `_set_object_state`, `_env_param_table`.

Wrappers and domain priors use public hooks only: `targets()` / `set_targets()` (the drive targets
where the next ramp starts), `add_action_hook()` (rewrite every step's action), `env_params()` /
`set_env_param()` (the env's own per-scene parameters, e.g. env.table_friction, env.box.mass).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.core.frames import matrix_to_pose, pose_to_matrix, quat_multiply, quat_normalize, quat_slerp
from crosshand.robots.primitives import working_links
from crosshand.sim.envs.base import Action, ActionSequence, Env, EnvSpec, EnvState, Observation
from crosshand.sim.envs.config import EnvConfig

TABLE_CLEARANCE = 0.002  # [m] the reset hand's lowest particle stays at least this far above the table
TASK_PRIMITIVES = {"plasticine": ("FingersPinch", "PalmPress", "ThumbPinch"), "push": ("Push",)}


def load_hand(uid: str, n_particles: Optional[int] = None):
    """The registry's hand, or a copy of its description with another particle count."""
    from crosshand.robots.registry import get_description, get_hand

    if n_particles is None:
        return get_hand(uid)
    from crosshand.robots.hand import Hand

    desc = get_description(uid)
    desc = dataclasses.replace(desc, particles=dataclasses.replace(desc.particles, count=int(n_particles)))
    return Hand(desc)


def scene_seeds(seed: int | Sequence[int] | None, batch: int) -> np.ndarray:
    if seed is None:
        seed = 0
    if np.ndim(seed) == 0:
        return np.arange(batch, dtype=np.int64) + int(seed)
    s = np.asarray(seed, np.int64)
    if s.shape != (batch,):
        raise ConfigError(f"reset: {len(s)} seeds for {batch} scenes")
    return s


class HandEnv(Env):
    task: str = ""

    def __init__(self, config: EnvConfig):
        import sapien

        from crosshand.robots.sapien_hand import SapienHand, create_headless_scene

        config.validate()
        self.config = config
        self.B = config.batch
        self.hand = load_hand(config.hand, config.n_hand_particles)
        self.n_physics = config.physics_steps()
        self.scenes, self.hands = [], []
        self._table_materials = []  # one per scene, so env.table_friction can differ per scene
        for _ in range(self.B):
            scene = create_headless_scene(config.physics_dt)
            table = sapien.physx.PhysxMaterial(config.table_friction, config.table_friction, 0.0)
            self._table_materials.append(table)
            scene.add_ground(0.0, render=False, material=table)
            self.scenes.append(scene)
            self.hands.append(SapienHand(scene, self.hand, config.articulation))
        self.kin = self.hand.kinematics("cpu")
        parts = self.hand.particles()
        self.link_names = list(self.hand.link_names)
        self.spec = EnvSpec(task=self.task, embodiment=self.hand.uid, batch=self.B, dt=float(config.dt),
                            physics_dt=float(config.physics_dt), link_names=self.link_names,
                            joint_names=list(self.hand.joint_names),
                            hand_link_ids=np.asarray(parts.link_ids, np.int32),
                            n_object_particles=int(config.n_object_particles))
        dof = self.hand.dof
        self._target_q = np.tile(self.hand.rest_q, (self.B, 1))
        self._target_w = np.tile(np.array([0, 0, 0, 1.0, 0, 0, 0]), (self.B, 1))
        self._contact = np.zeros((self.B, len(self.link_names)), bool)
        self._seeds = scene_seeds(0, self.B)
        self._step = 0
        self._time = 0.0
        self._obs: Optional[Observation] = None
        self._dof = dof
        self._start_particles_cache: dict[tuple, np.ndarray] = {}
        self._action_hooks: list[Callable[["HandEnv", Action], Action]] = []
        self.start_quaternion()  # primitives disagreeing on start_pitch: refused here, not at the first reset

    # ---- subclass hooks ----------------------------------------------------------------------
    def _reset_objects(self, rngs: list[np.random.Generator]) -> None:
        raise NotImplementedError

    def _start_wrist(self, b: int, rng: np.random.Generator) -> np.ndarray:
        """[7] wrist pose of scene b at reset (after the objects were placed)."""
        raise NotImplementedError

    def _physics_step(self, last: bool) -> None:
        """Advance every scene by one physics step (SAPIEN, and the MPM for plasticine)."""
        raise NotImplementedError

    def _object_particles(self) -> np.ndarray:
        raise NotImplementedError

    def _contact_flags(self) -> np.ndarray:
        raise NotImplementedError

    def _get_object_state(self) -> dict[str, Any]:
        raise NotImplementedError

    def _set_object_state(self, state: EnvState) -> None:
        raise NotImplementedError

    def _after_hand_teleport(self) -> None:
        """Called after the articulations were teleported (reset, set_state)."""

    def _env_param_table(self) -> dict[str, tuple[Callable[[int], float], Callable[[int, float], None]]]:
        """'env.<name>' -> (get(scene), set(scene, value)) of the env's own per-scene parameters;
        subclasses add theirs to this dict."""
        def get_table(b: int) -> float:
            return float(self._table_materials[b].static_friction)

        def set_table(b: int, mu: float) -> None:
            if not mu >= 0:
                raise ConfigError(f"env.table_friction must be >= 0, got {mu}")
            self._table_materials[b].static_friction = float(mu)
            self._table_materials[b].dynamic_friction = float(mu)

        return {"env.table_friction": (get_table, set_table)}

    # ---- public hooks for wrappers and domain priors -----------------------------------------
    def env_params(self) -> dict[str, np.ndarray]:
        """'env.<name>' -> [B] per-scene values of the env's own run-time parameters (the table's
        friction; push: the box's mass and friction). A domain prior draws them like solver
        parameters (crosshand.sim.generate.envs.set_scene_params); they are part of the EnvState."""
        return {k: np.array([get(b) for b in range(self.B)]) for k, (get, _) in self._env_param_table().items()}

    def set_env_param(self, name: str, values: Any) -> None:
        """Set 'env.<name>' per scene (a number or [B] numbers); ConfigError naming the known ones."""
        from crosshand.core.registry import unknown_key_message

        table = self._env_param_table()
        if name not in table:
            raise ConfigError(unknown_key_message(f"{self.task} env parameter", name, sorted(table)))
        v = np.broadcast_to(np.asarray(values, np.float64), (self.B,))
        if not np.all(np.isfinite(v)):
            raise ConfigError(f"{name}: values must be finite, got {v.tolist()}")
        for b in range(self.B):
            table[name][1](b, float(v[b]))

    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the drive targets now, (joints [B, dof], wrist [B, 7]): where the next step's
        ramp starts. What a wrapper reads instead of private state (e.g. to express actions as
        offsets from the current targets)."""
        return self._target_q.copy(), self._target_w.copy()

    def set_targets(self, qpos: np.ndarray, wrist: np.ndarray) -> None:
        """Move the ramp start of the next step without teleporting the hand (e.g. a wrapper that
        models a controller latency); joints are clipped to the hand's limits."""
        a = Action(qpos, wrist).checked(self.B, self._dof)
        self._target_q = self.hand.clip(a.qpos.astype(np.float64))
        self._target_w = a.wrist.astype(np.float64)

    def add_action_hook(self, hook: Callable[["HandEnv", Action], Action]) -> None:
        """hook(env, action) -> action, applied to every step's (checked) action before the ramp, in
        the order added: action noise, delays, limits of a wrapper. The returned action is checked."""
        self._action_hooks.append(hook)

    def remove_action_hook(self, hook: Callable[["HandEnv", Action], Action]) -> None:
        self._action_hooks.remove(hook)

    # ---- helpers for placing the hand --------------------------------------------------------
    def start_q(self) -> np.ndarray:
        """Joint positions [dof] reset() puts the hand in: its rest pose (tasks whose primitives
        start elsewhere override this, so the first action does not jump)."""
        return self.hand.rest_q

    def start_quaternion(self) -> np.ndarray:
        """Reset wrist orientation (wxyz): wrist_start's, tilted about the wrist's own y axis by
        the start_pitch of this task's primitives (fingers down for positive; they must agree, the
        reset happens before a primitive is chosen). Shadow's forearm needs it: level, it holds the
        palm 2.6 cm over a 2.8 cm dough and its fingers over a 6 cm box."""
        q = np.asarray(self.config.wrist_start[3:], float)
        q = q / np.linalg.norm(q)
        prims = self.hand.primitives()
        pitches = {n: float(prims[n].spec.start_pitch) for n in self.primitive_names()}
        if len(set(pitches.values())) > 1:
            raise ConfigError(f"hand {self.hand.uid}: the {self.task} primitives disagree on start_pitch "
                              f"{pitches}; the reset pose serves them all, give them one value")
        pitch = next(iter(pitches.values()), 0.0)
        return quat_multiply(q, np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0]))

    def working_mask(self) -> np.ndarray:
        """[Ne] bool: the hand particles of the palm and the fingers (the parent link of each finger's
        first joint and every link below it). Placement centres these over the object, not the
        whole hand: Shadow's 25 cm forearm put the bounding box's centre, and so the forearm,
        over the dough. A hand without finger semantics: every particle."""
        working = set(working_links(self.hand))
        return np.array([n in working for n in self.link_names])[self.spec.hand_link_ids]

    def start_particles(self, quaternion: Sequence[float]) -> np.ndarray:
        """[Ne, 3] hand particles in the start pose (start_q) for a wrist at the origin with this
        orientation: what placing the hand relative to an object needs (cached per orientation)."""
        key = tuple(np.round(np.asarray(quaternion, float), 12))
        if key not in self._start_particles_cache:
            import torch

            w = np.concatenate([[0.0, 0.0, 0.0], quat_normalize(np.asarray(quaternion, float))])
            X = self.kin.particles(torch.as_tensor(self.start_q()[None], dtype=self.kin.dtype),
                                   torch.as_tensor(w[None], dtype=self.kin.dtype))[0].numpy()
            self._start_particles_cache[key] = X.astype(np.float64)
        return self._start_particles_cache[key]

    # ---- protocol ----------------------------------------------------------------------------
    def reset(self, seed: int | Sequence[int] | None = None) -> Observation:
        self._seeds = scene_seeds(seed, self.B)
        rngs = [np.random.default_rng(int(s)) for s in self._seeds]
        self._reset_objects(rngs)
        for b, sh in enumerate(self.hands):
            w = self._start_wrist(b, rngs[b])
            sh.set_qpos(self.start_q(), wrist=w)
            self._target_q[b] = self.start_q()
            self._target_w[b] = w
        self._contact[:] = False
        self._step, self._time = 0, 0.0
        self._after_hand_teleport()
        self._obs = self._observe()
        return self._obs

    def step(self, action: Action) -> Observation:
        if self._obs is None:
            raise ConfigError("step() before reset(): call env.reset(seed) first")
        a = action.checked(self.B, self._dof)
        for hook in self._action_hooks:
            a = hook(self, a).checked(self.B, self._dof)
        q_new = self.hand.clip(a.qpos.astype(np.float64))
        w_new = a.wrist.astype(np.float64)
        q_old, w_old = self._target_q.copy(), self._target_w.copy()
        n = self.n_physics
        # the ramp of all n physics steps at once: lam [n, 1, 1]
        lam = (np.arange(1, n + 1) / n if self.config.interpolate_targets else np.ones(n))[:, None, None]
        q = q_old[None] + lam * (q_new - q_old)[None]                             # [n, B, dof]
        W = pose_to_matrix(w_old[None, :, :3] + lam * (w_new - w_old)[None, :, :3],
                           quat_slerp(w_old[None, :, 3:], w_new[None, :, 3:], lam))  # [n, B, 4, 4]
        for k in range(n):
            for b, sh in enumerate(self.hands):
                sh.set_joint_target(q[k, b])
                sh.set_wrist_target(W[k, b])
            self._physics_step(last=k == n - 1)
        self._target_q, self._target_w = q_new, w_new
        self._contact = self._contact_flags()
        self._step += 1
        self._time += self.spec.dt
        self._obs = self._observe()
        return self._obs

    def set_hand(self, qpos: np.ndarray, wrist: np.ndarray) -> Observation:
        """Teleport every scene's hand to joint positions [B, dof] and wrist poses [B, 7] at rest
        (drive targets too), e.g. to set up a scene; the objects stay as they are."""
        a = Action(qpos, wrist).checked(self.B, self._dof)
        for b, sh in enumerate(self.hands):
            sh.set_qpos(a.qpos[b].astype(np.float64), wrist=a.wrist[b].astype(np.float64))
        self._target_q = self.hand.clip(a.qpos.astype(np.float64))
        self._target_w = a.wrist.astype(np.float64)
        self._after_hand_teleport()
        self._obs = self._observe()
        return self._obs

    def observe(self) -> Observation:
        if self._obs is None:
            raise ConfigError("observe() before reset(): call env.reset(seed) first")
        return self._obs

    def measured(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(qpos [B, dof], qvel [B, dof], wrist pose [B, 7]) measured now, float32."""
        q = np.stack([sh.joint_q() for sh in self.hands]).astype(np.float32)
        qd = np.stack([sh.articulation.get_qvel()[sh.actuated_index] for sh in self.hands]).astype(np.float32)
        W = np.stack([sh.wrist_pose() for sh in self.hands])
        p, quat = matrix_to_pose(W)
        return q, qd, np.concatenate([p, quat], axis=1).astype(np.float32)

    def hand_particles(self, qpos: np.ndarray, wrist_pose: np.ndarray) -> np.ndarray:
        """FK particles [B, Ne, 3] (float32) of joint positions [B, dof] and wrist poses [B, 7]."""
        import torch

        with torch.no_grad():
            X = self.kin.particles(torch.as_tensor(np.asarray(qpos), dtype=self.kin.dtype),
                                   torch.as_tensor(np.asarray(wrist_pose), dtype=self.kin.dtype))
        return X.cpu().numpy().astype(np.float32)

    def _observe(self) -> Observation:
        q, qd, w = self.measured()
        return Observation(hand_particles=self.hand_particles(q, w),
                           object_particles=self._object_particles().astype(np.float32),
                           qpos=q, qvel=qd, wrist_pose=w, contact=self._contact.copy(),
                           time=self._time, step=self._step)

    def get_state(self) -> EnvState:
        st = EnvState(task=self.task, step=self._step, time=self._time,
                      articulation=[sh.get_state() for sh in self.hands],
                      target_qpos=self._target_q.copy(), target_wrist=self._target_w.copy(),
                      contact=self._contact.copy(), object_points=np.zeros(0), seeds=self._seeds.copy())
        for k, v in self._get_object_state().items():
            setattr(st, k, v)
        st.params = {**st.params, **self.env_params()}
        return st

    def set_state(self, state: EnvState) -> None:
        if state.task != self.task:
            raise SchemaError(f"set_state: a {state.task!r} state cannot go into a {self.task!r} env")
        if state.batch != self.B:
            raise SchemaError(f"set_state: state has {state.batch} scenes, this env {self.B} "
                              f"(EnvState.scene/stack are not provided: build an env of the state's size)")
        for sh, a in zip(self.hands, state.articulation):
            sh.set_state(a)
        self._target_q = np.asarray(state.target_qpos, np.float64).copy()
        self._target_w = np.asarray(state.target_wrist, np.float64).copy()
        self._contact = np.asarray(state.contact, bool).copy()
        self._step, self._time = int(state.step), float(state.time)
        if state.seeds is not None:
            self._seeds = np.asarray(state.seeds, np.int64).copy()
        for k, v in state.params.items():
            if k.startswith("env."):
                self.set_env_param(k, v)
        self._set_object_state(state)
        self._after_hand_teleport()
        self._obs = self._observe()

    # ---- primitives --------------------------------------------------------------------------
    def primitive_names(self) -> list[str]:
        prims = self.hand.primitives()
        return [n for n in TASK_PRIMITIVES[self.task] if n in prims]

    def _primitive(self, name: str):
        from crosshand.core.registry import unknown_key_message

        if name not in self.primitive_names():
            raise ConfigError(unknown_key_message(f"{self.task} primitive of hand {self.hand.uid}", name,
                                                  self.primitive_names()))
        return self.hand.primitives()[name]

    def sample_primitive(self, name: str, rng: np.random.Generator) -> list[dict[str, float]]:
        prim = self._primitive(name)
        P = prim.sample(self.B, rng)
        return [{k: float(v) for k, v in zip(prim.param_names, row)} for row in P]

    def primitive_actions(self, name: str, params: Sequence[dict[str, float]], n_steps: int) -> ActionSequence:
        """Each scene's trajectory starts from its current wrist target (the last action)."""
        prim = self._primitive(name)
        if len(params) != self.B:
            raise ConfigError(f"primitive_actions: {len(params)} parameter sets for {self.B} scenes")
        qs, ws = [], []
        for b, p in enumerate(params):
            missing = [k for k in prim.param_names if k not in p]
            if missing:
                raise ConfigError(f"primitive {name}: parameters {missing} missing (takes {list(prim.param_names)})")
            vec = np.array([p[k] for k in prim.param_names], np.float64)
            W0 = pose_to_matrix(self._target_w[b, :3], self._target_w[b, 3:])
            tr = prim.trajectory(vec, int(n_steps), start_wrist=W0)
            pos, quat = matrix_to_pose(tr.wrist)
            qs.append(tr.q)
            ws.append(np.concatenate([pos, quat], axis=1))
        return ActionSequence(np.stack(qs, axis=1).astype(np.float32), np.stack(ws, axis=1).astype(np.float32))

    def close(self) -> None:
        self.hands.clear()
        self.scenes.clear()
