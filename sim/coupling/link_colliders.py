"""The MPM colliders of a hand: one collider shape per convex piece (or URDF primitive) of every
link's collision geometry, the same pieces SAPIEN collides with (crosshand.robots.convex).

URDF primitives (box, sphere, cylinder, capsule) become the analytic SDF kinds; mesh geometry
becomes its convex pieces (coacd, or one hull each with `method="hull"`), each baked into a mesh
SDF (crosshand.sim.sdf). A convex piece is re-centred on its bounding-box centre so the collider's bounding
sphere, which gates the per-node SDF evaluation and enters the CFL speed bound |v| + |w| r, is tight.
Convex pieces are watertight, so no open-mesh sign ambiguity arises (many decimated link meshes
are open).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np

from crosshand.core.errors import AssetError

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand
    from crosshand.sim.effects.colliders.shapes import ShapeSpec


@dataclass
class LinkColliders:
    shapes: list["ShapeSpec"]    # S collider shapes (initial pose: identity; the coupling moves them)
    shape_link: np.ndarray       # [S] int64, link index (into link_names) of each shape
    shape_in_link: np.ndarray    # [S, 4, 4] shape frame in its link frame
    link_names: list[str]

    @property
    def n_shapes(self) -> int:
        return len(self.shapes)

    @property
    def n_links(self) -> int:
        return len(self.link_names)

    def shape_poses(self, link_poses: np.ndarray) -> np.ndarray:
        """World link poses [B, L, 4, 4] -> world shape frames [B, S, 4, 4]."""
        return link_poses[:, self.shape_link] @ self.shape_in_link[None]


def _translation(t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def link_colliders(hand: "Hand", method: str = "coacd", mu: float = 0.5,
                   sdf_spacing: Optional[float] = None) -> LinkColliders:
    """Collider shapes of every link of `hand` (links without collision geometry get none)."""
    from crosshand.robots.convex import link_collision_shapes
    from crosshand.sim.effects.colliders.shapes import ShapeSpec

    shapes, owner, local = [], [], []
    for li, name in enumerate(hand.link_names):
        for k, cs in enumerate(link_collision_shapes(hand.urdf.links[name], method)):
            label = f"{name}/{k}"
            if cs.kind == "box":
                spec = ShapeSpec(kind="box", name=label, half_extents=tuple(float(x) / 2 for x in cs.size), mu=mu, group=name)
                T = cs.pose
            elif cs.kind == "sphere":
                spec = ShapeSpec(kind="sphere", name=label, radius=float(cs.size[0]), mu=mu, group=name)
                T = cs.pose
            elif cs.kind in ("cylinder", "capsule"):  # URDF: axis along the geometry's z, `length` of the core
                spec = ShapeSpec(kind=cs.kind, name=label, radius=float(cs.size[0]),
                                 half_length=float(cs.size[1]) / 2, mu=mu, group=name)
                T = cs.pose
            elif cs.kind == "convex":
                v = np.asarray(cs.part.vertices, np.float64)
                c = 0.5 * (v.min(0) + v.max(0))
                spec = ShapeSpec.from_arrays(v - c, cs.part.faces, name=label, mu=mu, spacing=sdf_spacing, group=name)
                T = cs.pose @ _translation(c)
            else:
                raise AssetError(f"hand {hand.uid}: link {name!r}: collision shape kind {cs.kind!r} has no collider")
            shapes.append(spec)
            owner.append(li)
            local.append(T)
    if not shapes:
        raise AssetError(f"hand {hand.uid}: no link has collision geometry; the MPM coupling needs some")
    return LinkColliders(shapes, np.asarray(owner, np.int64), np.asarray(local, np.float64), list(hand.link_names))
