"""Which hand links touch the material: a geometric definition, not the grid's momentum exchange.

Definition. Link l of scene b is **in contact** at the end of a physics step when at least one
active material particle lies within the contact distance d_c of the surface of one of l's
collider shapes (its signed distance phi < d_c, negative inside). d_c is `coupling.contact_distance`,
by default dx / 2: the thickness of the colliders' contact layer (`skin`), the distance at which
the particle guard and the grid projection first act on a particle that is itself at the surface.

Why not the reaction impulse. A collider acts on every grid node with mass inside its contact
layer, and a node has mass from particles up to ~2 dx away (the quadratic B-spline stencil), so a
link approaching the dough picks up mN reactions one to two cells before any particle reaches it
(a PalmPress measured mN forces 100 steps before the first particle came within dx / 2). Those
reactions are real momentum exchange of the discretisation and stay in the two-way force; they are
not what the world model and the planner mean by "the hand touches the object".

The gap (per link, the smallest phi over the particles near it; +inf where none is within a shape's
bounding sphere plus d_c) is kept with the flags, so a replay that agrees to a positional tolerance
can state which flags may legitimately differ: those whose gap lies within that tolerance of d_c.
Cost: host numpy, once per control step (the env measures at the last physics step), a bounding
sphere test per shape and particle, then the shape's SDF at the candidates only.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from crosshand.core.frames import quat_to_matrix

if TYPE_CHECKING:
    from crosshand.sim.effects.colliders import Colliders


def shape_sdf_local(spec, bake, local: np.ndarray) -> np.ndarray:
    """Signed distance [n] of points in a shape's frame [n, 3] (mesh: its baked grid, +inf outside
    the baked box, which is padded by at least the contact layer)."""
    from crosshand.sim.coupling.inspect import _sdf_analytic

    if spec.kind != "mesh":
        return _sdf_analytic(spec.kind, local, spec)
    out = np.full(len(local), np.inf)
    inside = np.all((local >= bake.origin) & (local <= bake.upper), axis=1)
    if inside.any():
        out[inside] = bake.sample(local[inside])
    return out


class LinkContact:
    """Per-link gaps and contact flags of one collider set (shapes of a LinkColliders, in order)."""

    def __init__(self, specs: list, bakes: list, shape_link: np.ndarray, n_links: int):
        self.specs = list(specs)
        it = iter(bakes)
        self.bakes = [next(it) if s.kind == "mesh" else None for s in self.specs]
        self.radius = np.array([b.bounding_radius if b is not None else s.bounding_radius()
                                for s, b in zip(self.specs, self.bakes)], np.float64)
        self.shape_link = np.asarray(shape_link, np.int64)
        self.n_links = int(n_links)

    @staticmethod
    def of_effect(effect: "Colliders", shape_link: np.ndarray, n_links: int) -> "LinkContact":
        return LinkContact(effect.shapes, list(effect.bakes), shape_link, n_links)

    def gaps(self, position: np.ndarray, quaternion: np.ndarray, x: np.ndarray, active: np.ndarray,
             reach: float) -> np.ndarray:
        """[B, L] smallest signed distance of an active particle to each link's surface; particles
        farther than `reach` outside a shape's bounding sphere are not evaluated (+inf if none is
        nearer). position [B, S, 3], quaternion [B, S, 4]: shape poses; x [B, N, 3]; active [B, N]."""
        B = len(x)
        out = np.full((B, self.n_links), np.inf)
        R = quat_to_matrix(np.asarray(quaternion, np.float64))  # [B, S, 3, 3]
        for b in range(B):
            pts = np.asarray(x[b], np.float64)[np.asarray(active[b], bool)]
            if len(pts) == 0:
                continue
            for s, spec in enumerate(self.specs):
                d = pts - position[b, s]
                if np.isfinite(self.radius[s]):
                    near = np.einsum("ij,ij->i", d, d) < (self.radius[s] + reach) ** 2
                    if not near.any():
                        continue
                    d = d[near]
                phi = shape_sdf_local(spec, self.bakes[s], d @ R[b, s])  # R^T (x - p), row form
                if len(phi):
                    li = self.shape_link[s]
                    out[b, li] = min(out[b, li], float(phi.min()))
        return out
