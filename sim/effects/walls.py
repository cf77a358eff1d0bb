"""Walls of an axis-aligned box: floor and side walls (boundary conditions) and adhesion to them.

Geometry (shared): `faces` lists the active faces among x-, x+, y-, y+, z-, z+ ("z-" is the floor);
`lo` / `hi` are the box corners [m] (per scene, run-time parameters); left out, they default to the
grid's wall cells (`padding` cells in from the grid border). A grid node whose coordinate lies
beyond a face (x_d < lo_d, or x_d > hi_d) belongs to that wall.
"""

from dataclasses import dataclass, field
from typing import Any, ClassVar, Optional  # no "from __future__ import annotations": taichi reads ti.template() annotations

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.sim import field_tree
from crosshand.sim.backend import ti
from crosshand.sim.effects.base import Effect
from crosshand.sim.params import ModelInfo, param

FACES = ("x-", "x+", "y-", "y+", "z-", "z+")
MODES = ("sticky", "slip", "friction")


@dataclass
class WallGeometry(Effect):
    faces: list[str] = field(default_factory=lambda: list(FACES))
    lo: Optional[tuple[float, float, float]] = param(None, "m", doc="box corner; None: the grid's wall cells")
    hi: Optional[tuple[float, float, float]] = param(None, "m", doc="box corner; None: the grid's wall cells")

    ORDER: ClassVar[int] = 100

    def validate(self) -> None:
        super().validate()
        bad = [f for f in self.faces if f not in FACES]
        if bad:
            raise ConfigError(f"{type(self).__name__}.faces: unknown face(s) {bad}; known faces: {', '.join(FACES)}")
        for name in ("lo", "hi"):
            v = getattr(self, name)
            if v is not None and len(v) != 3:
                raise ConfigError(f"{type(self).__name__}.{name}: expected 3 numbers, got {list(v)}")

    def resolve(self, info: ModelInfo) -> None:
        if self.lo is None:
            self.lo = info.wall_lo
        if self.hi is None:
            self.hi = info.wall_hi
        self._dx = info.dx

    def has_face(self, d: int, side: int) -> bool:
        return f"{'xyz'[d]}{'-' if side < 0 else '+'}" in self.faces


@Effect.register("boundary")
@dataclass
class Boundary(WallGeometry):
    """Walls that stop the material. mode:
        sticky    v = 0 on wall nodes
        slip      the normal velocity into the wall is removed, the tangential kept
        friction  slip plus Coulomb friction: the tangential speed drops by friction * |v_n removed|,
                  to zero if that is more (static friction)
    Off values: friction = 0 (a frictionless wall; only the active flag removes the wall itself).

    Where the wall is: the condition acts on the grid nodes beyond a face (x_d < lo_d, x_d > hi_d),
    and particles feel a node up to 1.5 cells away (quadratic B-splines), so material at rest
    against a face reaches past it: the effective wall lies EFFECTIVE_OFFSET = 0.7 cells outside
    lo / hi (a fluid filled wall to wall spreads 0.6-0.75 dx beyond each face;
    tests/sim/effects/test_effects_walls.py). A stiffer material sinks less into the wall layer (a
    soft elastic block on the floor: 0.3-0.4 dx, tests/sim/materials/test_materials_template.py).
    Place material by lo / hi; compare positions against lo - 0.7 dx / hi + 0.7 dx. However hard it
    is pressed, no particle gets more than 1.5 dx (the B-spline support) beyond a face: the bound
    and its conditions are in crosshand.sim.mpm.solver ("The floor").

    Reaction: the impulse m (v_in - v_out) the wall nodes take from the material is accumulated
    per scene and face like a collider's (`reaction()`, `face_reaction()`, `reset_reaction()`)."""

    EFFECTIVE_OFFSET: ClassVar[float] = 0.7   # [cells] outward of lo / hi, see the class doc

    OFF_IS_NO_OP: ClassVar[bool] = False
    mode: str = "slip"
    friction: float = param(0.5, "-", bounds=(0.0, 1e6), doc="Coulomb coefficient mu, used when mode = friction")

    @classmethod
    def example(cls) -> "Boundary":
        """Coulomb walls on every face (the mode with an off value: friction 0)."""
        return cls(mode="friction")

    def validate(self) -> None:
        super().validate()
        if self.mode not in MODES:
            raise ConfigError(f"boundary.mode: unknown mode {self.mode!r}; known modes: {', '.join(MODES)}")

    def off_values(self) -> dict[str, Any]:
        return {"friction": 0.0} if self.mode == "friction" else {}

    # ---- reaction readout ------------------------------------------------------------------------
    def build(self, name: str, info: ModelInfo) -> None:
        from crosshand.sim import backend

        ti_ = backend.require()
        super().build(name, info)
        self.impulse = field_tree.alloc().vector(3, ti_.f32, (info.batch, len(FACES)))  # [N s] per face
        self.reset_reaction()

    def rebind(self, config: "Boundary", info: ModelInfo) -> None:
        super().rebind(config, info)
        self.reset_reaction()

    def begin_step(self, n_substeps: int, dt: float) -> None:
        self._window += n_substeps * dt

    def reset_reaction(self) -> None:
        """Zero the reaction accumulators and start a new window."""
        field_tree.fill(self.impulse, 0.0)
        self._window = 0.0

    @property
    def reaction_window(self) -> float:
        """Simulated time [s] accumulated since the last reset."""
        return self._window

    def reaction_impulse(self) -> np.ndarray:
        """Impulse [N s] the material gave each face over the window: [B, 6, 3] in FACES order
        (x-, x+, y-, y+, z-, z+; zero for faces this boundary does not have), world frame."""
        return self.impulse.to_numpy().astype(np.float64)

    def face_reaction(self) -> dict[str, np.ndarray]:
        """Mean force [N] on each of this boundary's faces over the window: {face: [B, 3]}."""
        if self._window <= 0.0:
            raise ConfigError(f"{self.name}: the reaction window is empty (no step since the last reset)")
        J = self.reaction_impulse() / self._window
        return {f: J[:, FACES.index(f)] for f in self.faces}

    def reaction(self) -> np.ndarray:
        """Mean total force [N] the material exerts on the walls over the window, [B, 3]."""
        if self._window <= 0.0:
            raise ConfigError(f"{self.name}: the reaction window is empty (no step since the last reset)")
        return self.reaction_impulse().sum(axis=1) / self._window

    def pop_reaction(self) -> np.ndarray:
        out = self.reaction()
        self.reset_reaction()
        return out

    # ---- kernel side -----------------------------------------------------------------------------
    @ti.func
    def _respond(self, v, d: ti.template(), sign: ti.template(), mu):
        # inward normal n = sign * e_d; vn < 0 means moving into the wall
        vn = v[d] * sign
        if ti.static(self.mode == "sticky"):
            v = ti.Vector([0.0, 0.0, 0.0])
        else:
            if vn < 0.0:
                v[d] = 0.0  # remove the normal part: v_t = v - vn n
                if ti.static(self.mode == "friction"):
                    vt_norm = v.norm()
                    if vt_norm <= -mu * vn:
                        v = ti.Vector([0.0, 0.0, 0.0])
                    else:
                        v *= 1.0 + mu * vn / vt_norm
        return v

    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        lo = self.prm.lo[b]
        hi = self.prm.hi[b]
        mu = self.prm.friction[b]
        for d in ti.static(range(3)):
            if ti.static(self.has_face(d, -1)):
                if x[d] < lo[d]:
                    v_out = self._respond(v, d, 1.0, mu)
                    self.impulse[b, 2 * d] += m * (v - v_out)  # atomic: nodes run in parallel
                    v = v_out
            if ti.static(self.has_face(d, +1)):
                if x[d] > hi[d]:
                    v_out = self._respond(v, d, -1.0, mu)
                    self.impulse[b, 2 * d + 1] += m * (v - v_out)
                    v = v_out
        return v


