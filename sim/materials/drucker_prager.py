"""Drucker-Prager elastoplasticity for dry sand (Klar et al. 2016, "Drucker-Prager elastoplasticity
for sand animation", SIGGRAPH; return mapping of their Algorithm 2, without hardening).

Elastic law: St. Venant-Kirchhoff in Hencky strain (as von Mises). With eps = log(sig), tr = sum eps,
eps_hat = eps - tr/3 and alpha = sqrt(2/3) 2 sin(phi) / (3 - sin(phi)) (phi the friction angle):
    tr > 0 (expansion) or eps_hat = 0      -> project to the cone tip: eps = 0 (sand carries no tension)
    dgamma = ||eps_hat|| + (3 lambda + 2 mu) / (2 mu) tr alpha
    dgamma <= 0                            -> inside the cone: elastic
    otherwise                              -> eps = eps - dgamma eps_hat / ||eps_hat||
Jp records the plastic volume ratio det(F_trial) / det(F) accumulated (1 at rest; > 1 where the
material dilated through tip projections).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from crosshand.sim.backend import ti
from crosshand.sim.materials.base import DENSITY_BOUNDS, E_BOUNDS, NU_BOUNDS, Material, lame, p_wave_speed
from crosshand.sim.materials.hencky import HenckyPlastic
from crosshand.sim.params import param


@Material.register("drucker_prager")
@dataclass
class DruckerPrager(HenckyPlastic):
    # Klar et al. 2016 sand: rho 2200 kg/m^3, E 3.537e5 Pa, nu 0.3 (soft, for a usable dt)
    density: float = param(2200.0, "kg/m^3", bounds=DENSITY_BOUNDS)
    E: float = param(3.537e5, "Pa", bounds=E_BOUNDS, doc="Young's modulus")
    nu: float = param(0.3, "-", bounds=NU_BOUNDS, doc="Poisson ratio")
    friction_angle: float = param(30.0, "deg", bounds=(0.0, 89.0), doc="internal friction angle phi")
    JP_MEANING: ClassVar[str] = "accumulated plastic volume ratio (1 at rest)"
    # per scene (host side, once per set_param): Lame mu, lambda [Pa] and the cone coefficient
    # (3 lambda + 2 mu) / (2 mu) alpha of dgamma = ||eps_hat|| + cone tr(eps)
    DERIVED: ClassVar[tuple[str, ...]] = ("mu", "la", "cone")

    def derive(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        mu, la = lame(values["E"], values["nu"])
        s = np.sin(np.deg2rad(values["friction_angle"]))
        alpha = np.sqrt(2.0 / 3.0) * 2.0 * s / (3.0 - s)
        with np.errstate(divide="ignore", invalid="ignore"):  # E = 0: no stress, the cone is moot
            cone = np.where(mu > 0.0, (3.0 * la + 2.0 * mu) / np.where(mu > 0.0, 2.0 * mu, 1.0) * alpha, 0.0)
        return {"mu": mu, "la": la, "cone": cone}

    def wave_speed(self) -> np.ndarray:
        return p_wave_speed(self.value("E"), self.value("nu"), self.value("density"))

    @ti.func
    def return_map(self, eps, Jp, b):
        tr = eps.sum()
        eps_hat = eps - tr / 3.0
        hat_norm = eps_hat.norm()
        out = eps
        if tr >= 0.0 or hat_norm < 1e-12:
            out = ti.Vector([0.0, 0.0, 0.0])
        else:
            dgamma = hat_norm + self.drv.cone[b] * tr
            if dgamma > 0.0:
                out = eps - dgamma / hat_norm * eps_hat
        # Jp tracks the volume the plastic flow removed: J_p <- J_p exp(tr eps_trial - tr eps)
        return out, Jp * ti.exp(tr - out.sum())
