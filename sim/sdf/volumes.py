"""Many baked signed distance grids in one Taichi field, sampled by trilinear interpolation.

All volumes are concatenated into one flat f32 field (`values`); volume k occupies
values[offset[k] : offset[k] + nx*ny*nz] in C order (i, j, k). One copy serves all B scenes and all
colliders that use the same mesh (bakes with the same cache key are stored once).

Sampling at a local point p:
  inside the baked box: trilinear interpolation of the node values; the gradient is the exact
    gradient of that trilinear interpolant, normalised (the outward normal);
  outside the box: with c the nearest point of the box and a = |p - c|, the value
    sqrt(a^2 + max(phi(c), 0)^2). It is a lower bound of the true distance (for any point m of the
    mesh, which lies in the box, the angle at c between p and m is obtuse because the box is convex,
    so |p - m|^2 >= a^2 + |c - m|^2), i.e. conservative, and continuous with the inside value on
    the box boundary, where phi >= pad > 0 by construction of the bake.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import taichi as ti

from crosshand.sim import field_tree
from crosshand.sim.sdf.mesh_bake import BakedSDF

vec3 = ti.types.vector(3, ti.f32)


@ti.data_oriented
class SDFVolumes:
    """Read-only store of baked SDF grids; `index(key)` maps a bake to its volume id."""

    def __init__(self, bakes: Sequence[BakedSDF]):
        from crosshand.sim import backend

        backend.require()
        unique: dict[str, BakedSDF] = {}
        for bk in bakes:
            unique.setdefault(bk.key, bk)
        self.keys = list(unique)
        n = max(len(unique), 1)  # Taichi fields cannot be empty; volume 0 of an empty store is unused
        sizes = [int(np.prod(bk.shape)) for bk in unique.values()]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64) if sizes else np.zeros(1, np.int64)
        total = int(sum(sizes)) if sizes else 1
        if total >= 2 ** 31:
            raise ValueError(f"SDF volumes hold {total} nodes, beyond int32 indexing; coarsen the spacing")
        fields = field_tree.alloc()  # the engine's field tree when built in one (crosshand.sim.field_tree)
        self.values = fields.field(ti.f32, total)
        self.offset = fields.field(ti.i32, n)
        self.dims = fields.vector(3, ti.i32, n)
        self.origin = fields.vector(3, ti.f32, n)
        self.spacing = fields.field(ti.f32, n)
        if sizes:
            field_tree.put(self.values, np.concatenate([bk.values.ravel() for bk in unique.values()]).astype(np.float32))
            field_tree.put(self.offset, offsets.astype(np.int32))
            field_tree.put(self.dims, np.array([bk.shape for bk in unique.values()], np.int32))
            field_tree.put(self.origin, np.array([bk.origin for bk in unique.values()], np.float32))
            field_tree.put(self.spacing, np.array([bk.spacing for bk in unique.values()], np.float32))
        self.nbytes = 4 * total

    def index(self, key: str) -> int:
        return self.keys.index(key)

    @ti.func
    def _at(self, vid, i, j, k):
        d = self.dims[vid]
        return self.values[self.offset[vid] + (i * d[1] + j) * d[2] + k]

    @ti.func
    def _trilinear(self, vid, g):
        """Value and gradient (per grid unit) of the trilinear interpolant at grid coordinate g,
        which must lie in [0, dims - 1]."""
        d = self.dims[vid]
        i0 = ti.min(ti.cast(ti.floor(g), ti.i32), d - 2)
        f = g - ti.cast(i0, ti.f32)
        c000 = self._at(vid, i0[0], i0[1], i0[2])
        c100 = self._at(vid, i0[0] + 1, i0[1], i0[2])
        c010 = self._at(vid, i0[0], i0[1] + 1, i0[2])
        c110 = self._at(vid, i0[0] + 1, i0[1] + 1, i0[2])
        c001 = self._at(vid, i0[0], i0[1], i0[2] + 1)
        c101 = self._at(vid, i0[0] + 1, i0[1], i0[2] + 1)
        c011 = self._at(vid, i0[0], i0[1] + 1, i0[2] + 1)
        c111 = self._at(vid, i0[0] + 1, i0[1] + 1, i0[2] + 1)
        # interpolate along x, then y, then z; each derivative is the difference one level down
        c00 = c000 + f[0] * (c100 - c000)
        c10 = c010 + f[0] * (c110 - c010)
        c01 = c001 + f[0] * (c101 - c001)
        c11 = c011 + f[0] * (c111 - c011)
        c0 = c00 + f[1] * (c10 - c00)
        c1 = c01 + f[1] * (c11 - c01)
        phi = c0 + f[2] * (c1 - c0)
        dz = c1 - c0
        dy = (1.0 - f[2]) * (c10 - c00) + f[2] * (c11 - c01)
        dxv0 = (1.0 - f[1]) * (c100 - c000) + f[1] * (c110 - c010)
        dxv1 = (1.0 - f[1]) * (c101 - c001) + f[1] * (c111 - c011)
        dxv = (1.0 - f[2]) * dxv0 + f[2] * dxv1
        return phi, vec3(dxv, dy, dz)

    @ti.func
    def sample(self, vid, p):
        """(phi [m], outward unit normal) of volume vid at local point p [m]."""
        h = self.spacing[vid]
        d = self.dims[vid]
        g = (p - self.origin[vid]) / h
        top = ti.cast(d - 1, ti.f32)
        gc = ti.min(ti.max(g, 0.0), top)
        phi_c, grad_c = self._trilinear(vid, gc)
        # offset from the nearest box point [m], per axis the part of g beyond [0, top]. Why not
        # (g - gc) * h: CUDA's code for that left ~1e-9 m at points well inside the box (g and
        # gc rounded apart), so every interior point took the outside branch, whose value is
        # never negative: the collider had no inside (measured on an H100; exact on CPU). A
        # max(., 0) is exactly zero inside whatever g's rounding.
        out = (ti.max(g - top, 0.0) - ti.max(-g, 0.0)) * h
        a = out.norm()
        phi = phi_c
        n = grad_c
        if a > 0.0:
            pc = ti.max(phi_c, 0.0)
            phi = ti.sqrt(a * a + pc * pc)
            # gradient of sqrt(a^2 + pc^2): the clamp zeroes grad_c along the clamped axes
            tang = grad_c / h
            for ax in ti.static(range(3)):
                if out[ax] != 0.0:
                    tang[ax] = 0.0
            n = out + pc * tang
        length = n.norm()
        if length > 1e-12:
            n = n / length
        else:
            n = vec3(0.0, 0.0, 1.0)
        return phi, n
