"""Warp kernel for the signed distance of points to a closed triangle mesh (imported only when a query
runs; its own module so warp's kernel cache, keyed by module content, survives edits elsewhere)."""
from __future__ import annotations

import warp as wp


@wp.kernel
def signed_distance(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float, out: wp.array(dtype=float)):
    """out[i] = distance of point i to the mesh's nearest surface point, negative inside (sign by the
    generalized winding number: robust where closed pieces overlap, as a hand's link pieces do);
    max_dist where the surface is farther than that."""
    i = wp.tid()
    p = points[i]
    d = max_dist
    q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
    if q.result:
        d = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v)) * q.sign
    out[i] = d
