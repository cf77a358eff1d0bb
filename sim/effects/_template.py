"""Template for a new effect: copy to sim/effects/<your_effect>.py (or your own package), rename,
fill in the physics, register, and ship the tests listed in sim/effects/README.md.
The numbered comments are the README's steps.

This example is a constant horizontal wind drag on the grid: dv/dt = k (u_wind - v).
"""
from dataclasses import dataclass  # no "from __future__ import annotations": taichi reads annotations
from typing import ClassVar

from crosshand.sim.backend import ti  # taichi, imported when a solver first compiles the hook
from crosshand.sim.effects.base import Effect
from crosshand.sim.params import param


# 4. register: under a key (YAML: `type: wind`); uncomment in your copy
# @Effect.register("wind")
@dataclass
class WindTemplate(Effect):
    # 2. parameters: each run-time parameter once, default, SI unit, validity interval, the value
    #    that turns the effect off (floats or float 3-vectors, per scene once built); other fields (str, int,
    #    lists of str) are static options, compiled in
    coefficient: float = param(1.0, "1/s", bounds=(0.0, 1e9), off=0.0, doc="drag coefficient k")
    wind: tuple[float, float, float] = param((1.0, 0.0, 0.0), "m/s", doc="wind velocity u_wind")

    # 2. parameters: also the stage and the order within it
    STAGE: ClassVar[str] = "grid"        # "grid" (node velocities) or "particle" (particle x, v)
    ORDER: ClassVar[int] = 0             # 0: a force; 100: a boundary / collider (runs after forces)

    # 3. hooks: the kernel hook (inlined into the substep kernel); off_values() comes from `off=`
    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        k = self.prm.coefficient[b]
        u = self.prm.wind[b]
        # exact integration of dv/dt = k (u - v) over dt: stable for any k dt
        return u + (v - u) * ti.exp(-k * dt)
