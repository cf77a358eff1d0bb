"""Warp kernels for baking signed distance grids (imported only when a bake actually runs)."""
from __future__ import annotations

import warp as wp


@wp.func
def _node(origin: wp.vec3, spacing: float, ny: int, nz: int, flat: int):
    i = flat // (ny * nz)
    j = (flat // nz) % ny
    k = flat % nz
    return origin + spacing * wp.vec3(float(i), float(j), float(k))


@wp.kernel
def bake_pseudo_normal(mesh: wp.uint64, origin: wp.vec3, spacing: float, ny: int, nz: int,
                       max_dist: float, out: wp.array(dtype=float)):
    """out[(i*ny + j)*nz + k] = signed distance at origin + spacing*(i, j, k); negative inside.

    Sign by the angle-weighted pseudo-normal of the closest feature: fast, exact for a watertight
    mesh away from ties (see `repair_with_winding` for the ties and for open meshes).
    """
    tid = wp.tid()
    p = _node(origin, spacing, ny, nz, tid)
    d = max_dist
    q = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
    if q.result:
        d = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v)) * q.sign
    out[tid] = d


@wp.kernel
def bake_winding(mesh: wp.uint64, origin: wp.vec3, spacing: float, ny: int, nz: int, max_dist: float,
                 nodes: wp.array(dtype=int), out: wp.array(dtype=float)):
    """out[t] = signed distance at flat node nodes[t], signed by the generalized winding number
    (inside where > 0.5): robust at ties and tolerant of holes, slower than the pseudo-normal."""
    t = wp.tid()
    p = _node(origin, spacing, ny, nz, nodes[t])
    d = max_dist
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
    if q.result:
        d = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v)) * q.sign
    out[t] = d
