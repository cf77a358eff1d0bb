"""The lagged part of the two-way coupling, as typed state (saved and restored with the env)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class CouplingState:
    """The MPM reaction of the last physics step, which the next SAPIEN step applies to the links,
    and the geometric contact of the last measurement (crosshand.sim.coupling.contact)."""

    force: np.ndarray    # [B, L, 3] N, at each link's centre of mass
    torque: np.ndarray   # [B, L, 3] N m, about each link's centre of mass
    contact: np.ndarray  # [B, L] bool: a particle within the contact distance of the link's surface
    gap: Optional[np.ndarray] = None  # [B, L] m: smallest particle signed distance to the link (+inf: none near)

    def __post_init__(self) -> None:
        if self.gap is None:
            self.gap = np.full(np.shape(self.contact), np.inf)

    @staticmethod
    def zeros(batch: int, n_links: int) -> "CouplingState":
        return CouplingState(np.zeros((batch, n_links, 3)), np.zeros((batch, n_links, 3)),
                             np.zeros((batch, n_links), bool), np.full((batch, n_links), np.inf))

    def copy(self) -> "CouplingState":
        return CouplingState(self.force.copy(), self.torque.copy(), self.contact.copy(), self.gap.copy())
