"""The effect contract: gravity, walls, damping, adhesion, colliders and an author's new effect are
all the same kind of object.

An effect is a config dataclass (a registry choice: YAML `type: gravity`) with
  STAGE           "grid" (acts on grid-node velocities after P2G), "particle" (acts on particle
                  x, v after G2P) or "both" (both hooks run: e.g. a collider's grid projection and
                  its particle-level correction)
  ORDER           position within its stage: forces (0) before boundaries and colliders (100);
                  equal ORDERs keep the scene's config order
  param fields    float (or float-vector) run-time parameters declared with
                  `crosshand.sim.params.param(default, unit, bounds=..., off=...)`, one value per
                  scene once built (`self.prm.<param>[b]`), settable with
                  `solver.set_param("<name>.<param>", [B])`; PARAMS / UNITS / BOUNDS / OFF are read
                  from that declaration
  off_values()    parameter values that make the effect a no-op (diagnosis fits from there);
                  default: the declared `off` values
  active          initial value of the per-scene run-time flag `self.active_flag[b]` (a Taichi
                  field: `solver.set_active(name, mask)` toggles it without recompiling; an inactive
                  effect costs the kernel one branch)
and one kernel hook, inlined into the solver's substep kernel for the nodes / particles of scene b:

  grid stage:     apply_grid(b, I, x, v, m, dt, t, alpha) -> v
                    b      scene index (i32)
                    I      grid node index (ti.Vector of 3 i32, without the scene)
                    x      node world position [m] (3-vector)
                    v      node velocity [m/s] after P2G and the effects before this one
                    m      node mass [kg] (> 0; empty nodes are skipped)
                    dt     substep [s]
                    t      simulation time at the end of this substep [s]
                    alpha  fraction of the current `solver.step(n)` call completed at the end of
                           this substep, in (0, 1]: a moving collider interpolates its pose between
                           the start pose (alpha = 0) and the end pose (alpha = 1) of the step
  particle stage: apply_particle(b, p, x, v, m, dt, t, alpha) -> (x, v)
                    p: particle index in scene b; m: particle mass [kg] (density x rest volume)

Host hooks `begin_step(n_substeps, dt)` / `end_step()` run around every `solver.step(n)` call.

Order within a stage: by `order` (the config's; None: the class's ORDER), ties in config order;
`after: [names]` places the effect after the named effects of its stage (a config can put its own
effect after an env's floor: `after: [floor]`). `bind_effects(built)` hands every effect the
solver's built effects by name before compilation, so a hook may read another effect's per-scene
parameters (resolve `self.peer("floor")` in bind_effects into an attribute, read `self.floor_ref.prm.lo[b]`;
see walls.Adhesion.boundary).
A hook that wants to report something (a collider's reaction impulse) accumulates it itself into its
own fields with atomic adds: grid nodes are processed in parallel.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Optional

import numpy as np
from draccus.choice_types import ChoiceType

from crosshand.core.errors import ConfigError
from crosshand.core.registry import Registry, RegistryChoice
from crosshand.sim import field_tree
from crosshand.sim.backend import ti
from crosshand.sim.params import ModelInfo, ParamHost

EFFECTS: Registry[type] = Registry("effect", entry_point_group="crosshand.effects")


@dataclass
class Effect(ParamHost, RegistryChoice, ChoiceType, registry=EFFECTS):
    """Base of all effects. Subclasses: register with `@Effect.register("key")`."""

    active: bool = True  # initial run-time flag for every scene
    order: Optional[int] = None   # position within the stage; None: the class's ORDER
    after: list[str] = field(default_factory=list)  # effects (by name) this one runs after

    STAGE: ClassVar[str] = "grid"
    ORDER: ClassVar[int] = 0
    # True: at off_values() the effect does nothing (a force at zero strength). False: the off values
    # only switch off one ingredient (a wall at friction 0 is still a wall); say so in the class doc.
    OFF_IS_NO_OP: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if self.STAGE not in ("grid", "particle", "both"):
            raise ConfigError(f"{type(self).__name__}.STAGE must be 'grid', 'particle' or 'both', got {self.STAGE!r}")
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError for an impossible parameter. Subclasses extend (call super())."""
        for p, (lo, hi) in self.BOUNDS.items():
            v = getattr(self, p)
            if v is not None and (np.any(np.asarray(v, float) < lo) or np.any(np.asarray(v, float) > hi)):
                raise ConfigError(f"{type(self).__name__}.{p} [{self.UNITS.get(p, '')}] must lie in "
                                  f"[{lo}, {hi}], got {v}")

    def off_values(self) -> dict[str, Any]:
        """Parameter values that make this effect a no-op (the declared `off` values). {} if only
        the active flag turns it off."""
        return dict(self.OFF)

    def max_speed(self) -> float:
        """Fastest speed [m/s] this effect imposes on the material (a moving collider), for the CFL check."""
        return 0.0

    @property
    def stage_order(self) -> int:
        """The order used within the stage: the config's `order`, else the class's ORDER."""
        return self.ORDER if self.order is None else int(self.order)

    def bind_effects(self, built: Mapping[str, "Effect"]) -> None:
        """Called by the solver with every built effect by name before the kernels are compiled.
        Extend it to look up the effects whose parameters a hook reads (`self.peer(name)`)."""
        self.peers = dict(built)

    def peer(self, name: str) -> "Effect":
        """Another built effect of the same solver (after bind_effects), or a ConfigError."""
        peers = self.__dict__.get("peers", {})
        if name not in peers:
            raise ConfigError(f"{self.__dict__.get('name', type(self).__name__)}: no effect {name!r} to read "
                              f"parameters from; effects: {', '.join(peers) or '(none)'}")
        return peers[name]

    def bind_particles(self, particles: Any) -> None:
        """Called once by the solver with its particle fields (`particles.x, v, C, F, Jp, vol, mat,
        active`, each [B, N]) before the kernels are compiled, so a hook may read per-particle data,
        e.g. `self.particles.vol[b, p]`. Read only: kernels write particle state themselves."""
        self.particles = particles

    # ---- host hooks around one `solver.step(n)` call ----------------------------------------
    def begin_step(self, n_substeps: int, dt: float) -> None:
        """Called by the solver before the n substeps of a step (e.g. zero reaction accumulators,
        upload start/end poses). Default: nothing."""

    def end_step(self) -> None:
        """Called by the solver after the substeps of a step. Default: nothing."""

    # ---- run-time flag ---------------------------------------------------------------------
    def build(self, name: str, info: ModelInfo) -> None:
        from crosshand.sim import backend

        ti_ = backend.require()
        super().build(name, info)
        self.active_flag = field_tree.alloc().field(ti_.i32, info.batch)
        self.set_active(self.active)

    def rebind(self, config: "ParamHost", info: ModelInfo) -> None:
        super().rebind(config, info)
        self.active = config.active  # type: ignore[attr-defined]
        self.set_active(self.active)

    def set_active(self, mask: Any) -> None:
        """mask: bool or [B] bools."""
        self.check_usable()
        arr = np.broadcast_to(np.asarray(mask, dtype=bool), (self.batch,))
        field_tree.put(self.active_flag, arr.astype(np.int32))

    def get_active(self) -> np.ndarray:
        self.check_usable()
        return self.active_flag.to_numpy().astype(bool)

    # ---- kernel side ------------------------------------------------------------------------
    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        return v

    @ti.func
    def apply_particle(self, b, p, x, v, m, dt, t, alpha):
        return x, v
