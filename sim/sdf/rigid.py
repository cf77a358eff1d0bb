"""Quaternion and rigid-motion helpers as Taichi functions. Quaternions are wxyz, unit norm.

The interpolation used for a collider moving over one physics step (`pose_lerp_slerp`) returns
the end pose bit-exactly at lam = 1: p = (1 - lam) p0 + lam p1 (not p0 + lam (p1 - p0), which
rounds) and slerp returns q1 itself at lam >= 1.
"""
from __future__ import annotations

from crosshand.sim.backend import ti



@ti.func
def quat_to_mat(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ti.math.mat3([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                 [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                 [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@ti.func
def quat_mul(a, b):
    return ti.math.vec4(a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@ti.func
def quat_from_rotvec(w):
    """exp map: rotation vector (axis * angle) -> unit quaternion."""
    angle = w.norm()
    q = ti.math.vec4(1.0, 0.0, 0.0, 0.0)
    if angle > 1e-12:
        s = ti.sin(0.5 * angle) / angle
        q = ti.math.vec4(ti.cos(0.5 * angle), w[0] * s, w[1] * s, w[2] * s)
    else:  # second-order series keeps the small-angle motion instead of rounding it to identity
        q = ti.math.vec4(1.0 - angle * angle / 8.0, 0.5 * w[0], 0.5 * w[1], 0.5 * w[2])
    return q.normalized()


@ti.func
def slerp(q0, q1, lam):
    """Shortest-arc spherical interpolation; lam in [0, 1]; exact endpoints (see module doc)."""
    d = q0.dot(q1)
    q1s = q1
    if d < 0:  # q and -q are one rotation: take the short way round
        q1s = -q1
        d = -d
    out = q1s
    if d < 0.9995:
        th = ti.acos(ti.min(d, 1.0))
        s = ti.sin(th)
        out = (ti.sin((1.0 - lam) * th) / s) * q0 + (ti.sin(lam * th) / s) * q1s
    else:  # nearly equal: nlerp; its endpoints are exact too
        out = ((1.0 - lam) * q0 + lam * q1s)
        out = out / out.norm()
    if lam >= 1.0:  # the window's end reproduces the commanded pose bit-exactly
        out = q1
    if lam <= 0.0:
        out = q0
    return out


@ti.func
def pose_lerp_slerp(p0, q0, p1, q1, lam):
    return (1.0 - lam) * p0 + lam * p1, slerp(q0, q1, lam)
