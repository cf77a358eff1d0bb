"""Analytic signed distance functions in the shape's local frame, as Taichi functions.

Each `sdf_<shape>(p, prm)` takes a local point p (vec3) and the shape's parameter vector prm (vec4)
and returns (phi, n): the signed distance (negative inside) and its gradient, a unit vector (the
outward normal of the nearest surface point). Where the gradient is undefined (the medial axis,
e.g. a sphere's centre) a fixed unit vector is returned so callers never divide by zero.

Parameters (metres), the shape's origin at its centre:
  plane     prm unused: the half space z < 0 of the local frame (normal +z)
  box       prm.xyz = half extents
  sphere    prm.x = radius
  capsule   prm.x = radius, prm.y = half length of the core segment along local z
  cylinder  prm.x = radius, prm.y = half height along local z (flat caps)
"""

from crosshand.sim.backend import ti  # (no `from __future__ import annotations`: taichi reads ti.template() annotations)


PLANE, BOX, SPHERE, CAPSULE, CYLINDER, MESH = 0, 1, 2, 3, 4, 5
SHAPE_NAMES = {PLANE: "plane", BOX: "box", SPHERE: "sphere", CAPSULE: "capsule",
               CYLINDER: "cylinder", MESH: "mesh"}


@ti.func
def _unit_or_z(v):
    n = ti.math.vec3(0.0, 0.0, 1.0)
    len_v = v.norm()
    if len_v > 1e-12:
        n = v / len_v
    return n


@ti.func
def sdf_plane(p, prm):
    return p[2], ti.math.vec3(0.0, 0.0, 1.0)


@ti.func
def sdf_box(p, prm):
    h = ti.math.vec3(prm[0], prm[1], prm[2])
    q = ti.abs(p) - h
    outside = ti.max(q, 0.0)
    phi = 0.0
    n = ti.math.vec3(0.0, 0.0, 1.0)
    if q.max() > 0:
        phi = outside.norm()
        # d/dp |max(|p|-h, 0)| = sign(p) * max(q, 0) / |max(q, 0)|
        # (outside[k] > 0 implies |p[k]| > h[k] > 0, so sign(p[k]) is never 0 where it matters)
        n = _unit_or_z(outside * ti.math.sign(p))
    else:
        # inside: the nearest face is the one with the largest (least negative) q
        phi = q.max()
        k = 0
        if q[1] > q[k]:
            k = 1
        if q[2] > q[k]:
            k = 2
        n = ti.math.vec3(0.0, 0.0, 0.0)
        n[k] = 1.0 if p[k] >= 0 else -1.0
    return phi, n


@ti.func
def sdf_sphere(p, prm):
    return p.norm() - prm[0], _unit_or_z(p)


@ti.func
def sdf_capsule(p, prm):
    c = ti.math.vec3(0.0, 0.0, ti.min(ti.max(p[2], -prm[1]), prm[1]))
    d = p - c
    return d.norm() - prm[0], _unit_or_z(d)


@ti.func
def sdf_cylinder(p, prm):
    r, h = prm[0], prm[1]
    rho = ti.sqrt(p[0] * p[0] + p[1] * p[1])
    dr = rho - r          # radial distance to the side (negative inside)
    dz = ti.abs(p[2]) - h  # axial distance to the caps
    # radial unit vector; on the axis any direction is as good
    er = ti.math.vec3(1.0, 0.0, 0.0)
    if rho > 1e-12:
        er = ti.math.vec3(p[0] / rho, p[1] / rho, 0.0)
    ez = ti.math.vec3(0.0, 0.0, 1.0 if p[2] >= 0 else -1.0)
    phi = 0.0
    n = er
    if dr > 0 and dz > 0:  # nearest point on the rim circle
        phi = ti.sqrt(dr * dr + dz * dz)
        n = (dr * er + dz * ez) / phi
    elif dr > 0:
        phi = dr
        n = er
    elif dz > 0:
        phi = dz
        n = ez
    else:  # inside: nearer of side and cap
        if dr > dz:
            phi = dr
            n = er
        else:
            phi = dz
            n = ez
    return phi, n


@ti.func
def sdf_analytic(kind: ti.template(), p, prm):
    """Compile-time dispatch over the analytic kinds (kind is a Python int)."""
    phi = 0.0
    n = ti.math.vec3(0.0, 0.0, 1.0)
    if ti.static(kind == PLANE):
        phi, n = sdf_plane(p, prm)
    elif ti.static(kind == BOX):
        phi, n = sdf_box(p, prm)
    elif ti.static(kind == SPHERE):
        phi, n = sdf_sphere(p, prm)
    elif ti.static(kind == CAPSULE):
        phi, n = sdf_capsule(p, prm)
    elif ti.static(kind == CYLINDER):
        phi, n = sdf_cylinder(p, prm)
    else:
        ti.static_assert(False, "not an analytic SDF kind")
    return phi, n
