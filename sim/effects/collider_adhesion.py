"""Adhesion to colliders: material sticking to a hand (or any collider set) until pulled off hard.

A particle within its own size s = V0^(1/3) of a collider shape (phi < s) whose velocity relative
to the shape's surface velocity points away from it (separating) loses up to traction s^2 dt / m of
that relative normal speed per substep: the impulse a bond of tensile strength `traction` [Pa]
carries through the particle's face s^2, never more than the particle has. A layer of bonded
particles of total face A therefore comes off only when it is pulled with more than traction * A:
a block of height h and density rho hangs from a collider touching its top face when
traction > rho g h (its weight per unit face). Approaching and tangential motion are left to the
colliders (contact and Coulomb friction). Acting on the particles (like walls.Adhesion, the
floor's bond) makes the bonded area the particles' faces, not the few grid nodes in the contact
layer.

Off: traction = 0 (the model without it: tests/sim/effects/test_collider_adhesion.py). Reads the
colliders effect named by `colliders` (its shapes, poses and twists this substep); runs after it
in the particle stage (ORDER 150), so it sees the particle after the colliders' no-tunnelling guard.
"""
from dataclasses import dataclass  # no "from __future__ import annotations": taichi reads the hooks' annotations
from typing import ClassVar, Optional

from crosshand.core.errors import ConfigError
from crosshand.sim.backend import ti
from crosshand.sim.effects.base import Effect
from crosshand.sim.params import param


@Effect.register("collider_adhesion")
@dataclass
class ColliderAdhesion(Effect):
    # name of the colliders effect whose shapes the material sticks to; None: no collider set (a
    # bond to nothing, a no-op: the effect contract's solver steps effects without their peers)
    colliders: Optional[str] = "hand"
    traction: float = param(0.0, "Pa", bounds=(0.0, 1e12), off=0.0, doc="tensile strength of the bond")

    STAGE: ClassVar[str] = "particle"
    ORDER: ClassVar[int] = 150

    @classmethod
    def example(cls) -> "ColliderAdhesion":
        """Without a collider set (the effect contract's solver holds no colliders beside it); the
        bond itself is tested in tests/sim/effects/test_collider_adhesion.py."""
        return cls(colliders=None, traction=200.0)

    def bind_effects(self, built) -> None:
        from crosshand.sim.effects.colliders.effect import Colliders

        super().bind_effects(built)
        self._col = None
        self._bonded = self.colliders is not None   # static: compiled in
        if not self._bonded:
            return
        col = self.peer(self.colliders)
        if not isinstance(col, Colliders):
            raise ConfigError(f"{self.name}.colliders: {self.colliders!r} is a {type(col).__name__}, not a colliders effect")
        self._col = col

    @ti.func
    def apply_particle(self, b, p, x, v, m, dt, t, alpha):
        # the peer is read through self._col in every expression (a Taichi function cannot hold a
        # Python object in a local)
        if ti.static(self._bonded):
            x, v = self._hold(b, p, x, v, m, dt, alpha)
        return x, v

    @ti.func
    def _hold(self, b, p, x, v, m, dt, alpha):
        size = ti.pow(self.particles.vol[b, p], 1.0 / 3.0)
        dv_max = self.prm.traction[b] * size * size * dt / ti.max(m, 1e-30)
        if dv_max > 0.0 and self._col.active_flag[b] != 0:
            for g in range(self._col.n_groups):
                if self._col._inside(self._col.group_sweep[b, g], x):
                    for s in range(self._col.group_start[g], self._col.group_start[g + 1]):
                        if self._col._near(b, s, x):
                            o, d, R, vl, w, phi, nl = self._col._probe(b, s, x, alpha)
                            if phi < size:
                                n = R @ nl
                                vn = (v - (vl + w.cross(d))).dot(n)   # > 0: separating
                                if vn > 0.0:
                                    v = v - ti.min(vn, dv_max) * n
        return x, v
