"""Effects (an extension point): gravity, walls, damping, adhesion, colliders, and yours.

See base.py for the contract and README.md for the recipe. Importing this package does not import
taichi (the `@ti.func` hooks reach taichi when a solver compiles them). Colliders live in `crosshand.sim.effects.colliders` and register
themselves when imported (this package imports them if present).
"""
from __future__ import annotations

import importlib.util

from crosshand.sim.effects.base import EFFECTS, Effect
from crosshand.sim.effects.forces import Damping, Gravity
from crosshand.sim.effects.walls import Adhesion, Boundary
from crosshand.sim.effects.collider_adhesion import ColliderAdhesion

if importlib.util.find_spec("crosshand.sim.effects.colliders") is not None:
    import crosshand.sim.effects.colliders  # noqa: F401  (registers the collider effects)

__all__ = ["EFFECTS", "Effect", "Gravity", "Damping", "Boundary", "Adhesion", "ColliderAdhesion", "effect_class"]


def effect_class(key: str) -> type[Effect]:
    """The registered class for `key` (plug-ins from entry points `crosshand.effects` included)."""
    return EFFECTS.get(key)
