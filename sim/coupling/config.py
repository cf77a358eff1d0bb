"""Settings of the two-way hand <-> MPM coupling (see README.md in this folder for the recipe)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from crosshand.core.errors import ConfigError


@dataclass
class CouplingConfig:
    friction: float = 0.5            # Coulomb coefficient hand <-> material [-] (.inf: sticky)
    two_way: bool = True             # False: the material does not push back (one-way, for comparison)
    max_force: float = 200.0         # clamp of the force one link receives [N] (a safety net, see README)
    max_torque: float = 20.0         # clamp of the torque about a link's centre of mass [N m]
    relaxation: float = 1.0          # applied = r * new + (1 - r) * previous applied, r in (0, 1]
    contact_distance: Optional[float] = None  # a link is "in contact" when a particle is this close to its surface [m]; None: dx / 2 (contact.py)
    contact_force: float = 0.05      # ... or when the material pushes it with more than this [N] (contact.py)
    skin: Optional[float] = None     # collider contact layer [m]; None: dx / 2 (crosshand.sim.effects.colliders)
    guard: bool = True               # particle-stage no-tunnelling projection
    sdf_spacing: Optional[float] = None  # node spacing of the baked convex-piece SDFs [m]; None: dx / 2

    def validate(self) -> None:
        if math.isnan(self.friction) or self.friction < 0:
            raise ConfigError(f"coupling.friction must be >= 0 (.inf: sticky), got {self.friction}")
        if not (self.max_force > 0 and self.max_torque > 0):
            raise ConfigError(f"coupling.max_force [N] and coupling.max_torque [N m] must be > 0, got "
                              f"{self.max_force}, {self.max_torque}")
        if not 0.0 < self.relaxation <= 1.0:
            raise ConfigError(f"coupling.relaxation must lie in (0, 1], got {self.relaxation}")
        if self.contact_distance is not None and not (math.isfinite(self.contact_distance) and self.contact_distance >= 0):
            raise ConfigError(f"coupling.contact_distance must be a length >= 0 [m] (or null: dx / 2), got "
                              f"{self.contact_distance}")
        if not (math.isfinite(self.contact_force) and self.contact_force >= 0):
            raise ConfigError(f"coupling.contact_force must be a force >= 0 [N], got {self.contact_force}")
        if self.skin is not None and not self.skin >= 0:
            raise ConfigError(f"coupling.skin must be >= 0 [m], got {self.skin}")
        if self.sdf_spacing is not None and not self.sdf_spacing > 0:
            raise ConfigError(f"coupling.sdf_spacing must be > 0 [m], got {self.sdf_spacing}")