@Effect.register("adhesion")
@dataclass
class Adhesion(WallGeometry):
    """Stickiness to the walls: a tensile traction limit before separation (particle stage).

    A particle in the layer touching a wall (closer to it than its own size s = V0^(1/3)) whose
    velocity points away from the wall loses up to traction s^2 dt / m of that normal speed per
    substep (the impulse a bond of strength `traction` [Pa] carries through the particle's face
    s^2), never more than it has: a block of footprint A comes off only when it is pulled with more
    than traction * A. Acting on the particles (not the wall nodes) makes the bonded area exactly the
    footprint: the wall nodes carry only a few percent of the bottom particles' weight. Off:
    traction = 0. Use together with a boundary on the same faces (that one stops motion into the wall)."""

    faces: list[str] = field(default_factory=lambda: ["z-"])
    traction: float = param(100.0, "Pa", bounds=(0.0, 1e12), off=0.0, doc="tensile strength of the bond")
    # name of a boundary effect whose per-scene lo / hi this adhesion uses instead of its own (the
    # bond follows a fitted or moved floor); None: its own lo / hi
    boundary: Optional[str] = None

    STAGE: ClassVar[str] = "particle"

    def bind_effects(self, built) -> None:
        super().bind_effects(built)
        self._geometry = self
        if self.boundary is not None:
            geo = self.peer(self.boundary)
            if not isinstance(geo, WallGeometry):
                raise ConfigError(f"{self.name}.boundary: {self.boundary!r} is a {type(geo).__name__}, not a boundary")
            self._geometry = geo

    @ti.func
    def _hold(self, v, d: ti.template(), sign: ti.template(), dv_max):
        vn = v[d] * sign
        if vn > 0.0:
            v[d] = sign * ti.max(vn - dv_max, 0.0)
        return v

    @ti.func
    def apply_particle(self, b, p, x, v, m, dt, t, alpha):
        # this effect's own lo / hi, or those of the boundary it reads (resolved in bind_effects)
        lo = self._geometry.prm.lo[b]
        hi = self._geometry.prm.hi[b]
        size = ti.pow(self.particles.vol[b, p], 1.0 / 3.0)
        dv_max = self.prm.traction[b] * size * size * dt / ti.max(m, 1e-30)
        for d in ti.static(range(3)):
            if ti.static(self.has_face(d, -1)):
                if x[d] < lo[d] + size:
                    v = self._hold(v, d, 1.0, dv_max)
            if ti.static(self.has_face(d, +1)):
                if x[d] > hi[d] - size:
                    v = self._hold(v, d, -1.0, dv_max)
        return x, v
