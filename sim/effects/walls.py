"""Walls of an axis-aligned box: floor and side walls (boundary conditions) and adhesion to them.

Geometry (shared): `faces` lists the active faces among x-, x+, y-, y+, z-, z+ ("z-" is the floor);
`lo` / `hi` are the box corners [m] (per scene, run-time parameters); left out, they default to the
grid's wall cells (`padding` cells in from the grid border). A grid node whose coordinate lies
beyond a face (x_d < lo_d, or x_d > hi_d) belongs to that wall.
"""

from dataclasses import dataclass, field
from typing import Any, ClassVar, Optional  # no "from __future__ import annotations": taichi reads ti.template() annotations

from crosshand.core.errors import ConfigError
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
    Off values: friction = 0 (a frictionless wall; only the active flag removes the wall itself)."""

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
                    v = self._respond(v, d, 1.0, mu)
            if ti.static(self.has_face(d, +1)):
                if x[d] > hi[d]:
                    v = self._respond(v, d, -1.0, mu)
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

    STAGE: ClassVar[str] = "particle"

    @ti.func
    def _hold(self, v, d: ti.template(), sign: ti.template(), dv_max):
        vn = v[d] * sign
        if vn > 0.0:
            v[d] = sign * ti.max(vn - dv_max, 0.0)
        return v

    @ti.func
    def apply_particle(self, b, p, x, v, m, dt, t, alpha):
        lo = self.prm.lo[b]
        hi = self.prm.hi[b]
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
