"""Which hand links touch the material: particles near the link, or a real push, not any reaction.

Definition. Link l of scene b is **in contact** at the end of a physics step when
  * an active material particle lies within the contact distance d_c of the surface of one of l's
    collider shapes (signed distance phi < d_c, negative inside), d_c = `coupling.contact_distance`,
    by default the colliders' contact layer (`skin`, dx / 2): where the particle guard and the grid
    projection act on a particle at the surface; or
  * the material's reaction on l over the last physics step exceeds `coupling.contact_force`
    (default 0.05 N, 5% of the weight of a 4 cm cube of the default plasticine).

Why not "any reaction". A collider acts on every grid node with mass inside its contact layer,
and a node has mass from particles up to 1.5 dx away (the quadratic B-spline stencil), so a link
approaching the dough picks up reactions before any particle reaches it: mN while the link is a
cell away (a PalmPress of the audit: mN forces 100 steps before the first particle came within
dx / 2). Those stay in the two-way force; they are not "touching".

Why the force clause. On a coarse grid the same stencil makes the material yield to a link about a
cell before its particles reach the surface: a Leap FingersPinch on the 1 cm tiny preset pushed
the dough with 0.7-1.8 N while no particle came closer than 7.8 mm (> dx / 2 = 5 mm), the approach
before it stayed under 0.03 N. That is contact as the simulated physics has it (the dough moves
with the finger), and the flag must say so; 0.05 N lies between the two regimes.

The gap (per link, the smallest phi over the particles near it; +inf where none is within a shape's
bounding sphere plus d_c) is kept with the flags, so a replay that agrees to a positional tolerance
can state which flags may legitimately differ.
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
