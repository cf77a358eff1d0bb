"""Body forces on the grid: gravity and viscous damping (STAGE grid, ORDER 0: before walls)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.sim.backend import ti
from crosshand.sim.effects.base import Effect
from crosshand.sim.params import param


@Effect.register("gravity")
@dataclass
class Gravity(Effect):
    """v += dt g d / |d|: magnitude g [m/s^2] along direction d (any length, normalised, so a fitted
    tilt stays a direction). Off: g = 0. The acceleration vector g d / |d| is derived per scene on the
    host (`drv.accel`), not per grid node."""

    g: float = param(9.81, "m/s^2", off=0.0, doc="magnitude of the acceleration")
    direction: tuple[float, float, float] = param((0.0, 0.0, -1.0), "-", doc="direction (any length)")

    DERIVED: ClassVar[tuple[str, ...]] = ("accel",)

    def derive(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        d = values["direction"]  # [B, 3]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            accel = np.where(n > 0.0, values["g"][..., None] * d / np.where(n > 0.0, n, 1.0), 0.0)
        return {"accel": accel}

    def validate(self) -> None:
        super().validate()
        if len(self.direction) != 3 or float(np.linalg.norm(self.direction)) == 0.0:
            raise ConfigError(f"gravity.direction must be a non-zero 3-vector, got {list(self.direction)}")

    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        return v + dt * self.drv.accel[b]


@Effect.register("damping")
@dataclass
class Damping(Effect):
    """Viscous (linear drag) damping of the material's velocity, dv/dt = -rate v, integrated exactly:
    v *= exp(-rate dt). Off: rate = 0.

    It is a drag relative to the world frame (not to walls or colliders), applied to the grid
    velocity after gravity (both ORDER 0: config order, gravity first in every preset) and before
    walls and colliders (ORDER 100). So at rest it carries part of the weight: at the floor's nodes
    it shrinks the downward velocity the floor would have removed, and on the nodes above them the
    resting material's small node velocities; the floor's reaction falls short of the weight by
    about DAMPING_DEFICIT rate dt (a fluid at rest, rate 20/s, dt 2e-4 s: 1.4%). Ordered after the
    walls (`after: [floor]` in the config) the shortfall is DAMPING_DEFICIT_AFTER_WALLS rate dt
    (1%): smaller, not zero (tests/sim/effects/test_effects_walls.py). Material moving with a
    collider is slowed too."""

    # (1 - floor reaction / weight) / (rate dt) at rest, measured: before / after the walls
    DAMPING_DEFICIT: ClassVar[float] = 3.5
    DAMPING_DEFICIT_AFTER_WALLS: ClassVar[float] = 2.5

    rate: float = param(1.0, "1/s", bounds=(0.0, 1e9), off=0.0, doc="drag rate")

    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        return v * ti.exp(-self.prm.rate[b] * dt)
