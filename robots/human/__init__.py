"""The project's articulated adult right human hand, generated as URDF + meshes at build time.

Importing this package registers the `human` hand generator (crosshand.robots.registry); heavy libraries
(trimesh) are imported only when a hand is built.
"""
from crosshand.robots.human.generator import human_description  # noqa: F401  (registers "human")
