"""Fixed-corotated hyperelasticity (Stomakhin et al. 2012): no plasticity.

    tau = 2 mu (F - R) F^T + lambda J (J - 1) I,   F = R S (polar), J = det F
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from crosshand.sim.backend import ti
from crosshand.sim.materials.base import DENSITY_BOUNDS, E_BOUNDS, NU_BOUNDS, Material, lame, p_wave_speed
from crosshand.sim.params import param


@Material.register("fixed_corotated")
@dataclass
class FixedCorotated(Material):
    density: float = param(1000.0, "kg/m^3", bounds=DENSITY_BOUNDS)
    E: float = param(1.0e5, "Pa", bounds=E_BOUNDS, doc="Young's modulus")
    nu: float = param(0.3, "-", bounds=NU_BOUNDS, doc="Poisson ratio")
    DERIVED: ClassVar[tuple[str, ...]] = ("mu", "la")  # Lame parameters per scene [Pa], host side

    def derive(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        mu, la = lame(values["E"], values["nu"])
        return {"mu": mu, "la": la}

    def wave_speed(self) -> np.ndarray:
        return p_wave_speed(self.value("E"), self.value("nu"), self.value("density"))

    @ti.func
    def stress(self, F, Jp, b):
        mu = self.drv.mu[b]
        la = self.drv.la[b]
        U, S, V = ti.svd(F)
        R = U @ V.transpose()
        J = S[0, 0] * S[1, 1] * S[2, 2]
        return 2.0 * mu * (F - R) @ F.transpose() + ti.Matrix.identity(ti.f32, 3) * (la * J * (J - 1.0))
