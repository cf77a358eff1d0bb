"""The material contract: one dataclass per constitutive model, dispatched at compile time.

A material is a config dataclass (a registry choice: YAML `type: von_mises`) whose `param` fields
(unit, bounds, declared once; see crosshand.sim.params) become per-scene Taichi fields once the solver builds it (`self.prm.<param>[b]`), plus two
`@ti.func` hooks that the P2G kernel inlines for the particles of this material:

    project(F_trial, Jp, b) -> (F, Jp)     plastic return mapping of the trial deformation gradient
                                           F_trial = (I + dt C) F_old; Jp is the material's own scalar
                                           plastic state (its meaning is documented per material)
    stress(F, Jp, b) -> tau                Kirchhoff stress tau = J sigma = P F^T [Pa]

`update(F_trial, C, Jp, b) -> (F, Jp, tau)`: by default project then stress; a material may
override it to share one SVD between the two, or to use the velocity gradient C (viscosity).
`update_particle(F_trial, C, Jp, b, p)` is what the kernel calls (default: `update`): a material
whose law varies from particle to particle overrides it and reads its per-particle inputs,
`self.particles.x0[b, p]` (the particle's position when the state was built [m]) and
`self.particles.particle_param[b, p]` (a per-particle parameter the material defines; its rest
values come from the host hook `particle_init(x0)`, or a ParticleSet's `param`). Units are SI; `wave_speed()` gives the elastic wave speed per scene for the
time-step limit. Kernels never name a material: the solver loops over the scene's materials with
`ti.static` and compares the particle's material id.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from draccus.choice_types import ChoiceType

from crosshand.core.errors import ConfigError
from crosshand.core.registry import Registry, RegistryChoice
from crosshand.sim.backend import ti
from crosshand.sim.params import ParamHost, param

MATERIALS: Registry[type] = Registry("material", entry_point_group="crosshand.materials")

DENSITY_BOUNDS = (1e-6, 1e6)  # [kg/m^3]
E_BOUNDS = (0.0, 1e12)        # Young's modulus [Pa]
NU_BOUNDS = (-0.99, 0.499)    # Poisson ratio [-] (0.5 is incompressible: lambda infinite)


@dataclass
class Material(ParamHost, RegistryChoice, ChoiceType, registry=MATERIALS):
    """Base of all materials. Subclasses: register with `@Material.register("key")`."""

    # rest mass density rho; particle mass = rho * V0
    density: float = param(1000.0, "kg/m^3", bounds=DENSITY_BOUNDS)

    # the rest value of the scalar plastic state Jp (a new particle's); every state built from a
    # material (assemble_state, Solver.empty_state / rest_jp, scenes, envs) takes it from here
    INITIAL_JP: ClassVar[float] = 1.0
    # what Jp means for this material (reports, docs)
    JP_MEANING: ClassVar[str] = "unused (1)"
    # what the per-particle parameter means for this material ("unused": nothing reads it)
    PARTICLE_PARAM_MEANING: ClassVar[str] = "unused"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError for an impossible parameter. Subclasses extend (call super())."""
        for p, (lo, hi) in self.BOUNDS.items():
            if p in self.PARAMS:
                v = np.asarray(getattr(self, p), dtype=float)
                if np.any(v < lo) or np.any(v > hi):
                    raise ConfigError(f"{type(self).__name__}.{p} [{self.UNITS.get(p, '')}] must lie in "
                                      f"[{lo}, {hi}], got {getattr(self, p)}")

    # ---- host side --------------------------------------------------------------------------
    def wave_speed(self) -> np.ndarray:
        """Fastest elastic wave speed c [m/s] per scene (P-wave sqrt((lambda + 2 mu) / rho))."""
        raise NotImplementedError

    def dt_limit(self, dx: float) -> tuple[np.ndarray, str] | None:
        """An extra time-step limit [s] per scene with its name (e.g. viscosity), or None."""
        return None

    def particle_init(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rest values of new particles at positions x0 [n, 3] m: (Jp [n], particle_param [n]).
        Default: INITIAL_JP and 0 everywhere. Override for a spatially varying material (a hard
        skin over a soft core: the parameter from the position)."""
        n = len(x0)
        return np.full(n, type(self).INITIAL_JP), np.zeros(n)

    def bind_particles(self, particles: Any) -> None:
        """Called by the solver with its particle fields ([B, N] each: x, v, C, F, Jp, vol, mat,
        active, x0, particle_param) before compilation; hooks read them as self.particles.<f>[b, p]."""
        self.particles = particles

    # ---- kernel side ------------------------------------------------------------------------
    @ti.func
    def project(self, F_trial, Jp, b):
        return F_trial, Jp

    @ti.func
    def stress(self, F, Jp, b):
        raise NotImplementedError

    @ti.func
    def update(self, F_trial, C, Jp, b):
        F, Jp_new = self.project(F_trial, Jp, b)
        return F, Jp_new, self.stress(F, Jp_new, b)

    @ti.func
    def update_particle(self, F_trial, C, Jp, b, p):
        return self.update(F_trial, C, Jp, b)


def lame(E, nu):
    """Lame parameters (mu, lambda) [Pa] from Young's modulus E [Pa] and Poisson ratio nu (numpy; the
    built-in materials derive them per scene on the host, see ParamHost.DERIVED; `lame_ti` in kernels)."""
    mu = E / (2.0 * (1.0 + nu))
    la = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return mu, la


@ti.func
def lame_ti(E, nu):
    """`lame` inside kernels."""
    mu = E / (2.0 * (1.0 + nu))
    la = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return mu, la


def p_wave_speed(E: np.ndarray, nu: np.ndarray, rho: np.ndarray) -> np.ndarray:
    mu, la = lame(np.asarray(E, float), np.asarray(nu, float))
    return np.sqrt((la + 2.0 * mu) / np.asarray(rho, float))


@ti.func
def hencky_stress(U, eps, mu, la):
    """Kirchhoff stress of the St. Venant-Kirchhoff model in Hencky strain (Klar et al. 2016):
    tau = U diag(2 mu eps + lambda tr(eps)) U^T, eps = log(singular values of F)."""
    tr = eps.sum()
    d = 2.0 * mu * eps + la * tr
    D = ti.Matrix([[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]])
    return U @ D @ U.transpose()


@ti.func
def svd_log_strain(F):
    """F = U diag(sig) V^T with sig clamped positive; returns U, V, eps = log(sig) (3-vector)."""
    U, S, V = ti.svd(F)
    eps = ti.Vector([ti.log(ti.max(S[0, 0], 1e-6)), ti.log(ti.max(S[1, 1], 1e-6)),
                     ti.log(ti.max(S[2, 2], 1e-6))])
    return U, V, eps


@ti.func
def compose(U, sig, V):
    """U diag(sig) V^T for a 3-vector sig."""
    D = ti.Matrix([[sig[0], 0.0, 0.0], [0.0, sig[1], 0.0], [0.0, 0.0, sig[2]]])
    return U @ D @ V.transpose()
