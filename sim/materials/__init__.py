"""Materials (an extension point): one dataclass per constitutive model, see base.py and README.md.

Importing this package does not import taichi: the `@ti.func` hooks are handed to taichi when a
solver compiles them (crosshand.sim.backend.ti), so configs decode without it.
"""
from __future__ import annotations

from crosshand.sim.materials.base import MATERIALS, Material, lame
from crosshand.sim.materials.drucker_prager import DruckerPrager
from crosshand.sim.materials.elastic import FixedCorotated
from crosshand.sim.materials.fluid import WeaklyCompressibleFluid
from crosshand.sim.materials.von_mises import VonMises

__all__ = ["MATERIALS", "Material", "FixedCorotated", "VonMises", "DruckerPrager", "WeaklyCompressibleFluid", "lame",
           "material_class"]


def material_class(key: str) -> type[Material]:
    """The registered class for `key` (plug-ins from entry points `crosshand.materials` included)."""
    return MATERIALS.get(key)
