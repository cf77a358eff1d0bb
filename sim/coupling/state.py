"""The lagged part of the two-way coupling, as typed state (saved and restored with the env)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class CouplingState:
    """The MPM reaction of the last physics step, which the next SAPIEN step applies to the links,
    and the contact flags it implies."""

    force: np.ndarray    # [B, L, 3] N, at each link's centre of mass
    torque: np.ndarray   # [B, L, 3] N m, about each link's centre of mass
    contact: np.ndarray  # [B, L] bool

    @staticmethod
    def zeros(batch: int, n_links: int) -> "CouplingState":
        return CouplingState(np.zeros((batch, n_links, 3)), np.zeros((batch, n_links, 3)),
                             np.zeros((batch, n_links), bool))

    def copy(self) -> "CouplingState":
        return CouplingState(self.force.copy(), self.torque.copy(), self.contact.copy())
