"""Template for a new material: copy to sim/materials/<your_material>.py (or your own package),
rename, write the physics, register, and ship the tests listed in sim/materials/README.md.
The numbered comments are the README's steps.

This example is compressible neo-Hookean elasticity:
    tau = mu (F F^T - I) + lambda log(J) I
"""
from dataclasses import dataclass  # no "from __future__ import annotations": taichi reads annotations
from typing import ClassVar

import numpy as np

from crosshand.sim.backend import ti  # taichi, imported when a solver first compiles the hooks
from crosshand.sim.materials.base import DENSITY_BOUNDS, E_BOUNDS, NU_BOUNDS, Material, lame, p_wave_speed
from crosshand.sim.params import param


# 4. register: under a key (YAML: `type: neo_hookean`); uncomment in your copy
# @Material.register("neo_hookean")
@dataclass
class NeoHookeanTemplate(Material):
    # 2. parameters: each run-time parameter once, default, SI unit, validity interval (per scene)
    density: float = param(1000.0, "kg/m^3", bounds=DENSITY_BOUNDS)
    E: float = param(1.0e5, "Pa", bounds=E_BOUNDS, doc="Young's modulus")
    nu: float = param(0.3, "-", bounds=NU_BOUNDS, doc="Poisson ratio")

    # 2. parameters: the scalar plastic state Jp of a new particle, and its meaning
    INITIAL_JP: ClassVar[float] = 1.0
    JP_MEANING: ClassVar[str] = "unused (1)"
    # optional: per-scene values the kernel needs, computed on the host whenever a parameter is set
    # (read as self.drv.<name>[b]; cheaper than recomputing them for every particle)
    DERIVED: ClassVar[tuple[str, ...]] = ("mu", "la")

    def derive(self, values: dict) -> dict:
        mu, la = lame(values["E"], values["nu"])
        return {"mu": mu, "la": la}

    # 2. parameters: the fastest elastic wave [m/s] per scene (the solver's time-step limit)
    def wave_speed(self) -> np.ndarray:
        # the small-strain P-wave speed sqrt((lambda + 2 mu) / rho) of neo-Hookean at rest
        return p_wave_speed(self.value("E"), self.value("nu"), self.value("density"))

    # 3. hooks: the return mapping (none for an elastic model) and the Kirchhoff stress
    @ti.func
    def project(self, F_trial, Jp, b):
        return F_trial, Jp

    @ti.func
    def stress(self, F, Jp, b):
        mu = self.drv.mu[b]
        la = self.drv.la[b]
        J = F.determinant()
        I = ti.Matrix.identity(ti.f32, 3)
        return mu * (F @ F.transpose() - I) + la * ti.log(ti.max(J, 1e-6)) * I
