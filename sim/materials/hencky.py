"""Elastoplastic materials built on St. Venant-Kirchhoff in Hencky strain (Klar et al. 2016):
tau = U diag(2 mu eps + lambda tr(eps)) U^T with eps = log(singular values of F).

A subclass supplies only its return mapping in principal log strains,
`return_map(eps_trial, Jp, b) -> (eps, Jp)`, and derives `mu` and `la` per scene (see `derive`);
project, stress and update are shared, and update uses one SVD for the mapping and the stress.

A return mapping that depends on direction or on the particle overrides instead
`return_map_in_frame(eps, Jp, U, V, b, p) -> (eps, Jp)`: F_trial = U diag(exp(eps)) V^T, so
column k of V is the k-th principal direction in the material's rest frame and column k of U the
same direction in the world (a fibre along a rest direction a0 sees the stretches through V^T a0);
p indexes the per-particle inputs (self.particles.x0[b, p], .particle_param[b, p]). The default
calls return_map, so isotropic models write only that.
"""
from __future__ import annotations

from dataclasses import dataclass

from crosshand.sim.backend import ti
from crosshand.sim.materials.base import Material, compose, hencky_stress, svd_log_strain


@dataclass
class HenckyPlastic(Material):
    @ti.func
    def return_map(self, eps, Jp, b):
        raise NotImplementedError

    @ti.func
    def return_map_in_frame(self, eps, Jp, U, V, b, p):
        return self.return_map(eps, Jp, b)

    @ti.func
    def project(self, F_trial, Jp, b):
        U, V, eps = svd_log_strain(F_trial)
        new_eps, Jp_new = self.return_map(eps, Jp, b)
        return compose(U, ti.exp(new_eps), V), Jp_new

    @ti.func
    def stress(self, F, Jp, b):
        U, V, eps = svd_log_strain(F)
        return hencky_stress(U, eps, self.drv.mu[b], self.drv.la[b])

    @ti.func
    def update(self, F_trial, C, Jp, b):
        U, V, eps = svd_log_strain(F_trial)
        new_eps, Jp_new = self.return_map(eps, Jp, b)
        return compose(U, ti.exp(new_eps), V), Jp_new, hencky_stress(U, new_eps, self.drv.mu[b], self.drv.la[b])

    @ti.func
    def update_particle(self, F_trial, C, Jp, b, p):
        U, V, eps = svd_log_strain(F_trial)
        new_eps, Jp_new = self.return_map_in_frame(eps, Jp, U, V, b, p)
        return compose(U, ti.exp(new_eps), V), Jp_new, hencky_stress(U, new_eps, self.drv.mu[b], self.drv.la[b])
