"""Template for a new material: copy to sim/materials/<your_material>.py (or your own package),
rename, write the physics, register, and ship the tests listed in sim/materials/README.md.

This example is compressible neo-Hookean elasticity:
    tau = mu (F F^T - I) + lambda log(J) I
"""
from dataclasses import dataclass  # no "from __future__ import annotations": taichi reads annotations
from typing import ClassVar

import numpy as np
import taichi as ti

from crosshand.sim.materials.base import Material, lame, p_wave_speed


# @Material.register_subclass("neo_hookean")      # 1. a registry key (YAML: `type: neo_hookean`); uncomment
@dataclass
class NeoHookeanTemplate(Material):
    # 2. parameters in SI units; the ones in PARAMS become per-scene run-time parameters
    density: float = 1000.0          # [kg/m^3]
    E: float = 1.0e5                 # Young's modulus [Pa]
    nu: float = 0.3                  # Poisson ratio [-]

    PARAMS: ClassVar[tuple[str, ...]] = ("density", "E", "nu")
    UNITS: ClassVar[dict[str, str]] = {"density": "kg/m^3", "E": "Pa", "nu": "-"}
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"density": (1e-6, 1e6), "E": (0.0, 1e12),
                                                        "nu": (-0.99, 0.499)}
    INITIAL_JP: ClassVar[float] = 1.0            # 3. the scalar plastic state at rest, and its meaning
    JP_MEANING: ClassVar[str] = "unused (1)"
    # optional: per-scene values the kernel needs, computed on the host whenever a parameter is set
    # (read as self.drv.<name>[b]; cheaper than recomputing them for every particle)
    DERIVED: ClassVar[tuple[str, ...]] = ("mu", "la")

    def derive(self, values: dict) -> dict:
        mu, la = lame(values["E"], values["nu"])
        return {"mu": mu, "la": la}

    def wave_speed(self) -> np.ndarray:          # 4. the fastest elastic wave [m/s] per scene
        return p_wave_speed(self.value("E"), self.value("nu"), self.value("density"))

    @ti.func                                     # 5. the hooks: return mapping (none here) and stress
    def project(self, F_trial, Jp, b):
        return F_trial, Jp

    @ti.func
    def stress(self, F, Jp, b):
        mu = self.drv.mu[b]
        la = self.drv.la[b]
        J = F.determinant()
        I = ti.Matrix.identity(ti.f32, 3)
        return mu * (F @ F.transpose() - I) + la * ti.log(ti.max(J, 1e-6)) * I
