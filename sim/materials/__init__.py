"""Materials (an extension point): one dataclass per constitutive model, see base.py and README.md.

Importing this package imports taichi (the `@ti.func` hooks), not `import sim`.
"""
from __future__ import annotations

from crosshand.sim.materials.base import Material, lame
from crosshand.sim.materials.drucker_prager import DruckerPrager
from crosshand.sim.materials.elastic import FixedCorotated
from crosshand.sim.materials.fluid import WeaklyCompressibleFluid
from crosshand.sim.materials.von_mises import VonMises

__all__ = ["Material", "FixedCorotated", "VonMises", "DruckerPrager", "WeaklyCompressibleFluid", "lame",
           "material_class"]


def material_class(key: str) -> type[Material]:
    """The registered class for `key` (plug-ins from entry points `crosshand.materials` included)."""
    from crosshand.core.registry import check_choice, load_entry_points

    if key not in Material.get_known_choices():
        load_entry_points("crosshand.materials")
    return check_choice(Material, "material", key)
