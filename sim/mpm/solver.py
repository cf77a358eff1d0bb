"""The batched MLS-MPM solver: static model + Taichi fields + the substep recipe.

    solver = Solver(config, batch=B, n_particles=N)     # builds materials, effects, kernels
    solver.set_state(state)                             # MPMState [B, N, ...]
    solver.step(n)                                      # n substeps, one kernel launch each
    state = solver.get_state()
    solver.set_param("plasticine.yield_stress", np.array([...B]))   # no recompilation
    solver.set_active("damping", mask)                               # per-scene run-time flag

The substep recipe (one fused kernel, see kernels.py): clear grid -> P2G (material update: plastic
return mapping + Kirchhoff stress) -> grid stage (momentum to velocity; effects in order: forces,
then walls and colliders) -> G2P (and particle-stage effects).

The floor (any Boundary face; the plasticine env's table at z = 0 is one): particles sit up to
FLOOR_SINK_BOUND = 1.5 cells below the face, never further. This is the discretisation, not an
error. The wall condition acts on grid NODES beyond the face (z_i < lo: the node on the face plane
itself is free, as in the reference MLS-MPM codes), and a particle's velocity is the quadratic
B-spline average of the 27 nodes within 1.5 dx of it. A particle above lo - 1.5 dx still gets weight
from the free node at lo, so material pressed against the floor flows into the wall layer; a
particle at or below lo - 1.5 dx sees only wall nodes, whose velocity into the wall was removed
(zero for sticky), so it cannot move further in. It cannot step past that plane either: at a
height delta <= dx above it only the node at lo pulls it in, with weight (delta / dx)^2 / 2, so its
step dt |v_node| (delta / dx)^2 / 2 stays below delta unless a node moves 2 dx^2 / delta >= 2 cells
in one substep (the CFL checks stop runs far below that). Hence z_p > lo - 1.5 dx always, provided
(a) the Boundary is the last grid effect on the wall nodes (the env puts the floor last) and (b) no
particle-stage effect moves particles into the wall (a collider's guard pushes particles out of a
shape reaching below lo). Measured on the CPU with the plasticine preset (von Mises, E 200 kPa,
yield 5 kPa, dx = 5 mm, dt = 0.1 ms, Coulomb floor mu 0.5 at z = 0, the env's grid origin): a
3 x 3 x 2 cm block (1152 particles) resting 0.3 s: lowest particle +0.19 dx (it starts at
+0.25 dx); then pressed by a box plate to 8 mm: -0.57 dx (-2.9 mm), to 3 mm: -0.74 dx (-3.7 mm);
the lab model's plasticine under 11.8 kPa: -0.7 dx (Coulomb floor), -0.9 dx (frictionless).
tests/sim/mpm/test_mpm_physics.py holds the bound.
Place material by lo, and read "on the table" as z > lo - 1.5 dx (Boundary.EFFECTIVE_OFFSET,
0.7 dx, is where fluid at rest ends up).
"""
from __future__ import annotations

import copy
import weakref
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np

from crosshand.core.errors import ConfigError, SchemaError, SimulationError
from crosshand.sim import field_tree
from crosshand.sim.effects.base import Effect
from crosshand.sim.materials.base import Material
from crosshand.sim.mpm import kernels, stability
from crosshand.sim.mpm.config import SolverConfig, stage_order
from crosshand.sim.params import ModelInfo
from crosshand.sim.mpm.state import MPMState


@dataclass(frozen=True)
class Layout:
    """Grid-pass option of an engine (no effect on results beyond the order of float atomics).

    touched_block  edge (nodes) of the grid blocks P2G stamps, so the clear and the grid stage skip
                   blocks no particle wrote in (0: every node every substep). Its measured effect
                   is in docs/benchmarks.md (MLS-MPM solver)."""

    touched_block: int = 0


# the layout new engines get; bench/mpm.py swaps it to measure alternatives
LAYOUT = Layout()

# [cells] how far below a Boundary face a particle can get at most (module docstring, "The floor")
FLOOR_SINK_BOUND = 1.5


def engine_key(config: SolverConfig, batch: int, n_particles: int, layout: Layout | None = None) -> tuple:
    """What a compiled engine depends on: sizes, grid constants, the layout and the static structure
    of every material and effect (run-time parameters excluded)."""
    g = config.grid
    return (int(batch), int(n_particles), tuple(int(r) for r in g.res), float(g.dx),
            tuple(float(v) for v in g.lo), int(g.padding), layout,
            tuple((n, m.static_signature()) for n, m in config.materials.items()),
            tuple((n, e.static_signature()) for n, e in config.effects.items()))


