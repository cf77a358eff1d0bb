"""Colliders: rigid shapes (analytic SDF primitives and baked mesh SDFs) that move every substep,
with Coulomb friction and accumulated reaction force and torque, for two-way coupling.

Importing registers the effect `colliders` (imports taichi).
See README.md for conventions and the coupling recipe.
"""
from crosshand.sim.effects.colliders.effect import Colliders, project_velocity
from crosshand.sim.effects.colliders.shapes import KINDS, ShapeSpec

__all__ = ["Colliders", "ShapeSpec", "KINDS", "project_velocity"]
