"""Weakly compressible fluid (equation of state on J) with optional Newtonian viscosity.

    pressure  p = K (1/J - 1)             ->  Kirchhoff tau_p = -J p I = K (J - 1) I
    viscosity tau_v = J mu_v (C + C^T - 2/3 tr(C) I)   (C, the APIC affine matrix, is grad v)
F is reset to J^(1/3) I every substep (a fluid keeps no shear memory), so Jp is unused (1).
Limits: wave speed c = sqrt(K / rho); explicit viscosity needs dt < rho dx^2 / (6 mu_v).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import taichi as ti

from crosshand.sim.materials.base import Material


@Material.register_subclass("fluid")
@dataclass
class WeaklyCompressibleFluid(Material):
    density: float = 1000.0          # [kg/m^3]
    bulk_modulus: float = 2.0e5      # K [Pa] (water's 2.2e9 would need a tiny dt; weakly compressible)
    viscosity: float = 0.0           # dynamic viscosity mu_v [Pa s]

    PARAMS: ClassVar[tuple[str, ...]] = ("density", "bulk_modulus", "viscosity")
    UNITS: ClassVar[dict[str, str]] = {"density": "kg/m^3", "bulk_modulus": "Pa", "viscosity": "Pa s"}
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"density": (1e-6, 1e6), "bulk_modulus": (0.0, 1e12),
                                                        "viscosity": (0.0, 1e9)}

    def wave_speed(self) -> np.ndarray:
        return np.sqrt(self.value("bulk_modulus") / self.value("density"))

    def dt_limit(self, dx: float) -> tuple[np.ndarray, str] | None:
        mu = self.value("viscosity")
        with np.errstate(divide="ignore"):
            lim = np.where(mu > 0, self.value("density") * dx * dx / (6.0 * np.maximum(mu, 1e-300)), np.inf)
        return lim, "viscous diffusion limit dt < rho dx^2 / (6 mu_v)"

    @ti.func
    def project(self, F_trial, Jp, b):
        J = F_trial.determinant()
        return ti.Matrix.identity(ti.f32, 3) * ti.pow(ti.max(J, 1e-6), 1.0 / 3.0), Jp

    @ti.func
    def stress(self, F, Jp, b):
        J = F.determinant()
        return ti.Matrix.identity(ti.f32, 3) * (self.prm.bulk_modulus[b] * (J - 1.0))

    @ti.func
    def update(self, F_trial, C, Jp, b):
        F, Jp_new = self.project(F_trial, Jp, b)
        J = F[0, 0] * F[1, 1] * F[2, 2]
        tau = ti.Matrix.identity(ti.f32, 3) * (self.prm.bulk_modulus[b] * (J - 1.0))
        tau += (J * self.prm.viscosity[b]) * (C + C.transpose() - (2.0 / 3.0) * C.trace()
                                              * ti.Matrix.identity(ti.f32, 3))
        return F, Jp_new, tau
