"""Small standard scenes for tests and examples.

Taichi compiles a solver's kernels once per static model and the solver reuses them (engine pool),
so tests that share `lab_config()` and the same (B, N) pay for one compilation. Vary behaviour with
`set_param` / `set_active`, not with new configs.
"""
from __future__ import annotations

import numpy as np

from crosshand.sim.effects import Adhesion, Boundary, Damping, Gravity
from crosshand.sim.materials import FixedCorotated, VonMises
from crosshand.sim.mpm.config import GridConfig, SolverConfig, StabilityConfig
from crosshand.sim.mpm.particles import ParticleSet, assemble_state, sample_box
from crosshand.sim.mpm.state import MPMState

LAB_N = 1024          # particle capacity of lab scenes
LAB_DX = 0.01         # [m]
LAB_RES = 24          # nodes per axis: domain 0 .. 0.23 m, walls at 0.03 and 0.20 m


def lab_config(dt: float = 2e-4, check_every: int = 50) -> SolverConfig:
    """Two materials (a soft elastic solid 'elastic', the default plasticine 'plasticine') and five
    effects: gravity; damping (inactive); a Coulomb floor 'floor' (mu 0.5); adhesion to the floor
    (inactive; it reads the floor's per-scene lo / hi); frictionless side walls and ceiling 'walls'."""
    return SolverConfig(
        grid=GridConfig(res=(LAB_RES,) * 3, dx=LAB_DX, lo=(0.0, 0.0, 0.0), padding=3),
        dt=dt,
        materials={"elastic": FixedCorotated(density=1000.0, E=2.0e4, nu=0.3), "plasticine": VonMises()},
        effects={"gravity": Gravity(), "damping": Damping(rate=5.0, active=False),
                 "floor": Boundary(faces=["z-"], mode="friction", friction=0.5),
                 "adhesion": Adhesion(faces=["z-"], traction=200.0, active=False, boundary="floor"),
                 "walls": Boundary(faces=["x-", "x+", "y-", "y+", "z+"], mode="slip")},
        stability=StabilityConfig(check_every=check_every))


def block_state(scenes: list[list[dict]], config: SolverConfig, n_particles: int = LAB_N,
                spacing: float | None = None, jitter: float = 0.0, seed: int = 0) -> MPMState:
    """scenes: per scene a list of {center, size, material, velocity} boxes."""
    rng = np.random.default_rng(seed)
    s = spacing or config.grid.dx / 2
    sets = []
    for bodies in scenes:
        sets.append([ParticleSet(*sample_box(b["center"], b["size"], s, jitter, rng), material=b["material"],
                                 velocity=tuple(b.get("velocity", (0.0, 0.0, 0.0))))
                     for b in bodies])
    return assemble_state(sets, config.materials, n_particles=n_particles)
