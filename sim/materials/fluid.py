"""Weakly compressible fluid (equation of state on J) with optional Newtonian viscosity.

    pressure  p = K (1/J - 1)             ->  Kirchhoff tau_p = -J p I = K (J - 1) I
    viscosity tau_v = J mu_v (C + C^T - 2/3 tr(C) I)   (C, the APIC affine matrix, is grad v)
F is reset to J^(1/3) I every substep (a fluid keeps no shear memory), so Jp is unused (1).
Limits: wave speed c = sqrt(K / rho); explicit viscosity needs dt < rho dx^2 / (6 mu_v).
"""
from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from crosshand.sim.backend import ti
from crosshand.sim.materials.base import DENSITY_BOUNDS, Material
from crosshand.sim.params import param


@Material.register("fluid")
@dataclass
class WeaklyCompressibleFluid(Material):
    density: float = param(1000.0, "kg/m^3", bounds=DENSITY_BOUNDS)
    # K (water's 2.2e9 would need a tiny dt; weakly compressible)
    bulk_modulus: float = param(2.0e5, "Pa", bounds=(0.0, 1e12), doc="bulk modulus K")
    viscosity: float = param(0.0, "Pa s", bounds=(0.0, 1e9), doc="dynamic viscosity mu_v")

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
