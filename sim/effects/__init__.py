"""Effects (an extension point): gravity, walls, damping, adhesion, colliders, and yours.

See base.py for the contract and README.md for the recipe. Importing this package imports taichi
(the `@ti.func` hooks), not `import sim`. Colliders live in `crosshand.sim.effects.colliders` and register
themselves when imported (this package imports them if present).
"""
from __future__ import annotations

import importlib.util

from crosshand.sim.effects.base import Effect
from crosshand.sim.effects.forces import Damping, Gravity
from crosshand.sim.effects.walls import Adhesion, Boundary

if importlib.util.find_spec("crosshand.sim.effects.colliders") is not None:
    import crosshand.sim.effects.colliders  # noqa: F401  (registers the collider effects)

__all__ = ["Effect", "Gravity", "Damping", "Boundary", "Adhesion", "effect_class"]


def effect_class(key: str) -> type[Effect]:
    """The registered class for `key` (plug-ins from entry points `crosshand.effects` included)."""
    from crosshand.core.registry import check_choice, load_entry_points

    if key not in Effect.get_known_choices():
        load_entry_points("crosshand.effects")
    return check_choice(Effect, "effect", key)
