"""Von Mises elastoplasticity in Hencky strain: the plasticine model (the default material).

Elastic law: St. Venant-Kirchhoff in Hencky strain, tau = U diag(2 mu eps + lambda tr(eps)) U^T with
eps = log(singular values of F) (Klar et al. 2016; PlasticineLab uses the same model).

Yield convention (stated once, tested by the uniaxial compression test):
    sigma_y is the UNIAXIAL yield stress. The yield surface is ||dev tau||_F <= sqrt(2/3) sigma_y(eps_p)
    with linear isotropic hardening sigma_y(eps_p) = yield_stress + hardening * eps_p, eps_p the
    accumulated equivalent plastic strain (stored in Jp). Under uniaxial stress tau = diag(s, 0, 0),
    ||dev tau|| = sqrt(2/3) |s|, so frictionless uniaxial compression plateaus at |s| = sigma_y.
Rate-dependent yield (off value viscosity = 0): a linear overstress (Perzyna/Bingham) law,
    sigma_y = yield_stress + hardening * eps_p + viscosity * d(eps_p)/dt,
    with d(eps_p)/dt = (increment of eps_p in the substep) / dt, solved implicitly in the same
    radial return; steady uniaxial flow at axial strain rate r plateaus at sigma_y + viscosity |r|.
Return mapping (radial, exact for this model because dev tau is linear in dev eps):
    f = 2 mu ||dev eps_tr|| - sqrt(2/3) (yield_stress + hardening eps_p);  if f > 0:
        dgamma = f / (2 mu + 2/3 hardening + 2/3 viscosity / dt)
        eps    = eps_tr - dgamma dev eps_tr / ||dev eps_tr||      (volume, tr eps, unchanged)
        eps_p += sqrt(2/3) dgamma

Default parameters (SI): density 1500 kg/m^3 (modelling clays / Plasticine are 1.4-1.8 g/cm^3);
E = 2e5 Pa, nu = 0.3, sigma_y = 5e3 Pa: inside the ranges the project brief gives for soft
modelling clay (E 1e5-1e6 Pa, sigma_y 1e3-1e4 Pa), chosen at the soft end so a 32^3-cell demo runs
at dt ~ 1e-4 s (P-wave speed sqrt((lambda + 2 mu)/rho) = 13.4 m/s). They are placeholders until fitted
to measurements (diagnosis refits them).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from crosshand.sim.backend import ti
from crosshand.sim.materials.base import DENSITY_BOUNDS, E_BOUNDS, NU_BOUNDS, Material, lame, p_wave_speed
from crosshand.sim.materials.hencky import HenckyPlastic
from crosshand.sim.params import param

SQRT_2_3 = float(np.sqrt(2.0 / 3.0))


@Material.register("von_mises")
@dataclass
class VonMises(HenckyPlastic):
    density: float = param(1500.0, "kg/m^3", bounds=DENSITY_BOUNDS)
    E: float = param(2.0e5, "Pa", bounds=E_BOUNDS, doc="Young's modulus")
    nu: float = param(0.3, "-", bounds=NU_BOUNDS, doc="Poisson ratio")
    yield_stress: float = param(5.0e3, "Pa", bounds=(0.0, 1e12), doc="uniaxial initial yield stress sigma_y")
    hardening: float = param(0.0, "Pa", bounds=(0.0, 1e12), doc="linear hardening modulus d sigma_y / d eps_p")
    viscosity: float = param(0.0, "Pa s", bounds=(0.0, 1e12),
                             doc="rate-dependent yield d sigma_y / d(eps_p rate); 0 = off")
    INITIAL_JP: ClassVar[float] = 0.0
    JP_MEANING: ClassVar[str] = "accumulated equivalent plastic strain eps_p (0 at rest)"
    # per scene, from E, nu, hardening, viscosity and the substep dt (host side, once per set_param):
    # Lame mu, lambda [Pa] and 1 / (2 mu + 2/3 hardening + 2/3 viscosity / dt) [1/Pa], the divisor
    DERIVED: ClassVar[tuple[str, ...]] = ("mu", "la", "return_scale")

    def resolve(self, info) -> None:
        self._dt = float(info.dt)  # the rate term's substep (an engine rebuilt for a new dt re-resolves)

    def derive(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        mu, la = lame(values["E"], values["nu"])
        denom = 2.0 * mu + (2.0 / 3.0) * (values["hardening"] + values["viscosity"] / self._dt)
        with np.errstate(divide="ignore"):  # E = 0 = hardening: never yields (f <= 0), any value works
            scale = np.where(denom > 0.0, 1.0 / np.where(denom > 0.0, denom, 1.0), 0.0)
        return {"mu": mu, "la": la, "return_scale": scale}

    def wave_speed(self) -> np.ndarray:
        return p_wave_speed(self.value("E"), self.value("nu"), self.value("density"))

    @ti.func
    def return_map(self, eps, eps_p, b):
        mu = self.drv.mu[b]
        dev = eps - eps.sum() / 3.0
        dev_norm = dev.norm()
        sigma_y = self.prm.yield_stress[b] + self.prm.hardening[b] * eps_p
        f = 2.0 * mu * dev_norm - SQRT_2_3 * sigma_y
        if f > 0.0 and dev_norm > 1e-12:
            dgamma = f * self.drv.return_scale[b]
            eps -= dgamma / dev_norm * dev
            eps_p += SQRT_2_3 * dgamma
        return eps, eps_p