def _particle_fields(ti, fields: field_tree.FieldTree, B: int, N: int) -> SimpleNamespace:
    """x, v, x0 [B, N] 3-vectors; C, F [B, N] 3x3; Jp, vol, particle_param f32; mat, active i32.
    Each field is its own array (structure of arrays), scene-major. x0 and particle_param are
    inputs of the materials (never written by the kernels)."""

    def make(kind: str, dtype):
        if kind == "s":
            return fields.field(dtype, (B, N))
        if kind == "v":
            return fields.vector(3, dtype, (B, N))
        return fields.matrix(3, 3, dtype, (B, N))

    hi = fields.field(ti.i32, ())  # particle loop bound (kernels.particle_at), set by set_state
    return SimpleNamespace(x=make("v", ti.f32), v=make("v", ti.f32), C=make("m", ti.f32), F=make("m", ti.f32),
                           Jp=make("s", ti.f32), vol=make("s", ti.f32), mat=make("s", ti.i32),
                           active=make("s", ti.i32), x0=make("v", ti.f32), particle_param=make("s", ti.f32),
                           hi=hi, B=B)


class _Engine:
    """Fields + compiled kernels for one static model. Taichi compiles a kernel per set of fields
    it touches (seconds on a CPU), so a solver built for the same static model as an engine no
    live solver holds reuses it: parameters are re-bound, nothing is recompiled.

    Every field of the engine (particles, grid, and those of its materials, effects and SDF
    volumes) lives in ONE Taichi field tree (crosshand.sim.field_tree), freed by `destroy()` when
    the pool gives the engine up; a destroyed engine raises on use."""

    def __init__(self, config: SolverConfig, info: ModelInfo, n_particles: int, layout: Layout):
        from crosshand.sim import backend

        ti = backend.require()
        self.layout = layout
        self.destroyed = False
        self.last_used = 0
        with field_tree.collect(f"a solver model of {info.batch} scene(s) x {n_particles} particles") as fields:
            self._build_fields(ti, fields, config, info, n_particles, layout)
        self.fields = fields
        self.mats = [self.materials[n] for n in config.materials]
        self.substep = kernels.build_substep(self.P, self.G, self.mats, self.grid_effects,
                                             self.particle_effects, self.geo)
        self.check = kernels.build_check(self.P, self.geo, self.report)
        self.stages: dict | None = None
        self.owner: Any = None

    def _build_fields(self, ti, fields: field_tree.FieldTree, config: SolverConfig, info: ModelInfo,
                      n_particles: int, layout: Layout) -> None:
        self.materials: dict[str, Material] = {}
        for name, mat in config.materials.items():
            m = copy.deepcopy(mat)  # the config objects stay plain dataclasses
            m.build(name, info)
            self.materials[name] = m
        self.effects: dict[str, Effect] = {}
        for name, eff in config.effects.items():
            e = copy.deepcopy(eff)
            e.build(name, info)
            self.effects[name] = e
        for e in self.effects.values():
            e.bind_effects(self.effects)
        self.grid_effects = [self.effects[n] for n in stage_order(config.effects, "grid")]
        self.particle_effects = [self.effects[n] for n in stage_order(config.effects, "particle")]
        B, N, res = info.batch, n_particles, info.res
        self.P = _particle_fields(ti, fields, B, N)
        self.G = SimpleNamespace(v=fields.vector(3, ti.f32, (B,) + res), m=fields.field(ti.f32, (B,) + res))
        tb = int(layout.touched_block)
        self.G.tb = tb
        if tb > 0:
            self.G.touched = fields.field(ti.i32, (B,) + tuple(-(-r // tb) for r in res))
            field_tree.fill(self.G.touched, -1)
            self.G.stamp = fields.field(ti.i32, ())
        self.geo = SimpleNamespace(dx=info.dx, inv_dx=1.0 / info.dx, lo=info.lo, res=res)
        for m in self.materials.values():
            m.bind_particles(self.P)
        for e in self.effects.values():
            e.bind_particles(self.P)
        self.report = fields.field(ti.i32, (B, 9))  # see kernels.build_check

    def rebind(self, config: SolverConfig, info: ModelInfo) -> None:
        for name, m in self.materials.items():
            m.rebind(config.materials[name], info)
        for name, e in self.effects.items():
            e.rebind(config.effects[name], info)

    def free(self) -> bool:
        return self.owner is None or self.owner() is None

    def destroy(self) -> None:
        """Free the engine's field tree. Its kernels read those fields, so from now on the engine
        (and every Solver that held it) refuses to run; Taichi recompiles the kernels of the other
        engines at their next launch (crosshand.sim.field_tree)."""
        if self.destroyed:
            return
        self.destroyed = True
        self.fields.destroy()

        def gone(*_args: Any, **_kwargs: Any) -> None:
            raise SimulationError("this solver engine was destroyed (its field tree was freed); build a new Solver")

        self.substep = self.check = gone
        self.stages = None
        for host in list(self.materials.values()) + list(self.effects.values()):
            host.released = True


_POOL: dict[tuple, list[_Engine]] = {}
_USES = [0]  # acquisitions so far: an engine's last_used orders evictions (least recently used first)


def _acquire_engine(config: SolverConfig, info: ModelInfo, n_particles: int, owner: Any) -> tuple[_Engine, bool]:
    layout = LAYOUT
    key = engine_key(config, info.batch, n_particles, layout)
    _USES[0] += 1
    for engine in _POOL.get(key, []):
        if engine.free():
            engine.rebind(config, info)
            engine.owner = weakref.ref(owner)
            engine.last_used = _USES[0]
            return engine, True
    what = f"a solver model of {info.batch} scene(s) x {n_particles} particles"
    trigger = field_tree.FIELD_TREE_LIMIT - field_tree.FIELD_TREE_HEADROOM
    if field_tree.field_trees() > trigger:
        # destroy down to half the trigger: one batch (one recompile of the engines that stay) for
        # the next ~240 new models
        release_engines(keep_trees=max(1, trigger // 2))
    field_tree.check_field_tree_budget(what)  # what no eviction could free: engines of live solvers
    engine = _Engine(config, info, n_particles, layout)
    engine.owner = weakref.ref(owner)
    engine.last_used = _USES[0]
    _POOL.setdefault(key, []).append(engine)
    return engine, False


def release_engines(keep_trees: int = 0) -> int:
    """Destroy engines no live solver holds, least recently used first, until at most `keep_trees`
    field trees are live (0: every free engine). Returns how many were destroyed. The pool calls it
    when trees run low; a process that is done with a set of models may call it to free their
    memory. Either way Taichi then recompiles the kernels of the engines that remain (from its
    offline cache) at their next launch, so destroy in batches, not one engine at a time."""
    free = sorted((e for engines in _POOL.values() for e in engines if e.free()), key=lambda e: e.last_used)
    destroyed = 0
    for engine in free:
        if keep_trees and field_tree.field_trees() <= keep_trees:
            break
        engine.destroy()
        destroyed += 1
    _drop_destroyed()
    return destroyed


def _drop_destroyed() -> None:
    for key in list(_POOL):
        _POOL[key] = [e for e in _POOL[key] if not e.destroyed]
        if not _POOL[key]:
            del _POOL[key]


class Solver:
    def __init__(self, config: SolverConfig, batch: int = 1, n_particles: int = 1):
        config.validate()
        if batch < 1 or n_particles < 1:
            raise ConfigError(f"Solver needs batch >= 1 and n_particles >= 1, got {batch}, {n_particles}")
        self.config = config
        self.batch = int(batch)
        self.n_particles = int(n_particles)
        g = config.grid
        self.dt = float(config.dt)
        self.dx = float(g.dx)
        self.res = tuple(int(r) for r in g.res)
        self.info = ModelInfo(batch=self.batch, dx=self.dx, lo=tuple(float(v) for v in g.lo), res=self.res,
                              padding=int(g.padding), dt=self.dt)
        # stability of the configured values first: nothing is allocated for a refused dt
        st = config.stability
        stability.check_dt(self.dt, config.materials, self.dx, st.elastic_cfl)
        speeds = [e.max_speed() for e in config.effects.values()]
        if speeds:
            stability.check_cfl(np.array([max(speeds)]), self.dt, self.dx, st.velocity_cfl, 0, "collider")

        self._engine, self.reused_engine = _acquire_engine(config, self.info, self.n_particles, self)
        self.material_names = list(self._engine.materials)
        self.time = 0.0
        self.substep_count = 0
        self.set_state(self.empty_state())

    def close(self, release: bool = False) -> None:
        """Give the compiled engine back to the pool now: a later Solver of the same model reuses
        it, or the pool destroys it when field trees run low. release=True destroys it at once
        (frees its memory; see `release_engines` for what that costs). Either way this Solver
        refuses every later use (another Solver may hold the engine by then)."""
        eng = self.__dict__.get("_engine")
        if eng is None:
            return
        eng.owner = None
        self._engine = None
        if release:
            eng.destroy()
            _drop_destroyed()

    @property
    def closed(self) -> bool:
        return self.__dict__.get("_engine") is None

    def _live(self) -> _Engine:
        eng = self.__dict__.get("_engine")
        if eng is None:
            raise SimulationError("this Solver was closed (its engine went back to the pool); build a new Solver")
        return eng

    # the engine's objects, through _live(): a closed solver's fields may belong to another solver
    # by now, or be freed
    @property
    def materials(self) -> dict[str, Material]:
        return self._live().materials

    @property
    def effects(self) -> dict[str, Effect]:
        return self._live().effects

    @property
    def P(self) -> SimpleNamespace:
        return self._live().P

    @property
    def G(self) -> SimpleNamespace:
        return self._live().G

    @property
    def geo(self) -> SimpleNamespace:
        return self._live().geo

    # ---- state ---------------------------------------------------------------------------------
    def empty_state(self) -> MPMState:
        """All slots inactive, of the first material, at its rest Jp (`rest_jp` gives the rest Jp
        of other material ids when slots are filled by hand)."""
        B, N = self.batch, self.n_particles
        F = np.broadcast_to(np.eye(3, dtype=np.float32), (B, N, 3, 3)).copy()
        material = np.zeros((B, N), np.int32)
        return MPMState(x=np.zeros((B, N, 3)), v=np.zeros((B, N, 3)), C=np.zeros((B, N, 3, 3)), F=F,
                        Jp=self.rest_jp(material), material=material, vol=np.zeros((B, N)),
                        active=np.zeros((B, N), bool))

    def rest_jp(self, material_ids: Any) -> np.ndarray:
        """Jp at rest (each material's INITIAL_JP) for an array of material ids."""
        rest = np.array([type(self.materials[n]).INITIAL_JP for n in self.material_names], np.float32)
        return rest[np.asarray(material_ids, np.int64)]

    def set_state(self, state: MPMState) -> None:
        state.validate()
        if (state.batch, state.n_particles) != (self.batch, self.n_particles):
            raise SchemaError(f"state has B={state.batch}, N={state.n_particles}; this solver was built for "
                              f"B={self.batch}, N={self.n_particles} (build a Solver for the state's size)")
        ids = state.material[state.active]
        if ids.size and (ids.min() < 0 or ids.max() >= len(self.material_names)):
            raise SchemaError(f"state.material holds ids {int(ids.min())}..{int(ids.max())}; this solver has "
                              f"{len(self.material_names)} materials: {self.material_names}")
        P = self.P
        P.x.from_numpy(state.x)
        P.v.from_numpy(state.v)
        P.C.from_numpy(state.C)
        P.F.from_numpy(state.F)
        P.Jp.from_numpy(state.Jp)
        P.vol.from_numpy(state.vol)
        P.mat.from_numpy(state.material)
        P.active.from_numpy(state.active.astype(np.int32))
        P.x0.from_numpy(state.x0)
        P.particle_param.from_numpy(state.particle_param)
        live = np.flatnonzero(state.active.any(axis=0))
        P.hi[None] = int(live[-1]) + 1 if live.size else 0
        self.time = float(state.time)
        self.substep_count = int(state.substep)
        if state.active.any():
            vmax = np.linalg.norm(np.where(state.active[..., None], state.v, 0.0), axis=-1).max(axis=1)
            stability.check_cfl(vmax, self.dt, self.dx, self.config.stability.velocity_cfl,
                                self.substep_count, "initial particle")

    def get_state(self) -> MPMState:
        P = self.P
        return MPMState(x=P.x.to_numpy(), v=P.v.to_numpy(), C=P.C.to_numpy(), F=P.F.to_numpy(),
                        Jp=P.Jp.to_numpy(), material=P.mat.to_numpy(), vol=P.vol.to_numpy(),
                        active=P.active.to_numpy().astype(bool), time=self.time, substep=self.substep_count,
                        x0=P.x0.to_numpy(), particle_param=P.particle_param.to_numpy())

    @classmethod
    def from_state(cls, config: SolverConfig, state: MPMState) -> "Solver":
        solver = cls(config, state.batch, state.n_particles)
        solver.set_state(state)
        return solver

    # ---- stepping ------------------------------------------------------------------------------
    def substep(self) -> None:
        self.step(1)

    def step(self, n_substeps: int = 1) -> None:
        """Advance every scene by n substeps (one kernel launch each; the checks every
        `stability.check_every` substeps). alpha = (k + 1) / n is passed to the effects so colliders
        can interpolate their pose across the step."""
        n = int(n_substeps)
        eng = self._live()
        if n < 1:
            return
        every = self.config.stability.check_every
        for e in self.effects.values():
            e.begin_step(n, self.dt)
        for k in range(n):
            t = self.time + self.dt
            eng.substep(self.dt, t, (k + 1) / n)
            self.time = t
            self.substep_count += 1
            if every and self.substep_count % every == 0:
                self.check()
        for e in self.effects.values():
            e.end_step()

    def check(self) -> None:
        """Raise SimulationError for NaN/inf or particles out of the domain, StabilityError for CFL."""
        eng = self._live()
        eng.check()
        report = eng.report.to_numpy()  # [B, 9]: one device -> host transfer
        stability.raise_on_bad(report[:, 0:4], report[:, 4:8], self.substep_count,
                               self.config.stability.check_every)
        vmax = np.ascontiguousarray(report[:, 8]).view(np.float32)
        stability.check_cfl(vmax, self.dt, self.dx, self.config.stability.velocity_cfl, self.substep_count)

    @property
    def stages(self) -> dict:
        """The recipe's stages as separate kernels (compiled on first use): clear_grid(), p2g(dt),
        grid_update(dt, t, alpha), g2p(dt, t, alpha). For tests and inspection; `step` is faster."""
        eng = self._live()
        if eng.stages is None:
            eng.stages = kernels.build_stages(eng.P, eng.G, eng.mats, eng.grid_effects, eng.particle_effects,
                                              eng.geo)
        return eng.stages

    # ---- parameters and flags ------------------------------------------------------------------
    def _host(self, qualified: str):
        inst, _, param = qualified.partition(".")
        host = self.materials.get(inst) or self.effects.get(inst)
        if host is None or not param:
            known = ", ".join(self.param_names())
            raise ConfigError(f"unknown parameter {qualified!r}; parameters are <material or effect>.<param>: {known}")
        return host, param

    def param_names(self) -> list[str]:
        hosts = list(self.materials.values()) + list(self.effects.values())
        return [f"{h.name}.{p}" for h in hosts for p in h.PARAMS]

    def set_param(self, qualified: str, values: Any) -> None:
        """`<instance>.<param>`, values a scalar (all scenes) or [B] ([B, k] for vectors)."""
        host, param = self._host(qualified)
        old = host.get_param(param) if param in host.PARAMS else None
        host.set_param(param, values)
        if isinstance(host, Material):
            try:
                stability.check_dt(self.dt, self.materials, self.dx, self.config.stability.elastic_cfl)
            except Exception:
                host.set_param(param, old)
                raise

    def get_param(self, qualified: str) -> np.ndarray:
        host, param = self._host(qualified)
        return host.get_param(param)

    def params(self) -> dict[str, np.ndarray]:
        return {name: self.get_param(name) for name in self.param_names()}

    def set_params(self, values: Mapping[str, Any]) -> None:
        for k, v in values.items():
            self.set_param(k, v)

    def set_active(self, effect: str, mask: Any) -> None:
        """Per-scene run-time flag of an effect (bool or [B] bools); no recompilation."""
        if effect not in self.effects:
            raise ConfigError(f"unknown effect {effect!r}; effects: {', '.join(self.effects) or '(none)'}")
        self.effects[effect].set_active(mask)

    def get_active(self, effect: str) -> np.ndarray:
        if effect not in self.effects:
            raise ConfigError(f"unknown effect {effect!r}; effects: {', '.join(self.effects) or '(none)'}")
        return self.effects[effect].get_active()

    # ---- inspection ----------------------------------------------------------------------------
    def particle_mass(self) -> np.ndarray:
        """[B, N] particle masses [kg] (material density x rest volume; 0 for padding)."""
        state = self.get_state()
        mass = np.zeros(state.vol.shape, np.float64)
        for i, name in enumerate(self.material_names):
            rho = self.materials[name].value("density")  # [B]
            sel = state.active & (state.material == i)
            mass += np.where(sel, rho[:, None] * state.vol, 0.0)
        return mass

    def grid_mass(self) -> np.ndarray:
        """[B, R0, R1, R2] node masses of the last P2G [kg]."""
        return self.G.m.to_numpy()

    def grid_velocity(self) -> np.ndarray:
        """[B, R0, R1, R2, 3] node velocities after the last grid stage [m/s] (momenta between P2G
        and the grid stage when the stages run separately)."""
        return self.G.v.to_numpy()
