"""Template for a new effect: copy to sim/effects/<your_effect>.py (or your own package), rename,
fill in the physics, register, and ship the tests listed in sim/effects/README.md.

This example is a constant horizontal wind drag on the grid: dv/dt = k (u_wind - v).
"""
from dataclasses import dataclass  # no "from __future__ import annotations": taichi reads annotations
from typing import Any, ClassVar

import taichi as ti

from crosshand.sim.effects.base import Effect


# @Effect.register_subclass("wind")      # 1. pick a registry key (YAML: `type: wind`); uncomment
@dataclass
class WindTemplate(Effect):
    # 2. parameters in SI units: floats or float 3-vectors become per-scene run-time parameters
    #    when listed in PARAMS; anything else (str, int, list of str) is static (compiled in)
    coefficient: float = 1.0                                # k [1/s]
    wind: tuple[float, float, float] = (1.0, 0.0, 0.0)      # u_wind [m/s]

    STAGE: ClassVar[str] = "grid"        # 3. "grid" (node velocities) or "particle" (particle x, v)
    ORDER: ClassVar[int] = 0             #    0: a force; 100: a boundary / collider (runs after forces)
    PARAMS: ClassVar[tuple[str, ...]] = ("coefficient", "wind")
    UNITS: ClassVar[dict[str, str]] = {"coefficient": "1/s", "wind": "m/s"}
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"coefficient": (0.0, 1e9)}

    def off_values(self) -> dict[str, Any]:   # 4. the parameter values that make it a no-op
        return {"coefficient": 0.0}

    @ti.func                                  # 5. the kernel hook (inlined into the substep kernel)
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        k = self.prm.coefficient[b]
        u = self.prm.wind[b]
        # exact integration of dv/dt = k (u - v) over dt: stable for any k dt
        return u + (v - u) * ti.exp(-k * dt)
