"""Plasticine reshaping: a SAPIEN hand over a piece of MPM plasticine (von Mises by default) on a
table, coupled two-way every MPM substep (crosshand.sim.coupling).

The table is the MPM floor (a Coulomb-friction boundary at z = 0: `floor_friction`) plus a SAPIEN
ground plane for the hand. The MPM domain is `mpm.workspace` over the dough's centre; its walls
keep the material inside. Effects, in the order the grid stage applies them: gravity, the config's
extra `effects`, the hand's colliders ("hand"), the domain walls with the floor ("floor") last, so
material pressed against the table by a finger never enters the table.

Material and effect parameters can differ per scene: `env.solver.set_param("plasticine.E", [B])`
(names: `env.solver.param_names()`); they are part of the EnvState.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.sim.coupling.state import CouplingState
from crosshand.sim.envs.base import EnvState
from crosshand.sim.envs.config import PlasticineConfig
from crosshand.sim.envs.hand_env import TABLE_CLEARANCE, HandEnv

MATERIAL = "plasticine"
COLLIDERS = "hand"


class UnsettledDoughWarning(UserWarning):
    """The dough still moved more than dough.settle_drift per frame at dough.settle_max_time."""


def domain_grid(cfg: PlasticineConfig) -> tuple[tuple[float, float, float], tuple[int, int, int]]:
    """(lo, res) of the grid: the workspace box centred on the dough in x, y, from z = 0 up, with
    `padding` wall cells outside it on every side (so the floor wall plane is exactly z = 0)."""
    m = cfg.mpm
    dx, pad = m.dx, m.padding
    cells = [int(np.ceil(w / dx - 1e-9)) for w in m.workspace]
    lo = (cfg.dough.center[0] - cells[0] * dx / 2 - pad * dx,
          cfg.dough.center[1] - cells[1] * dx / 2 - pad * dx, -pad * dx)
    res = tuple(c + 2 * pad + 1 for c in cells)
    return lo, res  # type: ignore[return-value]


class PlasticineEnv(HandEnv):
    task = "plasticine"

    def __init__(self, config: PlasticineConfig):
        from crosshand.sim.coupling.link_colliders import link_colliders
        from crosshand.sim.coupling.two_way import HandMPMCoupling, link_com_local
        from crosshand.sim.effects import Boundary, Gravity
        from crosshand.sim.effects.colliders import Colliders
        from crosshand.sim.envs.dough import dough_capacity
        from crosshand.sim.mpm import GridConfig, SolverConfig, StabilityConfig
        from crosshand.sim.mpm.solver import Solver

        super().__init__(config)
        self.config: PlasticineConfig = config
        m = config.mpm
        cc = config.coupling
        # a fixed static mu (compiled-in config): the run-time friction is set by the coupling
        self.colliders = link_colliders(self.hand, config.articulation.convex, 0.5, cc.sdf_spacing)
        lo, res = domain_grid(config)
        effects: dict[str, Any] = {"gravity": Gravity(g=config.gravity)}
        effects.update(config.effects)
        effects[COLLIDERS] = Colliders(shapes=self.colliders.shapes, skin=cc.skin, guard=cc.guard)
        effects["floor"] = Boundary(mode="friction", friction=config.floor_friction)
        self.solver_config = SolverConfig(
            grid=GridConfig(res=res, dx=m.dx, lo=lo, padding=m.padding), dt=m.dt,
            materials={MATERIAL: config.material}, effects=effects,
            stability=StabilityConfig(check_every=m.check_every))
        self.capacity = m.capacity or dough_capacity(config.dough, m.dx)
        self.solver = Solver(self.solver_config, batch=self.B, n_particles=self.capacity)
        self.coupling = HandMPMCoupling(self.solver, COLLIDERS, self.colliders, link_com_local(self.hands[0]), cc,
                                        config.substeps(), config.physics_dt)
        self._object_index = np.zeros((self.B, config.n_object_particles), np.int64)
        self._x_cache: np.ndarray | None = None
        self._active_cache: np.ndarray | None = None  # [B, N] bool; changes only with set_state / reset
        self.shapes_drawn: list[str] = [""] * self.B
        self._dough_top = np.zeros(self.B)
        self._dough_xy = np.zeros((self.B, 2, 2))  # per scene: xy min, xy max of the dough at reset
        self.settle_report = None  # what the last settle did (sim.envs.settle.SettleReport), after reset

    # ---- objects -----------------------------------------------------------------------------
    def _reset_objects(self, rngs: list[np.random.Generator]) -> None:
        import fpsample

        from crosshand.sim.envs.dough import sample_dough
        from crosshand.sim.mpm.particles import ParticleSet, assemble_state

        sets = []
        for b, rng in enumerate(rngs):
            x, vol, shape = sample_dough(self.config.dough, self.config.mpm.dx, rng)
            if len(x) > self.capacity:
                raise ConfigError(f"dough of {len(x)} particles exceeds mpm.capacity = {self.capacity}")
            if len(x) < self.config.n_object_particles:
                raise ConfigError(f"the dough of scene {b} has {len(x)} particles, fewer than n_object_particles = "
                                  f"{self.config.n_object_particles}; use a finer mpm.dx or a larger dough.size")
            sets.append([ParticleSet(x, vol, MATERIAL)])
            self.shapes_drawn[b] = shape
            self._dough_top[b] = x[:, 2].max()
            self._dough_xy[b] = x[:, :2].min(0), x[:, :2].max(0)
            # farthest point sampling from a seeded start: a fixed, evenly spread subset whose
            # indices are the correspondences of every later frame
            start = int(rng.integers(len(x)))
            self._object_index[b] = np.sort(fpsample.fps_sampling(x, self.config.n_object_particles, start_idx=start))
        mat = self.solver.materials[MATERIAL]
        state = assemble_state(sets, {MATERIAL: mat}, n_particles=self.capacity)
        self.solver.set_state(state)
        self._settle_dough()
        for b, x in enumerate(self.dough_particles_all()):  # placement sees the settled dough
            self._dough_top[b] = x[:, 2].max()
            self._dough_xy[b] = x[:, :2].min(0), x[:, :2].max(0)

    def _settle_dough(self) -> None:
        """Relax the dough to rest with the hand's colliders off (sim/envs/settle.py: kinetic damping
        until, from v = C = 0, no particle moves more than dough.settle_drift in any of
        dough.settle_check_frames frames; at most dough.settle_max_time), then leave it at rest.
        Why: the lattice is cut with its lowest particles half a spacing above z = 0, not where the
        floor condition holds them, and unloaded (no elastic sag): unsettled, every episode began
        with a 1.2 mm drop and a 0.5 mm bounce before the hand arrived, motion a world model would
        learn to predict from nothing.
        A scene still moving at the cap is an error (SimulationError naming the scenes; the
        generator then records exactly those episodes as failed) or, with settle_unsettled: warn,
        an UnsettledDoughWarning. `self.settle_report` tells what the last settle did."""
        import warnings

        from crosshand.core.errors import SimulationError
        from crosshand.sim.envs.settle import settle_plasticine

        d = self.config.dough
        self.solver.set_active(COLLIDERS, np.zeros(self.B, bool))
        try:
            self.settle_report = settle_plasticine(self.solver, self.config)
        finally:
            self.solver.set_active(COLLIDERS, np.ones(self.B, bool))
        self.coupling.set_state(CouplingState.zeros(self.B, self.colliders.n_links))
        self._x_cache = self._active_cache = None
        bad = np.flatnonzero(~self.settle_report.settled)
        if bad.size:
            seeds = [int(self._seeds[b]) for b in bad]
            rep = self.settle_report
            left = ", ".join(f"scene {b} (seed {s}, {self.shapes_drawn[b]}): {rep.drift[b] * 1e6:.1f} um"
                             for b, s in zip(bad, seeds))
            msg = (f"plasticine dough not settled after dough.settle_max_time = {d.settle_max_time} s "
                   f"({rep.substeps} substeps); largest particle displacement in its last frame of "
                   f"{self.config.dt} s (criterion dough.settle_drift = {d.settle_drift * 1e6:g} um): {left}; "
                   f"the shape may not rest stably (dough.blob_flat) or needs longer (dough.settle_max_time)")
            if d.settle_unsettled == "error":
                err = SimulationError(msg)
                err.scenes = [int(b) for b in bad]  # type: ignore[attr-defined]
                raise err
            warnings.warn(msg, UnsettledDoughWarning, stacklevel=3)

    def settle(self) -> None:
        """Settle the dough again where it is (e.g. after per-scene parameters such as the material's
        stiffness or the gravity direction were changed after reset, as a domain prior does); the
        hand stays where it is and the observation is refreshed. Changes no step or time count."""
        self._settle_dough()
        self._after_hand_teleport()
        self._contact[:] = False
        if self._obs is not None:
            self._obs = self._observe()

    def _start_wrist(self, b: int, rng: np.random.Generator) -> np.ndarray:
        """The box of the start-pose hand's palm and fingers (working_mask: not Shadow's forearm)
        centred over the dough (x, y: dough.center + wrist_start xy); height: the lowest hand
        particle above the dough's footprint sits wrist_start z above the dough's top, so a press
        of depth d reaches d - z into it. Why not the lowest particle of
        the whole hand: a part outside the footprint (Ability's thumb base hangs 1.8 cm below its
        palm) would hold the palm so high that most presses never touch. The hand is never put
        closer than TABLE_CLEARANCE to the table; without any particle over the footprint the
        lowest particle of the hand is used."""
        cfg = self.config
        q = self.start_quaternion()
        X = self.start_particles(q)
        lo = X.min(0)
        W = X[self.working_mask()]
        jit = rng.uniform(-1, 1, 2) * cfg.wrist_start_jitter if cfg.wrist_start_jitter > 0 else np.zeros(2)
        target_xy = np.array([cfg.dough.center[0] + cfg.wrist_start[0] + jit[0],
                              cfg.dough.center[1] + cfg.wrist_start[1] + jit[1]])
        shift_xy = target_xy - (W[:, :2].min(0) + W[:, :2].max(0)) / 2
        xy = X[:, :2] + shift_xy
        over = np.all((xy >= self._dough_xy[b, 0]) & (xy <= self._dough_xy[b, 1]), axis=1)
        low = X[over, 2].min() if over.any() else lo[2]
        shift_z = max(self._dough_top[b] + cfg.wrist_start[2] - low, TABLE_CLEARANCE - lo[2])
        return np.concatenate([shift_xy, [shift_z], q])

    def _after_hand_teleport(self) -> None:
        from crosshand.sim.coupling.two_way import stacked_link_poses

        self.coupling.place(*stacked_link_poses(self.hands))

    def _physics_step(self, last: bool) -> None:
        from crosshand.core.errors import SimulationError

        try:
            self.coupling.physics_step(self.hands, self.scenes)
        except SimulationError as e:
            if not getattr(e, "scenes", None):  # the coupling names dead-link scenes itself
                e.scenes = self.bad_scenes()  # type: ignore[attr-defined]  (the generator reruns the others)
            raise
        self._x_cache = None
        if last:  # the observation's contact: geometric, where this control step ends
            self.coupling.measure_contact(self._positions(), self._active())

    def bad_scenes(self) -> list[int]:
        """Scenes whose material has a non-finite x / v / F or left the stencil-safe box now."""
        st = self.solver.get_state()
        lo = np.asarray(self.solver.info.lo) + self.solver.dx
        hi = np.asarray(self.solver.info.lo) + (np.asarray(self.solver.res) - 2) * self.solver.dx
        bad = []
        for b in range(self.B):
            a = st.active[b]
            x, v, F = st.x[b][a], st.v[b][a], st.F[b][a]
            finite = np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(F).all()
            if not finite or np.any(x < lo) or np.any(x > hi):
                bad.append(b)
        return bad

    def _positions(self) -> np.ndarray:
        if self._x_cache is None:
            self._x_cache = self.solver.P.x.to_numpy()
        return self._x_cache

    def _object_particles(self) -> np.ndarray:
        x = self._positions()
        return np.take_along_axis(x, self._object_index[..., None], axis=1)

    def _contact_flags(self) -> np.ndarray:
        return self.coupling.state.contact.copy()

    def _get_object_state(self) -> dict[str, Any]:
        return {"mpm": self.solver.get_state(), "coupling": self.coupling.get_state(),
                "params": {k: v.copy() for k, v in self.solver.params().items()},
                "object_points": self._object_index.copy()}

    def _set_object_state(self, state: EnvState) -> None:
        if state.mpm is None or state.coupling is None:
            raise SchemaError("set_state: a plasticine state needs `mpm` and `coupling`")
        if state.object_points.shape != self._object_index.shape:
            raise SchemaError(f"set_state: object_points has shape {state.object_points.shape}, this env observes "
                              f"{self._object_index.shape}")
        self.solver.set_params({k: v for k, v in state.params.items() if not k.startswith("env.")})
        self.solver.set_state(state.mpm)
        self._object_index = np.asarray(state.object_points, np.int64).copy()
        self._x_cache = self._active_cache = None
        self.coupling.set_state(state.coupling)

    # ---- inspection --------------------------------------------------------------------------
    def dough_particles(self, b: int) -> np.ndarray:
        """[n_b, 3] all active MPM particles of scene b now."""
        return self.dough_particles_all()[b]

    def _active(self) -> np.ndarray:
        if self._active_cache is None:
            self._active_cache = self.solver.P.active.to_numpy().astype(bool)
        return self._active_cache

    def dough_particles_all(self) -> list[np.ndarray]:
        """Every scene's active MPM particles now ([n_b, 3] each), from one read of x and active."""
        act = self._active()
        x = self._positions()
        return [x[b][act[b]] for b in range(self.B)]

    def close(self) -> None:
        self.solver.close()
        super().close()
