"""Fixed-corotated hyperelasticity (Stomakhin et al. 2012): no plasticity.

    tau = 2 mu (F - R) F^T + lambda J (J - 1) I,   F = R S (polar), J = det F
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import taichi as ti

from crosshand.sim.materials.base import Material, lame, p_wave_speed


@Material.register_subclass("fixed_corotated")
@dataclass
class FixedCorotated(Material):
    density: float = 1000.0          # [kg/m^3]
    E: float = 1.0e5                 # Young's modulus [Pa]
    nu: float = 0.3                  # Poisson ratio [-]

    PARAMS: ClassVar[tuple[str, ...]] = ("density", "E", "nu")
    UNITS: ClassVar[dict[str, str]] = {"density": "kg/m^3", "E": "Pa", "nu": "-"}
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"density": (1e-6, 1e6), "E": (0.0, 1e12),
                                                        "nu": (-0.99, 0.499)}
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
